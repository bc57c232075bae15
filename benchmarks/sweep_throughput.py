"""Throughput of a sweep: B values of c as one batch (jsph.sweep) against B runs one after another.

Usage: python benchmarks/sweep_throughput.py [--values 1,1.5,2,2.65,3,4,6,8] [--t-end 0.3]
                                              [--repeats 2] [--json docs/sweep_throughput.json]
                                              [--doc docs/performance.md] [--render]

The sediment dam break (configs/dam_break_sediment.toml, dx = 0.008 m) for every value of c,
in one process: first each member's own ``jsph.simulate`` run, one after another, then the
batch (``jsph.sweep_members`` + ``jsph.sweep``) laid over one CPU device per core
(``jax_num_cpu_devices``, set before JAX starts). Stepping wall times are medians of
``--repeats``; compile times are reported apart. Each member of the batch is checked
against its own run (front at t_end). Writes the JSON and the block ``sweep-throughput``
of docs/performance.md (``--render`` rewrites the block from the JSON).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dam_break_sediment.toml"


def measure(values, t_end: float, repeats: int) -> dict:
    import jax
    import numpy as np

    from jsph import batch, config, rollout, scenes
    cfg = config.load(CONFIG, [f"time.t_end={t_end!r}"])
    seq_wall, seq_compile, seq_front, seq_steps = [], [], [], []
    for c in values:
        scene = scenes.build(config.loads(cfg.to_toml(), [f"physics.c={c!r}"]))
        walls = []
        for _ in range(repeats):
            _, traj = rollout.simulate(scene, progress=False)
            walls.append(traj.wall_time_s)
        seq_wall.append(statistics.median(walls))
        seq_compile.append(traj.compile_time_s)
        seq_front.append(float(traj.series["front"][-1]))
        seq_steps.append(traj.steps)
        print(f"c = {c:g}: {seq_wall[-1]:.1f} s stepping, {traj.steps} steps", flush=True)
    scene, params, particles, labels = batch.members(cfg, {"c": list(values)})
    walls, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = batch.sweep(scene, params, particles=particles, labels=labels, progress=False)
        total = time.perf_counter() - start
        walls.append(result.wall_time_s)
        print(f"batch: {result.wall_time_s:.1f} s stepping, {result.compile_time_s:.1f} s "
              f"compile ({total:.1f} s in all)", flush=True)
    gap = max(abs(float(m.series["front"][-1]) - f) for m, f in zip(result.members, seq_front))
    batch_wall = statistics.median(walls)
    return dict(
        config=str(CONFIG.relative_to(ROOT)), dx=cfg.scene.dx, t_end=t_end, values=list(values),
        n_moving=scene.static.n_moving, repeats=repeats, devices=result.devices,
        cores=os.cpu_count(), device_kind=jax.devices()[0].device_kind,
        sequential_wall_s=seq_wall, sequential_compile_s=seq_compile, sequential_steps=seq_steps,
        batch_wall_s=batch_wall, batch_compile_s=result.compile_time_s,
        batch_steps=[m.steps for m in result.members],
        batch_faults=result.faults.tolist(),
        speedup=sum(seq_wall) / batch_wall,
        speedup_with_compile=(sum(seq_wall) + sum(seq_compile))
        / (batch_wall + result.compile_time_s),
        front_gap_m=gap, front_gap_dx=gap / cfg.scene.dx,
        cg_mean_batch=[float(np.mean(m.series["cg_iterations"])) for m in result.members])


def block(r: dict) -> str:
    return (
        f"Sweep of {len(r['values'])} values of c (c = {', '.join(f'{v:g}' for v in r['values'])}), "
        f"sediment dam break, dx = {r['dx']} m ({r['n_moving']} moving particles), to "
        f"t = {r['t_end']:g} s, {r['cores']}-core CPU, median of {r['repeats']}:\n\n"
        "| | stepping wall time (s) | compile (s) |\n|---|---|---|\n"
        f"| {len(r['values'])} runs one after another (`jsph.simulate`) | "
        f"{sum(r['sequential_wall_s']):.1f} | {sum(r['sequential_compile_s']):.1f} |\n"
        f"| one batch (`jsph.sweep`, {r['devices']} CPU devices) | {r['batch_wall_s']:.1f} | "
        f"{r['batch_compile_s']:.1f} |\n\n"
        f"Batch speed-up: **{r['speedup']:.2f}x** stepping, {r['speedup_with_compile']:.2f}x "
        f"with compilation. Largest front difference between a member and its own run at "
        f"t_end: {r['front_gap_dx']:.1e} dx (float32 round-off, grown by the flow). Written by "
        "`benchmarks/sweep_throughput.py` (`docs/sweep_throughput.json`).\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--values", default="1,1.5,2,2.65,3,4,6,8")
    ap.add_argument("--t-end", type=float, default=0.3)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default=str(ROOT / "docs" / "sweep_throughput.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--render", action="store_true", help="rewrite the block from the JSON")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if args.render:
        result = json.loads(Path(args.json).read_text())
    else:
        import jax
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
        from jsph import io
        result = measure([float(v) for v in args.values.split(",")], args.t_end, args.repeats)
        io.write_json(args.json, result)
    from jsph.io import write_marker_block
    write_marker_block(args.doc, "sweep-throughput", block(result))
    print(block(result))


if __name__ == "__main__":
    main()
