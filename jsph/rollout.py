"""Rollouts: the production run (``simulate``) and the differentiable one (``rollout``).

* :func:`unroll` -- ``lax.scan`` over a fixed number of steps with ``jax.checkpoint``
  around each step (memory O(steps) carries, not activations); jit/vmap/grad-safe.
* :func:`simulate` -- advances frame by frame: each chunk is one jitted
  ``lax.while_loop`` that steps to the next frame time (the last step is clipped to hit
  it exactly), records per-step diagnostics into a fixed buffer and stops at the first
  fault. The host checks the fault word once per chunk -- never inside it -- and
  re-allocates the neighbour list on overflow (redoing the chunk) or stops with a
  :class:`SimulationError` naming the fault. Frames are handed to a callback as they are
  produced, so an interrupted run keeps what it had.
"""
from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import diagnostics, neighbors, probes, xla
from .state import SEDIMENT, Params, Particles, Static
from .scenes import count_side_walls
from .step import make_step, phase_properties

# fault bits of the per-step fault word
FAULT_OVERFLOW = 1        # neighbour, cell or PPE row (support) capacity exceeded
FAULT_DOMAIN = 2          # a particle left the binning grid / tank domain
FAULT_NONFINITE = 4       # NaN or Inf in the state
FAULT_CG = 8              # PPE solve hit the iteration cap
FAULT_SKIN = 16           # a particle moved more than half the skin in one step
FAULT_DT = 32             # the time step collapsed (the run would crawl or hang)
FAULT_KAPPA = 64          # params.kappa above static.kappa_max (the list would miss neighbours)
FAULT_WALL_OVERFLOW = 128  # a side-wall image list (image or side-pair capacity) exceeded
DT_COLLAPSE = 1e-6        # ... below this fraction of dt_max (not clipped to a frame time)
FAULT_NAMES = {FAULT_OVERFLOW: "neighbour-list overflow", FAULT_DOMAIN: "particle left the domain",
               FAULT_NONFINITE: "NaN/Inf in the state", FAULT_CG: "CG did not converge",
               FAULT_SKIN: "particle moved more than half the neighbour skin in one step",
               FAULT_DT: f"time step collapsed (below {DT_COLLAPSE:g} dt_max, or too small to advance "
                         "the time)",
               FAULT_KAPPA: "params.kappa exceeds static.kappa_max (the neighbour list would "
                            "miss neighbours)",
               FAULT_WALL_OVERFLOW: "side-wall image list overflow"}
#: the list sizes of a Static that a run re-allocates on overflow (in this order in
#: ``Trajectory.reallocations`` and checkpoint.npz)
ALLOCATION_FIELDS = ("capacity", "cell_capacity", "image_capacity", "side_capacity",
                     "support_capacity")


class SimulationError(RuntimeError):
    """A run stopped on a fault; ``trajectory`` holds everything up to the last good frame."""

    def __init__(self, message, *, fault: int, time: float, step: int, trajectory=None):
        super().__init__(message)
        self.fault, self.time, self.step, self.trajectory = fault, time, step, trajectory


def describe_fault(fault: int) -> str:
    return ", ".join(name for bit, name in FAULT_NAMES.items() if fault & bit) or "none"


def time_tolerance(dtype, t_end: float) -> float:
    """Round-off tolerance of the frame times of a run to ``t_end``, s: a state within it
    of a frame time is at that frame."""
    return 8 * float(jnp.finfo(dtype).eps) * max(1.0, t_end)


