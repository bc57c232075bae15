"""How jsph compiles: ``jax.jit`` with the XLA options its step runs fastest under.

jsph's step is a few dozen passes over padded ``[M, K]`` pair arrays, each a gather
followed by a multiply-reduce. On XLA:CPU (jaxlib 0.10), fusions of that shape are handed
to YNNPACK by default, and there a gather-multiply-reduce over a dam-break row costs
about 3x what XLA's own loop emitter needs (the PPE matvec of the default dam break:
270 us against 85 us per CG iteration; the whole step 0.78x of the time,
``benchmarks/step_cost.py`` and docs/performance.md). :func:`jit` turns that off for
jsph's computations only; nothing else in the process is changed, and the arithmetic is
the same (a different fusion can reorder a float sum: float32 trajectories differ at
round-off, which the flow then amplifies as any perturbation).

Use :func:`jit` where you would use ``jax.jit`` on a jsph rollout, e.g.
``jsph.jit(lambda p: jsph.unroll(static, p, params, 200))``; other backends (GPU) get plain
``jax.jit``. A jaxlib that does not know the option gets plain ``jax.jit`` as well.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

#: XLA:CPU options of jsph's computations (see the module docstring)
CPU_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.lru_cache(maxsize=None)
def _cpu_options_supported() -> bool:
    try:
        jax.jit(lambda x: x + 1, compiler_options=CPU_OPTIONS).lower(
            jnp.zeros(2)).compile()
    except Exception:  # an unknown option: this jaxlib compiles without it
        return False
    return True


def compiler_options(backend: str | None = None) -> dict | None:
    """The compile options for ``backend`` (default: JAX's default backend), or None."""
    backend = backend or jax.default_backend()
    if backend == "cpu" and _cpu_options_supported():
        return dict(CPU_OPTIONS)
    return None


def jit(fun, **kwargs):
    """``jax.jit(fun, **kwargs)`` with :func:`compiler_options` (unless given)."""
    kwargs.setdefault("compiler_options", compiler_options())
    return jax.jit(fun, **kwargs)
