"""Batch sweeps: many parameter sets run as one compiled computation, sharded over devices.

:func:`sweep` runs a batch of :class:`~jsph.state.Params` (every leaf a ``[B]`` array) on
one scene: the chunk of :mod:`jsph.rollout` (a ``lax.while_loop`` to the next frame time)
is ``jax.vmap``-ed over the batch and, with several devices, ``jax.shard_map``-ed over a
one-axis mesh ``("batch",)`` so that each device steps its own members with no
communication between devices. Each member keeps its own adaptive time step and stops at
every frame time and at ``t_end``; a member that has arrived, or that faulted, is frozen
(its target time is its own time, so its loop takes no step) while the others go on. One
neighbour allocation serves the batch: an overflow in any member grows the lists for all
and redoes that chunk (members that did not overflow redo the same steps). Any other
fault stops only its member, reported with the member's index; the others' results are
unaffected.

:func:`members` builds a grid of parameter values from a configuration, each member's
start state and parameters exactly as ``jsph run CONFIG --set ...`` would, so that a
member of a sweep equals its individual run (to float round-off: vmapped reductions may
group sums differently).

Several hosts: call ``jax.distributed.initialize()`` in every process first; ``sweep``
then lays the batch over ``jax.devices()`` (all hosts' devices), each process builds the
same host arrays (same config, same grid) and the results are gathered to every process.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import time as _time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import rollout, xla
from .config import PARAM_KEYS, Config, ConfigError, loads as loads_config
from .state import Params, Particles, Static
from .step import phase_properties

#: PARAM_KEYS (from jsph.config): sweepable parameter -> its configuration key (``--param``)
_GROW = rollout.FAULT_OVERFLOW | rollout.FAULT_WALL_OVERFLOW


@dataclass
class SweepResult:
    """What a sweep produced.

    Attributes:
      members: one :class:`jsph.rollout.Trajectory` per member (frames, series, fault,
        ``completed``; ``wall_time_s`` is the batch's stepping time until this member was
        done -- arrived at ``t_end`` or faulted).
      params: the batched :class:`Params` (leaves ``[B]``).
      labels: per member ``{name: value}`` of the swept parameters (from :func:`members`),
        else ``{}`` each.
      static: the Static the batch ended with (after re-allocations).
      compile_time_s, wall_time_s: the batch's compile and stepping wall time, s.
      devices: number of devices the batch was laid over.
      reallocations: (time, capacity, cell_capacity, image_capacity, side_capacity,
        support_capacity) per
        re-allocation (:data:`jsph.rollout.ALLOCATION_FIELDS`); time is the batch's slowest
        member's.
    """
    members: list
    params: Params
    labels: list
    static: Static
    compile_time_s: float = 0.0
    wall_time_s: float = 0.0
    devices: int = 1
    reallocations: list = field(default_factory=list)

    def __len__(self):
        return len(self.members)

    def __getitem__(self, i):
        return self.members[i]

    @property
    def faults(self) -> np.ndarray:
        """Fault word per member, [B] (0: completed)."""
        return np.array([m.fault for m in self.members], np.int64)

    @property
    def completed(self) -> np.ndarray:
        return np.array([m.completed for m in self.members])

    def member_params(self, i: int) -> Params:
        """Member ``i``'s parameters as a Params of scalars."""
        return member(self.params, i)


def grid(values: dict) -> list[dict]:
    """The product of ``{name: [v1, v2, ...]}`` as a list of ``{name: value}`` (the first
    name varies slowest). Names must be in :data:`PARAM_KEYS`."""
    if not values:
        raise ConfigError(f"a sweep needs at least one parameter; allowed: {sorted(PARAM_KEYS)}")
    for name, vals in values.items():
        if name not in PARAM_KEYS:
            raise ConfigError(f"sweep parameter {name!r} is not a Params field; allowed: "
                              f"{sorted(PARAM_KEYS)} (shape-fixing settings such as scene.dx "
                              "cannot be swept in one batch)")
        if len(vals) == 0:
            raise ConfigError(f"sweep parameter {name!r} has no values")
    names = list(values)
    return [dict(zip(names, combo)) for combo in itertools.product(*(values[n] for n in names))]