def make_advance(static: Static):
    """Return ``advance(particles, params, t_stop) -> (particles, record, fault)``:
    neighbour build + one step + per-step diagnostics (pure; jit/vmap/grad-safe)."""
    step_fn = make_step(static)
    grid = neighbors.make_grid(static.domain_lo, static.domain_hi, static.cutoff)
    m = static.n_moving

    def advance(particles: Particles, params: Params, t_stop=jnp.inf):
        particles = phase_properties(particles, params, static.fluid_mass,
                                     static.fluid_rest_density)
        nbrs = neighbors.build(lax.stop_gradient(particles.position), n_rows=m,
                               cutoff=static.cutoff, grid=grid, capacity=static.capacity,
                               cell_capacity=static.cell_capacity)
        new, info = step_fn(particles, nbrs, params, t_stop)
        counts = diagnostics.support_counts(info.end_pairs)
        ke, pe = diagnostics.energy(new.position, new.velocity, new.mass, new.kind, params.gravity)
        sediment_centroid = diagnostics.centroid(new.position[:m], new.kind[:m])
        record = dict(
            time=new.time, dt=info.dt, cg_iterations=info.cg_iterations,
            cg_residual=info.cg_residual, n_free_surface=info.n_free_surface,
            n_interior_flagged=info.n_interior_flagged,
            n_interior_low_density=info.n_interior_low_density, n_unanchored=info.n_unanchored,
            front=diagnostics.front_position(new.position, new.kind, counts, static.dx),
            column_height=diagnostics.column_height(new.position, new.kind, counts, static.dx,
                                                    static.tank[0]),
            sediment_front=diagnostics.front_position(new.position, new.kind, counts, static.dx,
                                                      SEDIMENT),
            sediment_centroid_x=sediment_centroid[0], sediment_centroid_y=sediment_centroid[1],
            kinetic_energy=ke, potential_energy=pe,
            volume=diagnostics.volume(info.interior_number_density, m),
            density_error=info.density_error,
            spray_fraction=diagnostics.spray_fraction(info.end_pairs, new.kind, static.dx),
            closest_pair=diagnostics.closest_pair(lax.stop_gradient(new.position), nbrs.idx,
                                                  static.dx),
            max_speed=info.max_speed, max_displacement=info.max_displacement,
            max_pressure=info.max_pressure,
            min_pressure=info.min_pressure, max_neighbors=jnp.max(nbrs.count),
            probes=probes.sample(static.probes, new, params.kappa * static.dx, static.dx,
                                 params.gravity))
        finite = (jnp.all(jnp.isfinite(new.position)) & jnp.all(jnp.isfinite(new.velocity))
                  & jnp.all(jnp.isfinite(new.pressure)))
        collapsed = (info.dt < DT_COLLAPSE * params.dt_max) & (info.dt < t_stop - particles.time)
        pos = new.position[:m]
        inside = jnp.all((pos > jnp.asarray(static.domain_lo)) & (pos < jnp.asarray(static.domain_hi)))
        # kappa may be traced (grad, vmap): a kappa the list was not built for is a fault
        too_wide = params.kappa > static.kappa_max * (1.0 + 1e-6)
        fault = (jnp.where(nbrs.overflow | info.support_overflow, FAULT_OVERFLOW, 0)
                 | jnp.where(info.image_overflow, FAULT_WALL_OVERFLOW, 0)
                 | jnp.where(too_wide, FAULT_KAPPA, 0)
                 | jnp.where(nbrs.out_of_domain | ~inside, FAULT_DOMAIN, 0)
                 | jnp.where(finite, 0, FAULT_NONFINITE)
                 | jnp.where(info.cg_iterations >= static.cg_maxiter, FAULT_CG, 0)
                 | jnp.where(info.max_displacement > 0.5 * static.skin, FAULT_SKIN, 0)
                 | jnp.where(collapsed | (new.time <= particles.time), FAULT_DT, 0))
        return new, record, fault.astype(jnp.int32)

    return advance


def unroll(static: Static, particles: Particles, params: Params, n_steps: int, *,
            checkpoint: bool = True):
    """Differentiable fixed-length rollout: ``(final, records, faults)``.

    ``records`` is a dict of per-step arrays [n_steps] (see :func:`make_advance`),
    ``faults`` [n_steps] the fault words (check them: a gradient through a faulty run is
    meaningless). Wrap in :func:`jsph.jit` (``jax.jit`` with jsph's compile options) with
    ``static`` and ``n_steps`` static.
    """
    check_params(params, static)
    advance = make_advance(static)

    def body(p, _):
        new, record, fault = advance(p, params)
        return new, (record, fault)

    if checkpoint:
        body = jax.checkpoint(body)
    final, (records, faults) = lax.scan(body, particles, None, length=n_steps)
    return final, records, faults


def make_chunk(static: Static, buffer_steps: int):
    """Jitted ``chunk(particles, params, t_target) -> (particles, records, count, fault)``."""
    return xla.jit(chunk_function(static, buffer_steps))


