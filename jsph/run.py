"""A run written to a directory: the glue between config, scene, rollout, io and plotting.

``run_to_directory(config, out)`` writes (docs/output.md):

* ``config.toml`` -- the resolved configuration (every default filled in);
* ``frames.npz`` -- ``t [F]``, ``position [F,N,2]``, ``velocity [F,N,2]``, ``pressure [F,N]``,
  ``density [F,N]``, ``kind [N]``; rewritten as frames arrive;
* ``series.npz`` -- every per-step diagnostic (time, dt, CG iterations, front, ...);
* ``probes.csv``, ``probes.png`` -- with ``[[probes]]``: every probe at every step;
* ``checkpoint.npz`` -- the state to continue from (:mod:`jsph.checkpoint`, ``--resume``);
* ``summary.json`` -- counts, timings, CG statistics, stability, front and column height;
* ``snapshots.png``, ``front.png``, ``height.png``, ``diagnostics.png``; with sediment also
  ``snapshots_phase.png`` (coloured by phase) and ``sediment.png`` (sediment front and
  centroid against the water front);
* ``vtk/frame_XXXX.vtk`` -- ParaView-readable particle frames.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import checkpoint, diagnostics, io, plotting, probes, rollout, scenes, validation
from . import config as config_mod
from .config import Config
from .state import SEDIMENT, WALL

FRAME_WRITE_INTERVAL_S = 2.0  # rewrite frames.npz at most this often (and always at the end)


def summarise(scene, traj, *, t_requested) -> dict:
    """summary.json content from a trajectory (see docs/output.md)."""
    s = traj.series
    frames_t = np.asarray(traj.frames["t"])
    have = len(s.get("time", [])) > 0
    g = scene.geometry
    if have:  # diagnostics at frame times (each frame time is hit exactly by a step)
        k = np.clip(np.searchsorted(s["time"], frames_t - 1e-9), 0, len(s["time"]) - 1)[1:]

        def at_frames(values, start):
            return [[0.0, start]] + [[float(t), float(v)] for t, v in zip(frames_t[1:], values[k])]

        def per_frame_max(values):
            edges = np.r_[0, k + 1]
            return [[float(t), float(np.max(values[a:b])) if b > a else None]
                    for t, a, b in zip(frames_t[1:], edges[:-1], edges[1:])]
    moving = np.asarray(scene.particles.kind) != WALL
    mass = np.asarray(scene.particles.mass)[moving]
    e0 = float(mass.sum() * float(scene.params.gravity)
               * np.average(np.asarray(scene.particles.position)[moving, 1], weights=mass))
    energy = (s["kinetic_energy"] + s["potential_energy"]) if have else np.zeros(0)
    volume = s["volume"] / s["volume"][0] if have else np.zeros(0)
    series = {}
    if have:
        series = dict(
            front=at_frames(s["front"], g.column_width),
            column_height=at_frames(s["column_height"], g.column_height),
            spray_fraction=at_frames(s["spray_fraction"], 0.0),
            volume_relative=at_frames(volume, 1.0),
            energy_relative=at_frames(energy / e0, 1.0),
            interior_free_surface=per_frame_max(s["n_interior_flagged"]),
            cg_iterations=per_frame_max(s["cg_iterations"]))
        if scene.n_sediment > 0:
            p0 = np.asarray(scene.particles.position)[np.asarray(scene.particles.kind) == SEDIMENT]
            series.update(
                sediment_front=at_frames(s["sediment_front"], float(p0[:, 0].max() + 0.5 * g.dx)),
                sediment_centroid_x=at_frames(s["sediment_centroid_x"], float(p0[:, 0].mean())),
                sediment_centroid_y=at_frames(s["sediment_centroid_y"], float(p0[:, 1].mean())))
    summary = dict(
        scene=scene.name, n_fluid=scene.n_fluid, n_sediment=scene.n_sediment, n_wall=scene.n_wall,
        dx=g.dx, steps=traj.steps,
        t_end=float(traj.final.time), t_requested=float(t_requested),
        completed=bool(traj.completed), stable=bool(traj.completed and traj.fault == 0),
        fault=traj.fault_message or None,
        compile_time_s=traj.compile_time_s, wall_time_s=traj.wall_time_s,
        wall_time_per_step_ms=1e3 * traj.wall_time_s / max(traj.steps, 1),
        cg_iterations_mean=float(np.mean(s["cg_iterations"])) if have else None,
        cg_iterations_max=int(np.max(s["cg_iterations"])) if have else None,
        cg_residual_max=float(np.max(s["cg_residual"])) if have else None,
        dt_min=float(np.min(s["dt"])) if have else None,
        dt_max=float(np.max(s["dt"])) if have else None,
        max_density_error=float(np.max(s["density_error"])) if have else None,
        max_spray_fraction=float(np.max(s["spray_fraction"])) if have else None,
        max_interior_free_surface=int(np.max(s["n_interior_flagged"])) if have else None,
        max_interior_low_density=int(np.max(s["n_interior_low_density"])) if have else None,
        max_unanchored=int(np.max(s["n_unanchored"])) if have else None,
        energy_initial=e0,
        energy_max_relative=float(np.max(energy) / e0) if have else None,
        volume_drift_max=float(np.max(np.abs(volume - 1.0))) if have else None,
        max_neighbors=int(np.max(s["max_neighbors"])) if have else None,
        neighbor_capacity=traj.static.capacity if traj.static else scene.static.capacity,
        reallocations=[list(r) for r in traj.reallocations],
        source_term=scene.static.source,
        c=float(scene.params.c),
        **series,
    )
    if have and scene.name == "dam_break":
        summary["front_error_martin_moyce"] = validation.front_error(
            s["time"], s["front"], g.column_width, gravity=float(scene.params.gravity))
        summary["height_error_martin_moyce"] = validation.height_error(
            s["time"], s["column_height"], g.column_width, gravity=float(scene.params.gravity))
    return summary


class _FrameWriter:
    """The files written while a run goes: a VTK file per frame; ``frames.npz`` and then
    ``checkpoint.npz`` (which counts the frames) together, at most every
    ``FRAME_WRITE_INTERVAL_S`` and by :meth:`finish`."""

    def __init__(self, out: Path, config: Config, *, resumed_at, start: dict | None):
        self.out, self.vtk, self.resumed_at = out, config.output.vtk, resumed_at
        self.last_frame = start  # checkpoint arrays of the last frame (the last good state)
        self.last_write = -float("inf")
        if self.vtk:
            (out / "vtk").mkdir(exist_ok=True)

    def on_frame(self, index, frame, traj):
        if self.vtk:
            io.write_vtk(self.out / "vtk" / f"frame_{index:04d}.vtk", frame["position"],
                         dict(velocity=frame["velocity"], pressure=frame["pressure"],
                              density=frame["density"], kind=traj.frames["kind"].astype(np.int32)))
        self.last_frame = checkpoint.arrays(traj, n_frames=index + 1, resumed_at=self.resumed_at)
        now = time.perf_counter()
        if now - self.last_write > FRAME_WRITE_INTERVAL_S:
            self._write(traj.frames, self.last_frame)
            self.last_write = now

    def _write(self, frames, state):
        io.write_frames(self.out / "frames.npz", frames)
        io.write_npz(self.out / "checkpoint.npz", state)

    def finish(self, traj):
        """Final ``frames.npz``, ``checkpoint.npz`` and ``series.npz``. The checkpoint is
        ``traj.final`` (the end, or where an interruption stopped), but after a fault the last
        good frame: the state past it is the one that failed."""
        if traj.fault:
            state = dict(self.last_frame, fault=traj.fault, fault_message=traj.fault_message)
        else:
            state = checkpoint.arrays(traj, n_frames=len(traj.frames["t"]),
                                      resumed_at=self.resumed_at)
        self._write(traj.frames, state)
        if traj.series:
            io.write_npz(self.out / "series.npz", traj.series)


def prepare_resume(out, overrides=()) -> tuple[Config, checkpoint.Saved]:
    """The configuration and saved state to continue the run in ``out`` with ``--set``
    ``overrides`` (only :data:`jsph.config.RESUME_KEYS`). Raises ``ConfigError`` or
    :class:`jsph.checkpoint.ResumeError` (one line) and writes nothing."""
    out = Path(out)
    config_mod.check_resume_overrides(overrides)
    saved = checkpoint.load(out)
    config = config_mod.load(out / "config.toml", overrides)
    if saved.fault:
        raise checkpoint.ResumeError(
            f"--resume {str(out)!r}: the run stopped on a fault ({saved.fault_message}); the same "
            f"physics would repeat it (its last good frame, t = {saved.time:.4f} s, is in "
            "checkpoint.npz)")
    if config.time.t_end < saved.time - _tolerance(config, saved):
        raise checkpoint.ResumeError(
            f"time.t_end = {config.time.t_end!r}: the run in {str(out)!r} is already at "
            f"t = {saved.time:.4f} s; --resume only extends a run")
    return config, saved


def _tolerance(config: Config, saved: checkpoint.Saved) -> float:
    return rollout.time_tolerance(saved.arrays["particles.time"].dtype, config.time.t_end)


def is_complete(config: Config, saved: checkpoint.Saved) -> bool:
    """The saved state has reached ``time.t_end`` (nothing left to resume)."""
    return saved.time >= config.time.t_end - _tolerance(config, saved)


def run_to_directory(config: Config, out, *, progress=True, should_stop=None,
                     config_text: str | None = None, resume: checkpoint.Saved | None = None) -> dict:
    """Build the scene, run it, and write every output file into ``out``.

    ``resume`` (from :func:`prepare_resume`) continues the run saved in ``out`` instead:
    its frames and series are kept and extended, and the result equals a run that was never
    stopped (when the earlier run stopped at a frame time or was interrupted)."""
    out = Path(out)
    scene = scenes.build(config)
    history = None if resume is None else resume.trajectory(scene)
    resumed_at = [] if resume is None else resume.resumed_at + [resume.time]
    io.atomic_write_text(out / "config.toml", config_text or config.to_toml())
    writer = _FrameWriter(out, config, resumed_at=resumed_at,
                          start=None if resume is None else resume.arrays)
    _, traj = rollout.simulate(scene, progress=progress, on_frame=writer.on_frame,
                               raise_on_fault=False, should_stop=should_stop, history=history)
    writer.finish(traj)
    summary = summarise(scene, traj, t_requested=config.time.t_end)
    summary.update(stopped_by=traj.stopped_by, resumed_at=resumed_at)
    io.write_json(out / "summary.json", summary)
    if scene.probe_names and traj.series:
        write_probes(out, scene, traj.series)
    _plot(out, config, scene, traj)
    return dict(summary=summary, trajectory=traj, scene=scene)


def write_probes(out: Path, scene, series: dict):
    """``probes.csv`` (``t`` in s, then one column per probe: Pa or m, every step) and
    ``probes.png``."""
    values = probes.table(scene.probe_names, series)
    header = ",".join(values)
    rows = np.column_stack([np.asarray(v, np.float64) for v in values.values()])
    io.atomic_write_text(out / "probes.csv", header + "\n" + "\n".join(
        ",".join(f"{x:.9g}" for x in row) for row in rows) + "\n")
    kinds = {p.name: p.kind for p in scene.config.probes}
    plotting.probe_series(values, kinds, out / "probes.png", title=f"jsph {scene.name} probes")


def _plot(out: Path, config: Config, scene, traj):
    """``snapshots.png``, ``front.png``, ``height.png``, ``diagnostics.png`` (+ the sediment
    plots when the scene has sediment)."""
    frames = io.read_npz(out / "frames.npz")
    late = [t for t in config.output.snapshot_times if t > float(frames["t"][-1]) + 1e-9]
    if late:
        print(f"jsph: note: snapshot times {late} are after the last frame "
              f"(t = {float(frames['t'][-1]):.3f} s) and are not plotted")
    if len(frames["t"]) > 0:
        plotting.snapshot_grid(frames, config.output.snapshot_times, out / "snapshots.png",
                               field="pressure", geometry=scene.geometry,
                               title=f"jsph {scene.name}, dx = {scene.geometry.dx} m")
    if traj.series:
        s = traj.series
        if scene.name == "dam_break":
            plotting.front_vs_experiment([(np.r_[0.0, s["time"]], np.r_[scene.geometry.column_width, s["front"]])],
                                         scene.geometry.column_width, out / "front.png",
                                         gravity=float(scene.params.gravity),
                                         labels=[f"jsph dx = {scene.geometry.dx} m"])
            plotting.height_vs_experiment(np.r_[0.0, s["time"]],
                                          np.r_[scene.geometry.column_height, s["column_height"]],
                                          scene.geometry.column_width, out / "height.png",
                                          gravity=float(scene.params.gravity))
        plotting.time_series(s, ["dt", "cg_iterations", "n_free_surface", "spray_fraction",
                                 "kinetic_energy", "max_pressure"], out / "diagnostics.png")
    if len(frames["t"]) > 0 and np.any(np.asarray(frames["kind"]) == SEDIMENT):
        plotting.snapshot_grid(frames, config.output.snapshot_times, out / "snapshots_phase.png",
                               field="phase", geometry=scene.geometry,
                               title=f"jsph {scene.name}, c = {float(scene.params.c):g}: "
                                     "sediment (brown) and water (blue)")
        if traj.series:
            s = traj.series
            plotting.curves(
                [(s["time"], s["front"]), (s["time"], s["sediment_front"]),
                 (s["time"], s["sediment_centroid_x"])],
                ["water front", "sediment front", "sediment centroid x"],
                "t [s]", "x [m]", out / "sediment.png")


def validation_rows(scene, frames: dict, series: dict) -> list[dict]:
    """The validation table of a run of ``scene``: dam break against the bundled
    experiments (:func:`jsph.validation.dam_break_report`), a tank at rest against the exact
    layered hydrostatic state (:func:`jsph.validation.hydrostatic_report`). ``frames`` as in
    ``frames.npz`` (stacked arrays), ``series`` as in ``series.npz``."""
    g, gravity = scene.geometry, float(scene.params.gravity)
    if validation.is_buchner(g, scene.probe_names):
        values = probes.table(scene.probe_names, series)
        return validation.buchner_report(series["time"], values, gravity=gravity,
                                         rho=scene.fluid_rest_density,
                                         targets=g.column_height / g.dx >= 79.5)
    if scene.name == "dam_break":
        if abs(g.column_height / g.column_width - 2.0) > 0.05:
            raise ValueError(f"no reference for this dam break: the bundled front and height "
                             f"data are for a column twice as high as wide (n^2 = 2), this one "
                             f"is {g.column_height / g.column_width:.3g}")
        return validation.dam_break_report(series["time"], series["front"],
                                           series["column_height"], g.column_width,
                                           gravity=gravity,
                                           targets=g.dx <= validation.FRONT_TARGET_DX * (1 + 1e-9))
    return validation.hydrostatic_report(
        frames, series, np.asarray(scene.particles.rest_density), frames["kind"],
        scene.static.n_moving, g.dx, gravity, g.column_height)


def validate_directory(out) -> list[dict]:
    """Compare the run in ``out`` with every reference that fits its scene
    (:func:`validation_rows`); writes ``validation.json`` and ``validation.png`` there and
    returns the table rows."""
    out = Path(out)
    for name in ("config.toml", "series.npz", "frames.npz"):
        if not (out / name).is_file():
            raise FileNotFoundError(f"{str(out)!r}: no {name}; is this a jsph run folder?")
    scene = scenes.build(config_mod.load(out / "config.toml"))
    s = io.read_npz(out / "series.npz")
    frames = io.read_npz(out / "frames.npz")
    rows = validation_rows(scene, frames, s)
    g, gravity = scene.geometry, float(scene.params.gravity)
    if validation.is_buchner(g, scene.probe_names):
        plotting.impact_pressure_figure(s["time"], probes.table(scene.probe_names, s),
                                        out / "validation.png", gravity=gravity,
                                        rho=scene.fluid_rest_density,
                                        label=f"jsph, H/dx = {g.column_height / g.dx:.0f}")
    elif scene.name == "dam_break":
        aligned = next((r for r in rows if r["quantity"].startswith("front Z (aligned")), {})
        plotting.validation_figure(np.r_[0.0, s["time"]], np.r_[g.column_width, s["front"]],
                                   np.r_[g.column_height, s["column_height"]], g.column_width,
                                   out / "validation.png", gravity=gravity,
                                   time_shift=aligned.get("shift", 0.0))
    else:
        plotting.hydrostatic_figure(frames, np.asarray(scene.particles.rest_density),
                                    scene.static.n_moving, g.dx, gravity, out / "validation.png")
    io.write_json(out / "validation.json", dict(
        scene=scene.name, dx=g.dx, rows=rows, passed=all(r["passed"] is not False for r in rows),
        front_definition=diagnostics.FRONT_DEFINITION))
    return rows


def _verdict(passed) -> str:
    return "reported" if passed is None else ("pass" if passed else "FAIL")


def format_table(rows) -> str:
    """The validation table as aligned text."""
    head = (f"{'dataset':24s} {'quantity':38s} {'points':>6s} {'mean':>9s} {'max':>9s}  "
            f"{'target':14s} result")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['dataset']:24s} {r['quantity']:38s} {r['points']:6d} {r['mean']:9.4f} "
                     f"{r['max']:9.4f}  {r['target']:14s} {_verdict(r['passed'])}")
    return "\n".join(lines)


def sweep_to_directory(config: Config, values: dict, out, *, progress=True, devices=None) -> dict:
    """Run the grid ``values`` ({name: [v, ...]}, :data:`jsph.batch.PARAM_KEYS`) of
    ``config`` as one batch (:func:`jsph.batch.sweep`) and write into ``out``:

    * ``config.toml`` -- the resolved base configuration;
    * ``sweep.json`` -- ``parameters`` ({name: [values]}), ``devices``, ``wall_time_s`` and
      ``compile_time_s`` of the batch, ``reallocations``, and ``members``: per member its
      ``params`` ({name: value}), ``front`` (and ``sediment_front`` with sediment) as
      ``[[t, x], ...]`` at the frame times, ``stable``, ``status`` ("completed" or the fault),
      ``t_end``, ``steps``, ``wall_time_s`` (the batch's stepping time until the member was
      done), ``cg_iterations_mean``, ``max_spray_fraction``;
    * ``sweep_fronts.png`` -- the front (and sediment front) of every member against time.
    """
    import dataclasses

    from . import batch
    out = Path(out)
    scene, params, particles, labels = batch.members(config, values)
    io.atomic_write_text(out / "config.toml", config.to_toml())
    result = batch.sweep(scene, params, particles=particles, labels=labels, progress=progress,
                         devices=devices)
    entries = []
    for i, (label, traj) in enumerate(zip(labels, result.members)):
        start = batch.member(particles, i)
        member_scene = dataclasses.replace(scene, params=result.member_params(i), particles=start)
        s = summarise(member_scene, traj, t_requested=config.time.t_end)
        entry = dict(index=i, params=label, front=s.get("front", []), stable=s["stable"],
                     status="completed" if s["stable"] else (s["fault"] or "incomplete"),
                     t_end=s["t_end"], steps=s["steps"], wall_time_s=traj.wall_time_s,
                     cg_iterations_mean=s["cg_iterations_mean"],
                     max_spray_fraction=s["max_spray_fraction"])
        if scene.n_sediment > 0:
            entry["sediment_front"] = s.get("sediment_front", [])
        entries.append(entry)
    report = dict(scene=scene.name, dx=scene.geometry.dx, t_requested=config.time.t_end,
                  parameters={k: [float(v) for v in vs] for k, vs in values.items()},
                  devices=result.devices, wall_time_s=result.wall_time_s,
                  compile_time_s=result.compile_time_s,
                  reallocations=[list(r) for r in result.reallocations], members=entries)
    io.write_json(out / "sweep.json", report)
    plotting.sweep_fronts(entries, out / "sweep_fronts.png",
                          title=f"jsph {scene.name} sweep, dx = {scene.geometry.dx} m")
    return dict(report=report, result=result, scene=scene)


def calibrate_to_directory(config: Config, out, *, progress=True) -> dict:
    """The calibration of ``config.calibrate`` (:func:`jsph.calibrate.from_config`), written
    into ``out``:

    * ``config.toml`` -- the resolved configuration;
    * ``calibration.json`` -- ``fitted``, ``initial`` and (synthetic target) ``true`` and
      ``error`` (fitted - true) as {name: value}; ``loss_history``, ``param_history``
      ({name: [values]}), ``grad_norm_history`` (per iteration); ``times``, ``target`` and
      ``predicted`` and ``initial_predicted`` ({observable: [values]}, the fitted and the
      start parameters' rollouts), ``scale``,
      ``time_axis``; for the Martin & Moyce target ``holdout`` and ``holdout_initial``
      ({quantity: error} of the fitted and the start parameters on data not fitted);
      ``iterations`` done, ``status`` ("completed" or the fault), ``wall_time_s``
      (iterations), ``compile_time_s``, ``max_steps``, ``reallocations``;
    * ``calibration.png`` -- loss, parameters and observables (:func:`plotting.calibration_figure`).
    """
    from . import calibrate
    out = Path(out)
    io.atomic_write_text(out / "config.toml", config.to_toml())
    cal = calibrate.from_config(config, progress=progress)
    fit = cal.fit
    report = dict(
        scene=cal.scene.name, dx=cal.scene.geometry.dx, target_kind=config.calibrate.target,
        fitted=fit.fitted, initial=fit.initial, loss_history=fit.loss_history,
        param_history=fit.param_history, grad_norm_history=fit.grad_norm_history,
        times=cal.times, time_axis=cal.time_axis,
        target={k: v.tolist() for k, v in cal.target.items()},
        predicted={k: v.tolist() for k, v in cal.predicted.items()},
        initial_predicted={k: v.tolist() for k, v in cal.initial_predicted.items()},
        scale={k: np.asarray(v).tolist() for k, v in cal.scale.items()},
        iterations=len(fit.loss_history),
        status="completed" if not fit.fault_message else fit.fault_message,
        wall_time_s=fit.wall_time_s, compile_time_s=fit.compile_time_s,
        max_steps=fit.max_steps, reallocations=[list(r) for r in fit.reallocations])
    if cal.true is not None:
        report["true"] = dict(cal.true)
        report["error"] = {n: v - cal.true[n] for n, v in fit.fitted.items() if n in cal.true}
    if cal.holdout is not None:
        report["holdout"], report["holdout_initial"] = cal.holdout, cal.holdout_initial
    io.write_json(out / "calibration.json", report)
    plotting.calibration_figure(report, out / "calibration.png")
    return dict(report=report, calibration=cal)
