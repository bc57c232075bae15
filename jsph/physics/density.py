"""Density by kernel summation (seed paper: density at r* by summation).

Multi-phase form (Hu & Adams 2006; docs/method.md, "Multi-phase operators"): the *number density*
``sigma_a = sum_b W_ab`` [1/m^2] is summed over all neighbours (fluid, sediment and
wall alike, phase-blind) and the mass density is ``rho_a = m_a sigma_a`` [kg/m^3], so a
density jump between phases is not smeared across the interface. The reference
(rest) number density ``sigma0`` is the full-support lattice sum
(:func:`jsph.kernels.lattice_number_density`), so ``rho0_a = m_a sigma0``.
"""
from __future__ import annotations

from .. import kernels
from ..pairs import Pairs


def number_density(pairs: Pairs):
    """``sigma_a = W(0) + sum_b W_ab`` over moving and wall neighbours, [M] in 1/m^2."""
    self_term = kernels.w(0.0 * pairs.h, pairs.h)
    return self_term + pairs.sum_moving(pairs.w) + pairs.sum_wall(pairs.w)