def chunk_function(static: Static, buffer_steps: int):
    """``chunk(particles, params, t_target) -> (particles, records, count, fault)`` (not
    jitted; :func:`jsph.batch.sweep` vmaps it): steps until ``t_target`` (the last step
    clipped to it), ``buffer_steps`` steps or the first fault; a faulty step is not kept,
    its record is past ``count``. A ``t_target`` at or before ``particles.time`` takes no
    step (a frozen member of a batch)."""
    advance = make_advance(static)

    def chunk(particles, params, t_target):
        template = jax.eval_shape(advance, particles, params, t_target)[1]
        buffer = jax.tree_util.tree_map(
            lambda s: jnp.zeros((buffer_steps,) + s.shape, s.dtype), template)
        eps = 8 * jnp.finfo(particles.position.dtype).eps * jnp.maximum(1.0, t_target)

        def cond(carry):
            p, _, k, fault = carry
            return (p.time < t_target - eps) & (k < buffer_steps) & (fault == 0)

        def body(carry):
            p, buf, k, _ = carry
            new, record, fault = advance(p, params, t_target)
            keep = fault == 0
            p = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), new, p)
            buf = jax.tree_util.tree_map(lambda b, r: b.at[k].set(r), buf, record)
            return p, buf, k + keep.astype(jnp.int32), fault

        p, buf, k, fault = lax.while_loop(
            cond, body, (particles, buffer, jnp.array(0, jnp.int32), jnp.array(0, jnp.int32)))
        return p, buf, k, fault

    return chunk


@dataclass
class Trajectory:
    """What a run produced (host numpy arrays).

    Attributes:
      frames: dict with ``t [F]``, ``position [F,N,2]``, ``velocity [F,N,2]``,
        ``pressure [F,N]``, ``density [F,N]``, ``kind [N]``.
      series: per-step diagnostics, dict of arrays [steps] (see :func:`make_advance`).
      final: the last good :class:`Particles`.
      compile_time_s, wall_time_s: compile and stepping wall time, s (summed over the
        parts of a resumed run).
      reallocations: list of (time, capacity, cell_capacity, image_capacity, side_capacity,
        support_capacity),
        the list re-allocations (:data:`ALLOCATION_FIELDS`).
      fault: 0 if the run completed, else the fault word; ``fault_message``.
      static: the Static the run ended with (after re-allocations).
      completed: the run reached ``t_end``.
      stopped_by: why an incomplete run stopped: ``"fault"``, the ``should_stop`` reason
        (e.g. ``"SIGINT"``) or ``"KeyboardInterrupt"``; None when completed.
    """
    frames: dict
    series: dict
    final: Particles
    compile_time_s: float = 0.0
    wall_time_s: float = 0.0
    reallocations: list = field(default_factory=list)
    fault: int = 0
    fault_message: str = ""
    static: Static | None = None
    completed: bool = False
    stopped_by: str | None = None

    @property
    def steps(self) -> int:
        return int(len(self.series.get("time", [])))

    def stacked_frames(self) -> dict:
        """The frames as arrays, as in ``frames.npz`` (``t [F]``, ``position [F,N,2]``, ...)."""
        out = {k: np.stack(self.frames[k]) for k in FRAME_KEYS}
        out["kind"] = np.asarray(self.frames["kind"])
        return out


FRAME_KEYS = ("t", "position", "velocity", "pressure", "density")


def _frame(p: Particles) -> dict:
    return dict(t=float(p.time), position=np.asarray(p.position), velocity=np.asarray(p.velocity),
                pressure=np.asarray(p.pressure), density=np.asarray(p.density))


def frame_times(t0: float, t_end: float, frame_interval: float, eps: float) -> list:
    """The frame times after ``t0`` up to ``t_end`` (every ``frame_interval``, and ``t_end``
    itself when it is not on that grid), s."""
    n_frames = int(math.floor((t_end + 1e-9) / frame_interval + 1e-9))
    targets = [k * frame_interval for k in range(n_frames + 1) if k * frame_interval > t0 + eps]
    if (not targets or targets[-1] < t_end - 1e-9) and t_end > t0 + eps:
        targets.append(t_end)
    return targets


def _progress_bar(name: str, total: float):
    """A tqdm bar over simulated time, s (advanced to the time reached, never past ``total``)."""
    from tqdm.auto import tqdm
    return tqdm(total=round(max(total, 0.0), 6), unit="s sim", desc=name,
                bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}]")


def _grow(static: Static, fault: int) -> Static:
    """The lists that overflowed (``fault`` bits), 1.5x larger: the neighbour, cell and PPE
    row lists (:data:`FAULT_OVERFLOW`), the side-wall image lists (:data:`FAULT_WALL_OVERFLOW`)."""
    def up(n, multiple=8):
        return int(math.ceil(n * 1.5 / multiple) * multiple)
    if fault & FAULT_OVERFLOW:
        capacity = up(static.capacity)
        static = static.replace(capacity=capacity,
                                cell_capacity=int(math.ceil(static.cell_capacity * 1.5)),
                                support_capacity=min(up(static.support_capacity), capacity))
    if fault & FAULT_WALL_OVERFLOW:
        static = static.replace(image_capacity=up(static.image_capacity, 2),
                                side_capacity=up(static.side_capacity))
    return static