def labels_of(values) -> list[dict]:
    """The members of a sweep as ``{name: value}`` dicts: the grid of a ``{name: [v1, ...]}``
    dict (:func:`grid`), or a list of ``{name: value}`` dicts (any set of points, e.g. the
    lines and planes of a stability map) checked name by name."""
    if isinstance(values, dict):
        return grid(values)
    labels = [dict(label) for label in values]
    if not labels:
        raise ConfigError("a sweep needs at least one member")
    for label in labels:
        for name in label:
            if name not in PARAM_KEYS:
                raise ConfigError(f"sweep parameter {name!r} is not a Params field; allowed: "
                                  f"{sorted(PARAM_KEYS)}")
    return labels


def member_configs(config: Config, values) -> tuple[list, list]:
    """``(labels, configs)``: the members of ``values`` (:func:`labels_of`: a grid dict or a
    list of points) and each member's configuration, ``config`` with ``--set KEY=value`` for
    its values (each checked as a ``jsph run --set`` would be: :class:`ConfigError` naming
    the field and its range)."""
    labels = labels_of(values)
    kappas = [label["kappa"] for label in labels if "kappa" in label]
    if kappas and len(set(kappas)) > 1 and config.solver.kappa_max is None:
        raise ConfigError(
            f"--param kappa: set solver.kappa_max >= {max(kappas)!r} (the largest "
            "swept kappa) so that every member shares one neighbour list, e.g. "
            f"--set solver.kappa_max={max(kappas)!r}")
    courants = {label.get("courant", config.time.courant) for label in labels}
    if len(courants) > 1 and config.solver.skin is None:
        from .scenes import skin_in_dx
        need = max(skin_in_dx(dataclasses.replace(
            config, time=dataclasses.replace(config.time, courant=c))) for c in courants)
        raise ConfigError(
            f"--param courant: set solver.skin >= {need:g} (dx; the skin the largest Courant "
            "number needs) so that every member shares one neighbour list, e.g. "
            f"--set solver.skin={need:g}")
    text = config.to_toml()
    configs = [loads_config(text, [f"{PARAM_KEYS[name]}={float(value)!r}"
                                   for name, value in label.items()]) for label in labels]
    return labels, configs


def members(config: Config, values):
    """Scenes for a grid (or a list, :func:`labels_of`) of swept parameters:
    ``(scene, params, particles, labels)``.

    Each member is built from its configuration (:func:`member_configs`) exactly as its
    own ``jsph run`` would be: its Params and its start state (masses from c, the
    hydrostatic warm start from c and gravity, the density from kappa). ``scene`` is the
    first member's; ``params`` and ``particles`` are stacked over members (leading axis
    B). Raises :class:`ConfigError` if a member's Static differs from the first's (the
    members of one batch share their shapes).
    """
    from . import scenes
    labels, configs = member_configs(config, values)
    built = [scenes.build(c) for c in configs]
    first = built[0]
    for label, scene in zip(labels, built):
        if scene.static != first.static:
            diff = [f.name for f in dataclasses.fields(Static)
                    if getattr(scene.static, f.name) != getattr(first.static, f.name)]
            raise ConfigError(f"sweep member {label} needs a different Static ({', '.join(diff)}) "
                              "from the first member; members of one batch share their shapes")
    return (first, _stack([s.params for s in built]), _stack([s.particles for s in built]),
            labels)


def member(tree, i: int):
    """Member ``i`` of a pytree with a leading batch axis."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def _batch_size(params: Params) -> int:
    sizes = {np.shape(leaf) for leaf in jax.tree_util.tree_leaves(params)}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1:
        raise ValueError(f"params: every leaf must be a 1-D array of the batch size, got shapes "
                         f"{sorted(sizes)} (broadcast scalars with jnp.full((B,), value))")
    return int(next(iter(sizes))[0])


def _host(x) -> np.ndarray:
    """A (possibly sharded, possibly multi-host) array as a host numpy array."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


