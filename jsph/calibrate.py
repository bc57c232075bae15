"""Calibration by gradient: rollouts to a physical time, observables at given times, optax.

* :func:`unroll_to` -- the differentiable rollout of :func:`jsph.rollout.unroll`, but to a
  physical time ``t_end`` (the time step is adaptive: a loss "at t = 0.3 s" must mean that
  time whatever the parameters do to dt). It scans ``max_steps`` steps; once a state has
  reached ``t_end`` it is frozen (the step is still evaluated, with an ordinary time step,
  and discarded, so no dt = 0 enters a division and no NaN enters the gradient).
* :func:`observe` -- per-step series interpolated at target times, the time axis itself
  differentiable (it depends on the parameters through dt).
* :func:`fit` -- minimise a loss of observables over chosen ``Params`` leaves with optax,
  each leaf mapped from an unbounded variable into its bounds by a sigmoid.

The observables are the per-step records of :func:`jsph.rollout.make_advance` (``front``,
``sediment_front``, ``sediment_centroid_x/y``, ``column_height``, ``probes``, ...).
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from . import rollout
from .state import Params, Particles, Static
from .step import phase_properties

#: fault bit of :func:`unroll_to`: ``max_steps`` steps did not reach ``t_end``
FAULT_HORIZON = 256


def unroll_to(static: Static, particles: Particles, params: Params, t_end, max_steps: int, *,
              checkpoint: bool = True):
    """Differentiable rollout to the physical time ``t_end``: ``(final, records, faults)``.

    ``records`` holds the per-step series [max_steps] (see :func:`jsph.rollout.make_advance`)
    plus ``active`` (the step advanced the state; frozen steps repeat the final state's
    time and values). ``faults`` [max_steps] are the per-step fault words; the last one
    also carries :data:`FAULT_HORIZON` if ``t_end`` was not reached. Wrap in ``jax.jit``
    with ``static`` and ``max_steps`` static; ``t_end`` may be traced.
    """
    rollout.check_params(params, static)
    advance = rollout.make_advance(static)
    particles = phase_properties(particles, params, static.fluid_mass, static.fluid_rest_density)
    t_end = jnp.asarray(t_end, particles.time.dtype)
    eps = 8 * jnp.finfo(particles.time.dtype).eps * jnp.maximum(1.0, t_end)

    def select(done, old, new):
        return jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), old, new)

    def body(carry, _):
        p, last = carry
        done = p.time >= t_end - eps
        new, record, fault = advance(p, params, jnp.where(done, jnp.inf, t_end))
        record = select(done, last, record)  # a frozen step repeats the last real record
        out = dict(record, active=~done)
        return (select(done, p, new), record), (out, jnp.where(done, 0, fault))

    if checkpoint:
        body = jax.checkpoint(body)
    template = jax.eval_shape(advance, particles, params, t_end)[1]
    empty = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), template)
    (final, _), (records, faults) = jax.lax.scan(body, (particles, empty), None,
                                                 length=max_steps)
    short = final.time < t_end - eps
    faults = faults.at[-1].set(faults[-1] | jnp.where(short, FAULT_HORIZON, 0))
    return final, records, faults


def observe(records: dict, name: str, times, start=None):
    """The series ``records[name]`` at ``times`` [K] (linear in time between steps; the
    value ``start`` at t = 0 if given, else the first step's). Differentiable in the values
    and in the step times."""
    t = records["time"]
    v = records[name]
    if start is not None:
        t = jnp.concatenate([jnp.zeros((1,), t.dtype), t])
        v = jnp.concatenate([jnp.asarray(start, v.dtype)[None], v])
    return jnp.interp(jnp.asarray(times, t.dtype), t, v)


def bounded(z, lo, hi):
    """``lo + (hi - lo) sigmoid(z)``: an unbounded variable into (lo, hi)."""
    return lo + (hi - lo) * jax.nn.sigmoid(z)


def unbounded(x, lo, hi):
    """The inverse of :func:`bounded`."""
    u = (x - lo) / (hi - lo)
    return jnp.log(u) - jnp.log1p(-u)


@dataclass
class FitResult:
    """What :func:`fit` produced: ``fitted`` and ``initial`` ({name: value}),
    ``loss_history``, ``param_history`` ({name: [values]}), ``grad_norm_history``,
    ``wall_time_s``, ``compile_time_s``, ``faults`` (OR of each iteration's fault words)."""
    fitted: dict
    initial: dict
    loss_history: list = field(default_factory=list)
    param_history: dict = field(default_factory=dict)
    grad_norm_history: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    wall_time_s: float = 0.0
    compile_time_s: float = 0.0


def fit(static: Static, particles: Particles, params: Params, loss_of_records, *,
        bounds: dict, t_end: float, max_steps: int, optimizer=None, iterations: int = 50,
        callback=None) -> FitResult:
    """Fit the ``Params`` leaves named in ``bounds`` ({name: (lo, hi)}) by gradient.

    ``loss_of_records(records) -> scalar`` scores a rollout (:func:`unroll_to` to ``t_end``
    in ``max_steps`` steps, from ``particles``); each leaf starts at its value in
    ``params`` and is optimised as ``bounded(z, lo, hi)``. ``optimizer`` is an optax
    GradientTransformation (default ``optax.adam(0.1)`` on z). A faulty rollout (any fault
    word) stops the fit with the faults recorded. ``callback(k, loss, values)`` is called
    after every iteration (e.g. a progress bar).
    """
    import optax
    names = sorted(bounds)
    for name in names:
        lo, hi = bounds[name]
        value = float(getattr(params, name))
        if not lo < value < hi:
            raise ValueError(f"fit: the start value {name} = {value:g} must lie inside its bounds "
                             f"({lo:g}, {hi:g})")
    dtype = particles.position.dtype
    z0 = {n: unbounded(jnp.asarray(float(getattr(params, n)), dtype), *bounds[n]) for n in names}
    optimizer = optimizer if optimizer is not None else optax.adam(0.1)

    def values_of(z):
        return {n: bounded(z[n], *bounds[n]) for n in names}

    def loss(z):
        p = params.replace(**values_of(z))
        _, records, faults = unroll_to(static, particles, p, t_end, max_steps)
        return loss_of_records(records), jnp.bitwise_or.reduce(faults)

    step = jax.jit(jax.value_and_grad(loss, has_aux=True))
    result = FitResult(fitted={}, initial={n: float(getattr(params, n)) for n in names},
                       param_history={n: [] for n in names})
    start = _time.perf_counter()
    step = step.lower(z0).compile()
    result.compile_time_s = _time.perf_counter() - start
    z, state = z0, optimizer.init(z0)
    start = _time.perf_counter()
    for k in range(iterations):
        (value, fault), grads = step(z)
        values = {n: float(v) for n, v in values_of(z).items()}
        result.loss_history.append(float(value))
        result.grad_norm_history.append(float(optax.tree.norm(grads)))
        result.faults.append(int(fault))
        for n in names:
            result.param_history[n].append(values[n])
        if callback is not None:
            callback(k, float(value), values)
        if int(fault) or not np.isfinite(float(value)):
            break
        updates, state = optimizer.update(grads, state, z)
        z = optax.apply_updates(z, updates)
    result.wall_time_s = _time.perf_counter() - start
    result.fitted = {n: float(v) for n, v in values_of(z).items()}
    return result
