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

import math
import time as _time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from . import rollout, xla
from .state import Params, Particles, Static
from .step import phase_properties

#: fault bit of :func:`unroll_to`: ``max_steps`` steps did not reach ``t_end``
FAULT_HORIZON = 256


def horizon(max_steps: int, chunk: int = 0) -> int:
    """Steps :func:`unroll_to` scans: ``max_steps``, rounded up to a multiple of ``chunk``
    when the rollout is checkpointed in chunks (``chunk`` > 0)."""
    return -(-max_steps // chunk) * chunk if chunk > 0 else max_steps


def unroll_to(static: Static, particles: Particles, params: Params, t_end, max_steps: int, *,
              checkpoint: bool = True, chunk: int = 0):
    """Differentiable rollout to the physical time ``t_end``: ``(final, records, faults)``.

    ``records`` holds the per-step series [S] (see :func:`jsph.rollout.make_advance`) plus
    ``active`` (the step advanced the state; frozen steps repeat the final state's time and
    values), S = :func:`horizon` ``(max_steps, chunk)``. ``faults`` [S] are the per-step
    fault words; the last one also carries :data:`FAULT_HORIZON` if ``t_end`` was not
    reached. Wrap in :func:`jsph.jit` with ``static``, ``max_steps`` and ``chunk`` static;
    ``t_end`` may be traced.

    Memory of the reverse pass: with ``checkpoint`` every step is a ``jax.checkpoint``, so
    the gradient stores one state per step and recomputes each step's activations. With
    ``chunk`` > 0 as well, the steps are scanned in chunks of ``chunk`` steps, each chunk
    checkpointed too (nested checkpointing): the gradient stores one state per chunk, plus
    one per step of the chunk it is differentiating, about ``2 sqrt(S)`` states for
    ``chunk ~ sqrt(S)`` instead of S, for one more forward pass of every chunk.
    """
    if chunk < 0:
        raise ValueError(f"unroll_to: chunk = {chunk} must be >= 0 (0: no chunks)")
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
    if chunk > 0:
        @jax.checkpoint
        def chunk_body(carry, _):  # the reverse pass stores this carry and re-runs the chunk
            return jax.lax.scan(body, carry, None, length=chunk)

        (final, _), per_chunk = jax.lax.scan(chunk_body, (particles, empty), None,
                                             length=horizon(max_steps, chunk) // chunk)
        records, faults = jax.tree_util.tree_map(
            lambda x: x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:]), per_chunk)
    else:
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
    ``wall_time_s`` (iterations, compiles excluded), ``compile_time_s``, ``faults`` (the OR
    of each iteration's fault words), ``reallocations`` (``(iteration, capacity,
    cell_capacity, image_capacity, side_capacity, support_capacity, max_steps)`` after each
    re-allocation),
    ``static`` and ``max_steps`` (as the fit ended), ``fault_message`` ("" unless a fault
    stopped the fit)."""
    fitted: dict
    initial: dict
    loss_history: list = field(default_factory=list)
    param_history: dict = field(default_factory=dict)
    grad_norm_history: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    wall_time_s: float = 0.0
    compile_time_s: float = 0.0
    reallocations: list = field(default_factory=list)
    static: Static | None = None
    max_steps: int = 0
    fault_message: str = ""


_GROW = rollout.FAULT_OVERFLOW | rollout.FAULT_WALL_OVERFLOW


def fit(static: Static, particles: Particles, params: Params, loss_of_records, *,
        bounds: dict, t_end: float, max_steps: int, optimizer=None, iterations: int = 50,
        callback=None, max_capacity: int = 512, chunk: int = 0) -> FitResult:
    """Fit the ``Params`` leaves named in ``bounds`` ({name: (lo, hi)}) by gradient.

    ``loss_of_records(records) -> scalar`` scores a rollout (:func:`unroll_to` to ``t_end``
    in ``max_steps`` steps, from ``particles``, checkpointed in chunks of ``chunk`` steps if
    ``chunk`` > 0: nested checkpointing for long horizons); each leaf starts at its value in
    ``params`` and is optimised as ``bounded(z, lo, hi)``. ``optimizer`` is an optax
    GradientTransformation (default ``optax.adam(0.1)`` on z). Each iteration evaluates the
    loss and its gradient, then updates (not after the last): ``fitted`` are the values of
    the last loss evaluated. ``callback(k, loss, values)`` is called after every iteration
    (e.g. a progress bar).

    An iteration whose rollout overflowed a list (neighbours, cells, side-wall images) or
    did not reach ``t_end`` in ``max_steps`` is redone with that list (or the horizon) 1.5x
    larger and recompiled, as :func:`jsph.rollout.simulate` does; a neighbour capacity
    past ``max_capacity``, or any other fault, stops the fit with ``fault_message`` set.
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

    result = FitResult(fitted={}, initial={n: float(getattr(params, n)) for n in names},
                       param_history={n: [] for n in names}, static=static,
                       max_steps=int(max_steps))

    def compile_step():
        st, steps = result.static, result.max_steps

        def loss(z):
            p = params.replace(**values_of(z))
            _, records, faults = unroll_to(st, particles, p, t_end, steps, chunk=chunk)
            return loss_of_records(records), jnp.bitwise_or.reduce(faults)

        start = _time.perf_counter()
        compiled = xla.jit(jax.value_and_grad(loss, has_aux=True)).lower(z0).compile()
        result.compile_time_s += _time.perf_counter() - start
        return compiled

    step = compile_step()
    z, state = z0, optimizer.init(z0)
    start = _time.perf_counter()
    k = 0
    while k < iterations:
        (value, fault), grads = step(z)
        fault = int(fault)
        if fault & (_GROW | FAULT_HORIZON):
            if not _regrow(result, fault, k, max_capacity):
                break
            compile_start = _time.perf_counter()
            step = compile_step()
            start += _time.perf_counter() - compile_start  # a recompile is not iteration time
            continue  # redo the iteration with the larger list (or horizon)
        values = {n: float(v) for n, v in values_of(z).items()}
        _record(result, float(value), values, float(optax.tree.norm(grads)), fault)
        if callback is not None:
            callback(k, float(value), values)
        if fault or not np.isfinite(float(value)):
            result.fault_message = (f"iteration {k}: " + (rollout.describe_fault(fault) if fault
                                                          else f"the loss is {float(value)}"))
            break
        k += 1
        if k < iterations:  # the fitted values are the last evaluated ones (their loss is last)
            updates, state = optimizer.update(grads, state, z)
            z = optax.apply_updates(z, updates)
    result.wall_time_s = _time.perf_counter() - start
    result.fitted = {n: float(v) for n, v in values_of(z).items()}
    return result