class _Layout:
    """The batch laid over ``devices`` (padded to a multiple of their number)."""

    def __init__(self, devices, batch: int):
        self.n_devices = max(1, min(len(devices), batch))
        self.padded = int(math.ceil(batch / self.n_devices) * self.n_devices)
        self.mesh = Mesh(np.asarray(devices[:self.n_devices]), ("batch",))
        self.sharding = NamedSharding(self.mesh, PartitionSpec("batch"))

    def pad(self, tree):
        """Pad the leading axis with copies of member 0 (frozen: never stepped)."""
        def one(x):
            x = np.asarray(x)
            extra = self.padded - x.shape[0]
            return np.concatenate([x, np.repeat(x[:1], extra, axis=0)]) if extra else x
        return jax.tree_util.tree_map(one, tree)

    def put(self, tree):
        """Host arrays -> global arrays sharded over the batch axis (every process holds
        the whole host array)."""
        def one(x):
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, self.sharding, lambda idx: x[idx])
        return jax.tree_util.tree_map(one, tree)

    def compile(self, static: Static, buffer_steps: int, args):
        fn = jax.vmap(rollout.chunk_function(static, buffer_steps))
        if self.n_devices > 1:
            spec = PartitionSpec("batch")
            fn = jax.shard_map(fn, mesh=self.mesh, in_specs=spec, out_specs=spec,
                               check_vma=False)
        return xla.jit(fn).lower(*args).compile()


def sweep(scene, params: Params, t_end: float | None = None, *,
          particles: Particles | None = None, labels: list | None = None,
          frame_interval: float | None = None, progress: bool = True, devices=None,
          buffer_steps: int = 256, max_capacity: int = 512) -> SweepResult:
    """Run every member of a parameter batch to ``t_end`` as one computation.

    Args:
      scene: the :class:`jsph.scenes.Scene` (its Static is shared by the batch).
      params: a :class:`Params` whose leaves are ``[B]`` arrays.
      t_end, frame_interval: s (defaults from the scene's config); frames at the same times
        as :func:`jsph.simulate`.
      particles: start states with a leading batch axis (default: the scene's particles
        for every member; :func:`members` gives each member its own).
      labels: per member ``{name: value}`` kept in the result.
      devices: the devices to lay the batch over (default ``jax.devices()``; on a CPU,
        ``jax.config.update("jax_num_cpu_devices", n)`` before JAX starts gives n).
      max_capacity: the neighbour capacity a member may need at most; a member that needs
        more faults with an overflow (the others go on).

    Returns a :class:`SweepResult`; a member's fault never raises (see ``result.faults``).
    """
    b = _batch_size(params)
    static = scene.static
    t_end = scene.config.time.t_end if t_end is None else float(t_end)
    frame_interval = (scene.config.time.frame_interval if frame_interval is None
                      else float(frame_interval))
    dtype = static.float_dtype
    params = jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), params)
    if particles is None:
        particles = jax.tree_util.tree_map(lambda x: np.stack([np.asarray(x)] * b),
                                           scene.particles)
    for i in range(b):
        try:
            rollout.check_start(member(particles, i), static)
            rollout.check_params(member(params, i), static)
        except ValueError as err:
            raise ValueError(f"sweep member {i}: {err}") from None
    start = jax.jit(jax.vmap(lambda p, prm: phase_properties(
        p, prm, static.fluid_mass, static.fluid_rest_density)))(particles, params)
    start = jax.tree_util.tree_map(np.asarray, start)
    t0 = float(np.max(start.time))
    if np.ptp(start.time) > 0:
        raise ValueError("sweep: every member must start at the same time, got "
                         f"{start.time.min():g} - {start.time.max():g} s")
    eps = rollout.time_tolerance(dtype, t_end)
    targets = rollout.frame_times(t0, t_end, frame_interval, eps)
    layout = _Layout(jax.devices() if devices is None else list(devices), b)
    labels = list(labels) if labels is not None else [{} for _ in range(b)]
    trajs = [rollout._trajectory(member(start, i), static, None)
             for i in range(b)]
    result = SweepResult(members=trajs, params=params, labels=labels, static=static,
                         devices=layout.n_devices)
    _Batch(result, layout, start, buffer_steps, max_capacity, eps).run(
        targets, t_end, progress, scene.name)
    return result


