"""What a gradient of a whole rollout costs: value_and_grad against the forward rollout, time
and peak memory.

Usage: python benchmarks/gradient_cost.py [--config configs/dam_break.toml] [--t-end 1.0]
                                          [--set KEY=VALUE ...] [--repeats 2]
                                          [--json docs/gradient_cost.json]
                                          [--doc docs/performance.md] [--render]

The rollout is :func:`jsph.calibrate.unroll_to` to ``--t-end`` (checkpointed per step, so the
reverse pass stores one carry per step and recomputes each step's activations), its loss the
mean x of the water at t_end plus the front at t_end. Three measurements, each in its own
subprocess so that its peak resident memory (``ru_maxrss``, compile included) is its own: the
forward rollout (jit), ``jax.value_and_grad`` with respect to every ``Params`` leaf, and the
same with nested checkpointing (``unroll_to(..., chunk=C)``, C = the ceiling of
sqrt(max_steps): one carry stored per chunk, plus one per step of the chunk being
differentiated). Each also reports XLA's account of the compiled function's temporary
buffers (``memory_analysis()``), where the reverse pass's stored carries live. Times are medians of ``--repeats`` calls after a first (compiling) call. Writes the JSON
and the block ``gradient-cost`` of docs/performance.md, and the summary
``gradient-cost-summary`` of README.md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the measurements, each in its own process
MODES = ("forward", "value_and_grad", "value_and_grad_nested")


def worker(config_path: str, overrides: list, t_end: float, mode: str, repeats: int) -> dict:
    import resource

    import jax
    import jax.numpy as jnp
    import numpy as np

    from jsph import WALL, calibrate, config, rollout, scenes, xla
    cfg = config.load(config_path, overrides + [f"time.t_end={t_end!r}"])
    scene = scenes.build(cfg)
    _, traj = rollout.simulate(scene, progress=False)  # sizes lists and horizon
    static = traj.static
    max_steps = int(traj.steps * 1.1) + 8
    chunk = math.isqrt(max_steps - 1) + 1 if mode == "value_and_grad_nested" else 0
    water = jnp.asarray(np.asarray(scene.particles.kind) != WALL)

    def loss(params):
        final, records, faults = calibrate.unroll_to(static, scene.particles, params, t_end,
                                                     max_steps, chunk=chunk)
        mean_x = jnp.sum(jnp.where(water, final.position[:, 0], 0.0)) / jnp.sum(water)
        return mean_x + records["front"][-1], jnp.bitwise_or.reduce(faults)

    fn = xla.jit(loss if mode == "forward" else jax.value_and_grad(loss, has_aux=True))
    start = time.perf_counter()
    out = fn(scene.params)
    jax.block_until_ready(out)
    first = time.perf_counter() - start
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(scene.params))
        walls.append(time.perf_counter() - start)
    fault = int((out[1] if mode == "forward" else out[0][1]))
    # XLA's own account of the executable's buffers (after the timed calls: the compile is
    # cached): the temporaries hold the scan's stored carries
    memory = fn.lower(scene.params).compile().memory_analysis()
    return dict(mode=mode, wall_s=walls, median_s=statistics.median(walls),
                first_call_s=first, compile_s=first - statistics.median(walls),
                steps=traj.steps, max_steps=max_steps, chunk=chunk,
                horizon=calibrate.horizon(max_steps, chunk), fault=fault,
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                xla_temp_mb=memory.temp_size_in_bytes / 1e6,
                n_particles=int(scene.particles.n), n_moving=int(static.n_moving))


def measure(config_path, overrides, t_end, repeats) -> dict:
    runs = {}
    for mode in MODES:
        proc = subprocess.run([sys.executable, __file__, "--worker", mode, "--config", config_path,
                               "--t-end", repr(t_end), "--repeats", str(repeats),
                               *[f"--set={o}" for o in overrides]],
                              capture_output=True, text=True, check=True)
        runs[mode] = json.loads(proc.stdout.strip().splitlines()[-1])
        print(mode, runs[mode], flush=True)
    import jax

    from jsph.io import revision
    return dict(config=str(Path(config_path).resolve().relative_to(ROOT)), overrides=overrides,
                t_end=t_end, repeats=repeats, runs=runs, cpu_count=os.cpu_count(),
                jax=jax.__version__, backend=jax.default_backend(),
                ratio=runs["value_and_grad"]["median_s"] / runs["forward"]["median_s"],
                ratio_nested=runs["value_and_grad_nested"]["median_s"] / runs["forward"]["median_s"],
                revision=revision(ROOT))


def block(r: dict) -> str:
    f, g, n = (r["runs"][m] for m in MODES)
    rows = [("forward (`jit`)", f), ("`value_and_grad`, every `Params` leaf", g),
            (f"the same, nested checkpointing (chunks of {n['chunk']} steps, scan of "
             f"{n['horizon']})", n)]
    table = "".join(f"| {label} | {x['median_s']:.1f} | {x['compile_s']:.1f} | "
                    f"{x['peak_rss_mb']:.0f} | {x['xla_temp_mb']:.1f} |\n" for label, x in rows)
    return (f"\n| rollout to t = {r['t_end']:g} s ({f['steps']} steps, scan of {f['max_steps']}) "
            f"| wall s (median of {r['repeats']}) | compile s | peak memory MB | XLA temporaries MB |"
            f"\n|---|---|---|---|---|\n{table}\n"
            f"value_and_grad / forward = {r['ratio']:.2f}, nested {r['ratio_nested']:.2f}. "
            f"`{r['config']}`"
            f"{''.join(' --set ' + o for o in r['overrides'])}, {f['n_moving']} moving of "
            f"{f['n_particles']} particles, "
            f"`calibrate.unroll_to` checkpointed per step (nested: in chunks as well); peak memory "
            f"is the process's maximum resident set (`ru_maxrss`, compile and the JAX runtime "
            f"included), each measurement in its own process; the XLA temporaries are the "
            f"executable's temporary buffers (`memory_analysis()` of the compiled function), "
            f"where the stored carries live; "
            f"JAX {r['jax']} on {r['backend']} ({r['cpu_count']} CPUs)"
            + (f", commit {r['revision']}" if r.get("revision") else "") + ". Written by `benchmarks/gradient_cost.py`.\n")


def readme_summary(r: dict) -> str:
    f, g, n = (r["runs"][m] for m in MODES)
    return (f"\nCost of a gradient: `value_and_grad` of the {r['t_end']:g} s dam break "
            f"({f['steps']} steps, every `Params` leaf) takes {r['ratio']:.2f}x the forward "
            f"rollout, peak resident memory {g['peak_rss_mb']:.0f} MB (forward "
            f"{f['peak_rss_mb']:.0f} MB); its stored carries are {g['xla_temp_mb']:.0f} MB of "
            f"XLA temporaries, {n['xla_temp_mb']:.0f} MB with `calibrate.checkpoint_chunk = "
            f"{n['chunk']}` ({r['ratio_nested']:.2f}x the forward). Commit {r['revision']}, "
            f"{r['cpu_count']} CPUs; docs/performance.md.\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dam_break.toml"))
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default=str(ROOT / "docs" / "gradient_cost.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--render", action="store_true")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.config, args.set, args.t_end, args.worker, args.repeats)))
        return
    from jsph.io import refresh_block
    print(refresh_block(args.json, args.doc, "gradient-cost", block, None if args.render else
                        lambda: measure(args.config, args.set, args.t_end, args.repeats)))
    print(refresh_block(args.json, args.readme, "gradient-cost-summary", readme_summary))


if __name__ == "__main__":
    main()
