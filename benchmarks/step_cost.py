"""Cost per step of solver variants, measured in one process (ratios are what to compare).

Usage: python benchmarks/step_cost.py [N_STEPS] [REPEATS] [VARIANT ...] [--doc docs/performance.md]
                                      [--json docs/step_cost.json] [--render]

Each variant is a comma-separated list of ``--set`` overrides of ``configs/dam_break.toml``
(the empty string is the default). The default variants are the default solver, the soft
free surface (``solver.free_surface="soft"``, the differentiable indicator) and the
divergence-free source (``solver.source="divergence_free"``). Every variant runs
``N_STEPS`` (default 300) steps of the dam break from t = 0 under
``jax.jit(rollout.unroll)``; the first call (compile + run) is reported separately and the
run time is the median of ``REPEATS`` (default 3) further calls. Prints ms per step, CG
iterations per step and the ratio to the first variant, writes them with the machine
(``platform``, CPU count, load average, JAX backend) to ``docs/step_cost.json`` and
replaces the table between ``<!-- speed:start -->`` and ``<!-- speed:end -->`` in docs/performance.md
(``--render`` rewrites the block from the JSON without running).
"""
import argparse
import json
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

import jax
import numpy as np

from jsph import config, rollout, scenes
from jsph.io import write_marker_block

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ["", 'solver.free_surface="soft"', 'solver.source="divergence_free"']


def time_unroll(static, particles, params, n_steps: int, repeats: int):
    """``jax.jit(rollout.unroll)`` of ``n_steps``: ``(first call s, median of repeats s,
    records, OR of the fault words)``; the first call compiles."""
    run = jax.jit(lambda p, q: rollout.unroll(static, p, q, n_steps, checkpoint=False))
    t0 = time.perf_counter()
    _, records, faults = jax.block_until_ready(run(particles, params))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(particles, params))
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), records, int(np.bitwise_or.reduce(np.asarray(faults)))


def measure(overrides, n_steps, repeats):
    # a fixed-length unroll cannot re-allocate the neighbour list: give it room up front
    scene = scenes.build(config.load(ROOT / "configs" / "dam_break.toml",
                                     ["solver.neighbor_capacity=64", *overrides]))
    first, median, records, word = time_unroll(scene.static, scene.particles, scene.params,
                                               n_steps, repeats)
    assert word == 0, f"{overrides}: fault word {word} ({rollout.describe_fault(word)})"
    return dict(first_call_s=first, run_s=median,
                cg_per_step=float(np.mean(np.asarray(records["cg_iterations"]))),
                n_particles=int(scene.static.n), n_moving=int(scene.static.n_moving),
                dx=scene.geometry.dx, dtype=scene.static.dtype)


def machine() -> dict:
    try:
        commit = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT,
                                capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    return dict(processor=platform.processor() or platform.machine(), system=platform.system(),
                python=platform.python_version(), cpu_count=os.cpu_count(),
                load_average=list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
                jax=jax.__version__, backend=jax.default_backend(),
                device=str(jax.devices()[0].device_kind), commit=commit)


def table(result) -> str:
    m, rows = result["machine"], result["variants"]
    lines = ["| variant | ms/step | CG iterations/step | ratio |", "|---|---|---|---|"]
    for r in rows:
        name = "default" if not r["variant"] else "`" + r["variant"].replace(",", "`, `") + "`"
        lines.append(f"| {name} | {r['ms_per_step']:.1f} | {r['cg_per_step']:.1f} | "
                     f"{r['ratio']:.2f} |")
    first = rows[0]
    device = m["backend"] if m["device"] == m["backend"] else f"{m['backend']} ({m['device']})"
    load = ("" if m["load_average"] is None
            else f", load average {m['load_average'][0]:.1f} at the start")
    return ("\n".join(lines) + f"\n\n{result['n_steps']} dam-break steps from t = 0 at "
            f"dx = {first['dx']:g} m ({first['n_moving']} moving of {first['n_particles']} "
            f"particles, {first['dtype']}), median of {result['repeats']} runs after compilation, "
            f"one process; JAX {m['jax']} on {device} ({m['processor']}, {m['cpu_count']} "
            f"CPUs{load}), commit {m['commit']}. Written by "
            "`benchmarks/step_cost.py` (also `docs/step_cost.json`).\n")



def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("n_steps", nargs="?", type=int, default=300)
    ap.add_argument("repeats", nargs="?", type=int, default=3)
    ap.add_argument("variants", nargs="*", default=None)
    ap.add_argument("--doc", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "step_cost.json"))
    ap.add_argument("--render", action="store_true",
                    help="rewrite the docs block from the JSON; run nothing")
    args = ap.parse_args()
    if args.render:
        write_marker_block(Path(args.doc), "speed", table(json.loads(Path(args.json).read_text())))
        return
    variants = args.variants or VARIANTS
    result = dict(n_steps=args.n_steps, repeats=args.repeats, machine=machine(), variants=[])
    print(f"{'variant':60s} {'first call s':>12s} {'ms/step':>8s} {'CG/step':>8s} {'ratio':>6s}")
    base = None
    for v in variants:
        r = measure([o for o in v.split(",") if o], args.n_steps, args.repeats)
        per_step = 1e3 * r["run_s"] / args.n_steps
        base = base or per_step
        result["variants"].append(dict(r, variant=v, ms_per_step=per_step, ratio=per_step / base))
        print(f"{v or '(default)':60s} {r['first_call_s']:12.1f} {per_step:8.2f} "
              f"{r['cg_per_step']:8.1f} {per_step / base:6.2f}", flush=True)
    Path(args.json).write_text(json.dumps(result, indent=2))
    write_marker_block(Path(args.doc), "speed", table(result))


if __name__ == "__main__":
    main()
