"""Physics terms of the ISPH step, one module per concept; composed only in :mod:`jsph.step`."""
