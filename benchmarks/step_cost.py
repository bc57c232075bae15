"""Cost per step of solver variants, measured in one process (ratios are what to compare).

Usage: python benchmarks/step_cost.py [N_STEPS] [REPEATS] [VARIANT ...]

Each variant is a comma-separated list of --set overrides of ``configs/dam_break.toml``
(the empty string is the default). Every variant runs ``N_STEPS`` (default 300) steps of the
dam break from t = 0 under ``jax.jit(rollout.unroll)``; the first call (compile + run) is
reported separately and the run time is the median of ``REPEATS`` (default 3) further calls.
Prints ms per step, CG iterations per step and the ratio to the first variant.
"""
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jsph import config, rollout, scenes

ROOT = Path(__file__).resolve().parents[1]


def measure(overrides, n_steps, repeats):
    # a fixed-length unroll cannot re-allocate the neighbour list: give it room up front
    scene = scenes.build(config.load(ROOT / "configs" / "dam_break.toml",
                                     ["solver.neighbor_capacity=64", *overrides]))
    run = jax.jit(lambda p, q: rollout.unroll(scene.static, p, q, n_steps, checkpoint=False))
    t0 = time.perf_counter()
    final, records, faults = jax.block_until_ready(run(scene.particles, scene.params))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(scene.particles, scene.params))
        times.append(time.perf_counter() - t0)
    word = int(np.bitwise_or.reduce(np.asarray(faults)))
    assert word == 0, f"{overrides}: fault word {word} ({rollout.describe_fault(word)})"
    return first, statistics.median(times), float(np.mean(np.asarray(records["cg_iterations"])))


def main(argv):
    n_steps = int(argv[1]) if len(argv) > 1 else 300
    repeats = int(argv[2]) if len(argv) > 2 else 3
    variants = argv[3:] or ["", 'solver.side_walls="momentum"',
                            'solver.side_walls="momentum",solver.interior_difference=false']
    base = None
    print(f"{'variant':70s} {'first call s':>12s} {'ms/step':>8s} {'CG/step':>8s} {'ratio':>6s}")
    for v in variants:
        first, run, cg = measure([o for o in v.split(",") if o], n_steps, repeats)
        per_step = 1e3 * run / n_steps
        base = base or per_step
        print(f"{v or '(default)':70s} {first:12.1f} {per_step:8.2f} {cg:8.1f} {per_step / base:6.2f}",
              flush=True)


if __name__ == "__main__":
    main(sys.argv)