def _record(result: FitResult, loss: float, values: dict, grad_norm: float, fault: int):
    """Append one iteration to the histories of ``result``."""
    result.loss_history.append(loss)
    result.grad_norm_history.append(grad_norm)
    result.faults.append(fault)
    for name, value in values.items():
        result.param_history[name].append(value)


def _regrow(result: FitResult, fault: int, k: int, max_capacity: int) -> bool:
    """Grow ``result.static``'s overflowed lists (:func:`jsph.rollout._grow`) and, on
    :data:`FAULT_HORIZON`, ``result.max_steps`` 1.5x, recording the re-allocation; False
    (with the fault recorded) when the neighbour capacity would pass ``max_capacity``."""
    grown = rollout._grow(result.static, fault)
    if grown.capacity > max_capacity:
        result.faults.append(fault)
        result.fault_message = (f"iteration {k}: neighbour list overflow with capacity "
                                f"{result.static.capacity} (hard limit {max_capacity})")
        return False
    result.static = grown
    if fault & FAULT_HORIZON:
        result.max_steps = int(math.ceil(result.max_steps * 1.5))
    result.reallocations.append((k, *rollout.allocation(grown), result.max_steps))
    return True


def series(records: dict, name: str, probe_names=()) -> jnp.ndarray:
    """The per-step series of an observable: a record name (``front``, ...) or
    ``probe:NAME`` (that probe's column of ``records["probes"]``)."""
    if name.startswith("probe:"):
        return records["probes"][:, list(probe_names).index(name[6:])]
    return records[name]


@dataclass
class Calibration:
    """A calibration from a config (:func:`from_config`): the fit and what it was fitted to.

    ``fit`` (:class:`FitResult`), ``true`` ({name: value} of a synthetic target, else
    None), ``times``, ``target`` ({observable: [values at times]}), ``scale``
    ({observable: what its residuals are divided by}), ``predicted`` and
    ``initial_predicted`` ({observable: [values]} of the fitted and the start parameters'
    rollouts), ``scene``, ``records(params)`` (the jitted :func:`unroll_to` of the fit's
    lists and horizon: its per-step records, no recompile), ``time_axis`` (what ``times``
    are). For the Martin & Moyce target ``times`` are the experiment's T, and ``holdout``
    / ``holdout_initial`` ({quantity: error}) score the fitted / start parameters on data the
    fit did not see (the column height against Table 6).
    """
    fit: FitResult
    true: dict | None
    times: list
    target: dict
    scale: dict
    predicted: dict
    initial_predicted: dict
    scene: object
    records: object = None
    time_axis: str = "t (s)"
    holdout: dict | None = None
    holdout_initial: dict | None = None