def allocation(static: Static) -> tuple:
    """The list sizes of ``static`` (:data:`ALLOCATION_FIELDS`)."""
    return tuple(int(getattr(static, name)) for name in ALLOCATION_FIELDS)


def check_params(params: Params, static: Static):
    """Raise ``ValueError`` if a concrete ``params.kappa`` exceeds ``static.kappa_max`` (the
    neighbour list, built for ``2 kappa_max dx``, would miss neighbours). Traced values are
    checked inside the step instead (fault :data:`FAULT_KAPPA`)."""
    try:
        kappa = float(params.kappa)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return
    if kappa > static.kappa_max * (1.0 + 1e-6):
        raise ValueError(f"params.kappa = {kappa:g}: must not exceed static.kappa_max = "
                         f"{static.kappa_max:g} (build the scene with solver.kappa_max >= kappa)")


def check_start(particles: Particles, static: Static):
    """Raise ``ValueError`` if a start state has NaN/Inf, a moving particle outside the
    binning grid (a run from it could not keep a good last frame) or side walls other than
    ``Static.n_side_walls`` (the image search's rows)."""
    for name in ("position", "velocity", "pressure"):
        values = np.asarray(getattr(particles, name)).reshape(particles.n, -1)
        bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
        if bad.size:
            raise ValueError(f"start state: {name} of particle {bad[0]} is not finite "
                             f"({bad.size} particles)")
    pos = np.asarray(particles.position)[:static.n_moving]
    bad = np.flatnonzero(~((pos > static.domain_lo) & (pos < static.domain_hi)).all(axis=1))
    if bad.size:
        raise ValueError(f"start state: particle {bad[0]} at {pos[bad[0]].tolist()} m is outside "
                         f"the domain {static.domain_lo} - {static.domain_hi} m")
    side = count_side_walls(np.asarray(particles.position)[static.n_moving:], static.tank)
    if side != static.n_side_walls:
        raise ValueError(f"start state: {side} side-wall particles, but static.n_side_walls = "
                         f"{static.n_side_walls} (build Static with the scene's walls)")


def _start(scene, params: Params, particles: Particles | None, history: Trajectory | None):
    """The checked start state (phase properties from ``params``), the Static and the
    trajectory a run appends to: a new one, or a copy of ``history`` (resume)."""
    static = scene.static if history is None else history.static
    p = particles if particles is not None else (
        scene.particles if history is None else history.final)
    check_start(p, static)
    check_params(params, static)
    p = phase_properties(p, params, static.fluid_mass, static.fluid_rest_density)
    return p, static, _trajectory(p, static, history)


def _trajectory(p: Particles, static: Static, history: Trajectory | None) -> Trajectory:
    """The trajectory a run appends to: a new one, or a copy of ``history`` (resume)."""
    if history is None:
        frames = {k: [] for k in FRAME_KEYS}
        frames["kind"] = np.asarray(p.kind)
        return Trajectory(frames=frames, series={}, final=p, static=static)
    frames = {k: list(history.frames[k]) for k in FRAME_KEYS}
    frames["kind"] = history.frames["kind"]
    return dataclasses.replace(history, frames=frames, series=dict(history.series), final=p,
                               reallocations=list(history.reallocations), fault=0,
                               fault_message="", completed=False, stopped_by=None)


