"""A run written to a directory: the glue between config, scene, rollout, io and plotting.

``run_to_directory(config, out)`` writes (DESIGN.md §5):

* ``config.toml`` -- the resolved configuration (every default filled in);
* ``frames.npz`` -- ``t [F]``, ``position [F,N,2]``, ``velocity [F,N,2]``, ``pressure [F,N]``,
  ``density [F,N]``, ``kind [N]``; rewritten as frames arrive;
* ``series.npz`` -- every per-step diagnostic (time, dt, CG iterations, front, ...);
* ``summary.json`` -- counts, timings, CG statistics, stability, front and column height;
* ``snapshots.png``, ``front.png``, ``height.png``, ``diagnostics.png``;
* ``vtk/frame_XXXX.vtk`` -- ParaView-readable particle frames.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import io, plotting, rollout, scenes, validation
from .config import Config
from .state import WALL

FRAME_WRITE_INTERVAL_S = 2.0  # rewrite frames.npz at most this often (and always at the end)


def summarise(scene, traj, *, t_requested) -> dict:
    """summary.json content from a trajectory (see README, 'Output files')."""
    s = traj.series
    frames_t = np.asarray(traj.frames["t"])
    have = len(s.get("time", [])) > 0
    # diagnostics at frame times (each frame time is hit exactly by a step)
    if have:
        k = np.searchsorted(s["time"], frames_t - 1e-9)
        k = np.clip(k, 0, len(s["time"]) - 1)
        front = [[float(t), float(x)] for t, x in zip(frames_t[1:], s["front"][k[1:]])]
        height = [[float(t), float(x)] for t, x in zip(frames_t[1:], s["column_height"][k[1:]])]
        spray = [[float(t), float(x)] for t, x in zip(frames_t[1:], s["spray_fraction"][k[1:]])]
    else:
        front, height, spray = [], [], []
    g = scene.geometry
    x0 = g.column_width
    h0 = g.column_height
    front = [[0.0, x0]] + front
    height = [[0.0, h0]] + height
    energy = (s["kinetic_energy"] + s["potential_energy"]) if have else np.zeros(0)
    e0 = float(np.asarray(scene.particles.mass)[np.asarray(scene.particles.kind) != WALL].sum()
               * float(scene.params.gravity)
               * np.asarray(scene.particles.position)[np.asarray(scene.particles.kind) != WALL, 1].mean())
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
        max_neighbors=int(np.max(s["max_neighbors"])) if have else None,
        neighbor_capacity=traj.static.capacity if traj.static else scene.static.capacity,
        reallocations=[list(r) for r in traj.reallocations],
        source_term=scene.static.source,
        front=front, column_height=height, spray_fraction=spray,
    )
    if have and scene.name == "dam_break":
        summary["front_error_martin_moyce"] = validation.front_error(
            s["time"], s["front"], g.column_width, gravity=float(scene.params.gravity))
        summary["height_error_martin_moyce"] = validation.height_error(
            s["time"], s["column_height"], g.column_width, gravity=float(scene.params.gravity))
    return summary


def run_to_directory(config: Config, out, *, progress=True, should_stop=None,
                     config_text: str | None = None) -> dict:
    """Build the scene, run it, and write every output file into ``out``."""
    out = Path(out)
    io.atomic_write_text(out / "config.toml", config_text or config.to_toml())
    scene = scenes.build(config)
    vtk_dir = out / "vtk"
    if config.output.vtk:
        vtk_dir.mkdir(exist_ok=True)
    last_write = [0.0]

    def on_frame(index, frame, traj):
        if config.output.vtk:
            kind = traj.frames["kind"]
            io.write_vtk(vtk_dir / f"frame_{index:04d}.vtk", frame["position"],
                         dict(velocity=frame["velocity"], pressure=frame["pressure"],
                              density=frame["density"], kind=kind.astype(np.int32)))
        now = time.perf_counter()
        if now - last_write[0] > FRAME_WRITE_INTERVAL_S:
            io.write_frames(out / "frames.npz", traj.frames)
            last_write[0] = now

    _, traj = rollout.simulate(scene, progress=progress, on_frame=on_frame,
                               raise_on_fault=False, should_stop=should_stop)
    io.write_frames(out / "frames.npz", traj.frames)
    if traj.series:
        np.savez(out / "series.npz", **traj.series)
    summary = summarise(scene, traj, t_requested=config.time.t_end)
    io.write_json(out / "summary.json", summary)
    frames = io.read_frames(out / "frames.npz")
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
    return dict(summary=summary, trajectory=traj, scene=scene)