class _Batch:
    """The host loop of :func:`sweep` (the batch's state between chunks)."""

    def __init__(self, result: SweepResult, layout: _Layout, start, buffer_steps, max_capacity,
                 eps):
        self.result, self.layout, self.eps = result, layout, eps
        self.buffer_steps, self.max_capacity = buffer_steps, max_capacity
        b = len(result.members)
        self.alive = np.zeros(layout.padded, bool)
        self.alive[:b] = True
        self.series = [[] for _ in range(b)]
        self.state = layout.put(layout.pad(start))
        self.params = layout.put(layout.pad(result.params))
        self.times = np.asarray(layout.pad(start.time))
        for i, traj in enumerate(result.members):
            rollout._add_frame(traj, traj.final, self.series[i], None)
        self.chunk = self._compile(result.static)

    def _targets(self, target):
        return self.layout.put(np.where(self.need, target, self.times).astype(self.times.dtype))

    def _compile(self, static):
        clock = _time.perf_counter()
        times = self.layout.put(self.times)  # target arrays of the right shape and sharding
        compiled = self.layout.compile(static, self.buffer_steps, (self.state, self.params, times))
        self.result.compile_time_s += _time.perf_counter() - clock
        return compiled

    def run(self, targets, t_end, progress, name):
        bar = rollout._progress_bar(f"{name} x{len(self.result.members)}",
                                     t_end - float(self.times[0])) \
            if progress else None
        self.wall_start = _time.perf_counter() - self.result.compile_time_s
        t_start = float(self.times[0])
        try:
            for target in targets:
                self.need = self.alive & (self.times < target - self.eps)
                while self.need.any():
                    self._advance(target)
                for i in np.flatnonzero(self.alive[:len(self.result.members)]):
                    traj = self.result.members[i]
                    rollout._add_frame(traj, self._member(i), self.series[i], None)
                if bar is not None and self.alive.any():
                    reached = float(np.min(self.times[self.alive])) - t_start
                    bar.update(min(round(reached, 6), bar.total) - bar.n)
        finally:
            if bar is not None:
                bar.close()
        now = self._clock()
        for i, traj in enumerate(self.result.members):
            if self.alive[i]:
                self._done(i, now, completed=True)
        self.result.wall_time_s = now

    def _clock(self):
        return _time.perf_counter() - self.result.compile_time_s - self.wall_start

    def _member(self, i) -> Particles:
        return member(self.host_state, i)

    @property
    def host_state(self):
        if getattr(self, "_host_state", None) is None:
            self._host_state = jax.tree_util.tree_map(_host, self.state)
        return self._host_state

    def _advance(self, target):
        """One chunk for the members that still need to reach ``target``."""
        new, buf, count, fault = self.chunk(self.state, self.params, self._targets(target))
        fault, count = _host(fault), _host(count)
        grow = fault & _GROW
        if grow.any():
            self._grow(np.bitwise_or.reduce(grow[self.need]), grow)
            return  # redo the chunk from its start state with the larger lists
        buf = jax.tree_util.tree_map(_host, buf)
        self.state, self._host_state = new, None
        self.times = _host(new.time)
        b = len(self.result.members)
        for i in np.flatnonzero(self.need[:b]):
            if count[i]:
                self.series[i].append(jax.tree_util.tree_map(lambda a: a[i, :count[i]], buf))
            if fault[i]:
                traj = self.result.members[i]
                traj.fault = int(fault[i])
                traj.fault_message = (f"member {i}: run stopped at t = {self.times[i]:.5f} s "
                                      f"(step {int(_host(new.step)[i])}): "
                                      f"{rollout.describe_fault(int(fault[i]))}")
                self._done(i, self._clock(), completed=False)
        # arrived (or within round-off of the target: no step taken and no fault)
        self.need &= (self.times < target - self.eps) & (count > 0) & self.alive

    def _grow(self, bits, grow):
        result = self.result
        static = rollout._grow(result.static, int(bits))
        if static.capacity > self.max_capacity:  # members that need more fault; others go on
            b = len(result.members)
            for i in np.flatnonzero(self.need[:b] & (grow[:b] != 0)):
                traj = result.members[i]
                traj.fault = int(grow[i])
                traj.fault_message = (f"member {i}: neighbour list overflow at t = "
                                      f"{self.times[i]:.4f} s with capacity "
                                      f"{result.static.capacity} (hard limit {self.max_capacity})")
                self._done(i, self._clock(), completed=False)
            self.need &= self.alive
            return
        result.reallocations.append((float(np.min(self.times[self.need])),
                                     *rollout.allocation(static)))
        result.static = static
        self.chunk = self._compile(static)

    def _done(self, i, wall, *, completed):
        traj = self.result.members[i]
        self.alive[i] = False
        traj.final = self._member(i)
        traj.series = rollout._collect(self.series[i])
        traj.static = self.result.static
        traj.completed = completed
        traj.stopped_by = None if completed else "fault"
        traj.wall_time_s = wall
        traj.compile_time_s = self.result.compile_time_s