def simulate(scene, params: Params | None = None, *, t_end: float | None = None,
             frame_interval: float | None = None, progress: bool = True,
             on_frame: Callable | None = None, raise_on_fault: bool = True,
             buffer_steps: int = 256, max_capacity: int = 512,
             particles: Particles | None = None, history: Trajectory | None = None,
             should_stop: Callable | None = None):
    """Run a scene to ``t_end`` and return ``(final_particles, trajectory)``.

    Args:
      scene: a :class:`jsph.scenes.Scene`; params: default ``scene.params``;
      t_end, frame_interval: s (defaults from the scene's config).
      on_frame: ``on_frame(index, frame_dict, trajectory)`` for every frame as soon as it
        exists (frame 0: the initial state), with the state and series up to that frame.
      raise_on_fault: raise :class:`SimulationError` (else return with ``trajectory.fault``).
      particles: start state (default the scene's, or ``history.final``; :func:`check_start`).
      history: a :class:`Trajectory` to continue (resume): its frames, series, re-allocations
        and neighbour allocation are kept and extended, as if the run had never stopped.
      should_stop: polled between chunks; a true value ends the run early and is recorded
        as ``trajectory.stopped_by`` (a string such as ``"SIGINT"`` as is).
    """
    params = scene.params if params is None else params
    t_end = scene.config.time.t_end if t_end is None else float(t_end)
    frame_interval = (scene.config.time.frame_interval if frame_interval is None
                      else float(frame_interval))
    p, static, traj = _start(scene, params, particles, history)
    series_chunks = [traj.series] if traj.series else []
    eps = time_tolerance(p.position.dtype, t_end)
    t0 = float(p.time)
    targets = frame_times(t0, t_end, frame_interval, eps)
    if particles is None and history is None:
        _add_frame(traj, p, series_chunks, on_frame)

    def compile_chunk(st):  # compile time is counted apart from the stepping time
        start = _time.perf_counter()
        compiled = make_chunk(st, buffer_steps).lower(
            p, params, jnp.asarray(t_end, p.time.dtype)).compile()
        traj.compile_time_s += _time.perf_counter() - start
        return compiled

    chunk = compile_chunk(static)
    bar = _progress_bar(scene.name, t_end - t0) if progress else None
    wall_start = _stepping_clock(traj)
    try:
        for target in targets:
            while float(p.time) < target - eps:
                reason = should_stop() if should_stop is not None else None
                if reason:
                    traj.stopped_by = reason if isinstance(reason, str) else "should_stop"
                    return _finish(traj, p, series_chunks, wall_start, bar, completed=False)
                new, buf, count, fault = chunk(p, params, jnp.asarray(target, p.time.dtype))
                fault = int(fault)
                if fault & (FAULT_OVERFLOW | FAULT_WALL_OVERFLOW):
                    static = _grow(static, fault)
                    if static.capacity > max_capacity:
                        msg = (f"neighbour list overflow at t = {float(p.time):.4f} s with capacity "
                               f"{traj.static.capacity} (hard limit {max_capacity})")
                        return _fail(traj, p, series_chunks, wall_start, bar, fault, msg,
                                     raise_on_fault)
                    traj.reallocations.append((float(p.time), *allocation(static)))
                    traj.static = static
                    chunk = compile_chunk(static)
                    continue  # redo the chunk from its start state with the larger list
                count = int(count)
                if count == 0 and not fault:
                    break  # within round-off of the target (device and host agree on eps)
                series_chunks.append(jax.tree_util.tree_map(lambda a: np.asarray(a[:count]), buf))
                if bar is not None:  # progress as the time reached, never past the total
                    bar.update(min(round(float(new.time) - t0, 6), bar.total) - bar.n)
                p = new
                if fault:
                    msg = (f"run stopped at t = {float(p.time):.5f} s (step {int(p.step)}): "
                           f"{describe_fault(fault)}")
                    return _fail(traj, p, series_chunks, wall_start, bar, fault, msg,
                                 raise_on_fault)
            _add_frame(traj, p, series_chunks, on_frame)
    except KeyboardInterrupt:
        traj.stopped_by = "KeyboardInterrupt"
        _finish(traj, p, series_chunks, wall_start, bar, completed=False)
        raise
    return _finish(traj, p, series_chunks, wall_start, bar, completed=True)


def _add_frame(traj: Trajectory, particles: Particles, series_chunks, on_frame):
    """Append the frame of ``particles`` and hand it to ``on_frame`` (with the trajectory so
    far: ``traj.final`` and ``traj.series`` up to this frame)."""
    traj.final, traj.series = particles, _collect(series_chunks)
    f = _frame(particles)
    for k, v in f.items():
        traj.frames[k].append(v)
    if on_frame is not None:
        on_frame(len(traj.frames["t"]) - 1, f, traj)


def _collect(series_chunks):
    if not series_chunks:
        return {}
    keys = series_chunks[0].keys()
    return {k: np.concatenate([c[k] for c in series_chunks]) for k in keys}


def _stepping_clock(traj) -> float:
    """Wall clock less the compile time so far, s: a re-allocation's recompile inside the run
    is not stepping time."""
    return _time.perf_counter() - traj.compile_time_s


def _finish(traj, p, series_chunks, wall_start, bar, *, completed):
    traj.wall_time_s += _stepping_clock(traj) - wall_start
    traj.series = _collect(series_chunks)
    traj.final = p
    traj.completed = completed
    if bar is not None:
        bar.close()
    return p, traj


def _fail(traj, p, series_chunks, wall_start, bar, fault, msg, raise_on_fault):
    _finish(traj, p, series_chunks, wall_start, bar, completed=False)
    traj.fault, traj.fault_message, traj.stopped_by = fault, msg, "fault"
    if raise_on_fault:
        raise SimulationError(msg, fault=fault, time=float(p.time), step=int(p.step),
                              trajectory=traj)
    return p, traj