def crossing_time(records: dict, name: str, level):
    """The first time the series ``records[name]`` reaches ``level``, linear between the
    steps (differentiable in the values and the step times; the first step's time if it
    starts above, the last one's if it never gets there)."""
    t, v = records["time"], records[name]
    k = jnp.clip(jnp.argmax(v >= level), 1, t.shape[0] - 1)
    t0, t1, v0, v1 = t[k - 1], t[k], v[k - 1], v[k]
    rise = jnp.where(v1 != v0, v1 - v0, 1.0)
    return t0 + jnp.clip((level - v0) / rise, 0.0, 1.0) * (t1 - t0)


def aligned_front(records: dict, a: float, T_points, gravity: float = 9.81):
    """The front Z = x/a at the experiment's times ``T_points`` (T = t sqrt(2g/a)), the
    simulated times aligned so that the front crosses Z = 1.44 at T = 1.19, where Martin &
    Moyce normalised their times (:data:`jsph.validation.ORIGIN_T`; no fitted shift)."""
    from . import validation
    rate = math.sqrt(2.0 * gravity / a)
    Z = {"time": records["time"], "Z": records["front"] / a}
    t_star = crossing_time(Z, "Z", validation.ORIGIN_Z)
    t_obs = t_star + (jnp.asarray(T_points, Z["time"].dtype) - validation.ORIGIN_T) / rate
    return jnp.interp(t_obs, Z["time"], Z["Z"])


def _martin_moyce_points():
    """The Table 2 points the fit is scored on: T in the validation's range, less the
    alignment point itself (which the alignment meets by construction)."""
    from . import validation
    T, Z = validation.load("martin_moyce_table2")
    lo, hi = validation.FRONT_T_RANGE
    keep = (T >= lo) & (T <= hi) & (np.abs(T - validation.ORIGIN_T) > 1e-9)
    return T[keep], Z[keep]


def _holdout(scene, traj) -> dict:
    """Errors of a production run (``traj``) on data a Martin & Moyce fit does not see: the
    residual column height against Table 6 (mean |H_sim - H_exp|), and, in sample for
    reference, the aligned front error against Table 2."""
    from . import validation
    if traj.fault:  # the fitted parameters' run faulted: no scores, and say why
        return dict(column_height=float("nan"), front_aligned_in_sample=float("nan"),
                    fault=traj.fault_message)
    s, a = traj.series, scene.geometry.column_width
    return dict(column_height=validation.height_error(s["time"], s["column_height"], a)["mean"],
                front_aligned_in_sample=validation.aligned_front_error(s["time"], s["front"],
                                                                       a)["mean"])


def _optimizer(cal):
    import optax
    rate = (optax.exponential_decay(cal.learning_rate, transition_steps=cal.decay_steps,
                                    decay_rate=cal.decay_rate)
            if cal.decay_steps else cal.learning_rate)
    return optax.adam(rate, b1=cal.b1) if cal.optimizer == "adam" else optax.sgd(rate)


def _sized(scene, params, t_end, label: str):
    """A production run of ``params`` to ``t_end`` (lists grown as needed), or ConfigError
    naming the fault of the ``label`` run."""
    from .config import ConfigError
    _, traj = rollout.simulate(scene, params, t_end=t_end, frame_interval=t_end, progress=False,
                               raise_on_fault=False)
    if traj.fault:
        raise ConfigError(f"calibrate: the {label} run faults before the last observation time "
                          f"({traj.fault_message})")
    return traj


def from_config(config, *, progress: bool = True, callback=None) -> Calibration:
    """Run the calibration of ``config.calibrate`` (the ``[calibrate]`` section).

    The synthetic target is a run with the parameters of ``calibrate.true`` (the others as
    the config), observed at ``calibrate.times``; the loss is, summed over
    ``calibrate.observables``, the mean squared residual at those times divided by the
    squared spread (standard deviation) of the target's values, so observables in
    different units weigh alike. The Martin & Moyce target is Table 2's front at T in
    [0.8, 3.0] (:func:`aligned_front`; the alignment point itself left out), the loss the
    mean squared relative error, and the column height against Table 6 the held-out check
    (``holdout``). The parameters of ``calibrate.bounds`` start at the
    config's values. Before the fit, a production run of the true parameters (of the start
    ones for Martin & Moyce) sizes the neighbour lists and the horizon (``max_steps``,
    default 1.5x its step count); :func:`fit` grows them if an iteration needs more.
    """
    from . import scenes
    from .config import ConfigError, require_calibration
    require_calibration(config)
    cal = config.calibrate
    scene = scenes.build(config)
    if scene.n_sediment == 0 and any(o.startswith("sediment") for o in cal.observables):
        raise ConfigError("calibrate.observables: the scene has no sediment particles "
                          "(sediment.random_fraction too small?)")
    dtype = scene.particles.position.dtype
    times, t_end, runs, at, target, scale = _target(config, scene)
    static = scene.static.replace(**{name: max(getattr(r.static, name) for r in runs)
                                     for name in rollout.ALLOCATION_FIELDS})
    max_steps = cal.max_steps or int(math.ceil(1.5 * max(r.steps for r in runs))) + 8

    def loss(records):
        return sum(jnp.mean(((at(records, o) - target[o]) / scale[o]) ** 2)
                   for o in cal.observables)

    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=cal.iterations, desc=f"calibrate {scene.name}", unit="it")

    def report(k, value, values):
        if bar is not None:
            bar.set_postfix_str(f"loss {value:.3g}, " + ", ".join(f"{n} {v:.4g}"
                                                                 for n, v in values.items()))
            bar.update(1)
        if callback is not None:
            callback(k, value, values)

    try:
        result = fit(static, scene.particles, scene.params, loss, bounds=dict(cal.bounds),
                     t_end=t_end, max_steps=max_steps, optimizer=_optimizer(cal),
                     iterations=cal.iterations, callback=report,
                     chunk=cal.checkpoint_chunk)
    finally:
        if bar is not None:
            bar.close()
    fitted = scene.params.replace(**{n: jnp.asarray(v, dtype) for n, v in result.fitted.items()})
    rollout_records = xla.jit(lambda p: unroll_to(result.static, scene.particles, p, t_end,
                                                  result.max_steps)[1])

    def predict(p):
        records = rollout_records(p)
        return {o: np.asarray(at(records, o)) for o in cal.observables}

    out = Calibration(fit=result, true=dict(cal.true) if cal.target == "synthetic" else None,
                      times=[float(t) for t in times], target=target, scale=scale,
                      predicted=predict(fitted), initial_predicted=predict(scene.params),
                      scene=scene, records=rollout_records)
    if cal.target == "martin_moyce":
        out.time_axis = "T = t sqrt(2g/a), aligned at Z = 1.44"
        _, fitted_run = rollout.simulate(scene, fitted, t_end=t_end, frame_interval=t_end,
                                         progress=False, raise_on_fault=False)
        out.holdout = _holdout(scene, fitted_run)
        out.holdout_initial = _holdout(scene, runs[0])
    return out


def _target(config, scene):
    """What a calibration is scored on: ``(times, t_end, runs, at, target, scale)`` with
    ``at(records, observable)`` the rollout's values at ``times``, ``runs`` the production
    runs that size the fit (of the true parameters, or of the start ones for Martin &
    Moyce), ``target`` and ``scale`` ({observable: values}) the residuals' reference and
    divisor."""
    cal = config.calibrate
    a = scene.geometry.column_width
    if cal.target == "martin_moyce":
        times, z_exp = _martin_moyce_points()
        t_end = config.time.t_end
        runs = [_sized(scene, scene.params, t_end, "start")]
        _check_reach(runs[0].series, a, times[-1], t_end)

        def at(records, o):
            return aligned_front(records, a, times)

        return times, t_end, runs, at, {"front": z_exp}, {"front": z_exp}  # relative residuals
    times = np.asarray(sorted(cal.times))
    t_end = float(times[-1])
    dtype = scene.particles.position.dtype
    true = scene.params.replace(**{n: jnp.asarray(v, dtype) for n, v in cal.true.items()})
    runs = [_sized(scene, true, t_end, "target (calibrate.true)")]  # the fit grows the rest

    def at(records, o):
        return jnp.interp(jnp.asarray(times, records["time"].dtype), records["time"],
                          series(records, o, scene.probe_names))

    target = {o: np.asarray(at(runs[0].series, o)) for o in cal.observables}
    return times, t_end, runs, at, target, {o: float(np.std(v)) or 1.0 for o, v in target.items()}


def _check_reach(series_, a, T_last, t_end):
    """ConfigError unless the start run, aligned at Z = 1.44, reaches the last data point
    ``T_last`` well before ``t_end`` (a fit moves the front; a point past the run's end would
    be scored against its last value)."""
    from . import validation
    from .config import ConfigError
    rate = math.sqrt(2.0 * 9.81 / a)
    t_star = validation.crossing_time(series_["time"], series_["front"] / a, validation.ORIGIN_Z)
    need = t_star + (T_last - validation.ORIGIN_T) / rate
    if not np.isfinite(need) or need > 0.85 * t_end:
        raise ConfigError(f"time.t_end = {t_end!r}: the Martin & Moyce points need the run to "
                          f"t = {need:.3f} s with a margin; set time.t_end >= "
                          f"{math.ceil(need / 0.85 * 100) / 100:g}")
