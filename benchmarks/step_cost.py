"""Cost per step of solver variants, measured in one process (ratios are what to compare).

Usage: python benchmarks/step_cost.py [N_STEPS] [REPEATS] [VARIANT ...] [--doc docs/performance.md]
                                      [--json docs/step_cost.json] [--render]

Each variant is a comma-separated list of ``--set`` overrides of ``configs/dam_break.toml``
(the empty string is the default). The default variants are the default solver, the soft
free surface (``solver.free_surface="soft"``, the differentiable indicator) and the
divergence-free source (``solver.source="divergence_free"``). Every variant runs
``N_STEPS`` (default 300) steps of the dam break from t = 0 under
``jsph.jit(rollout.unroll)``; the first call (compile + run) is reported separately and the
run time is the median of ``REPEATS`` (default 3) further calls. Prints ms per step, CG
iterations per step and the ratio to the first variant (the lists sized as the scene
sizes them, K shown; a row that sets ``solver.skin`` too narrow for its step is run and
marked as faulting, measured for its cost only; any other fault stops the benchmark), writes them with the machine
(``platform``, CPU count, load average, JAX backend) to ``docs/step_cost.json`` and
replaces the table between ``<!-- speed:start -->`` and ``<!-- speed:end -->`` in docs/performance.md
(``--render`` rewrites the block from the JSON without running).

``--against REV`` puts the default configuration run by the code of git revision REV first
(the package as of REV, imported under another name into the same process), so that a
change to the step is measured before and after on the same machine at the same time; the
repeats of all rows are interleaved, round by round, so that a machine whose speed drifts
affects every row alike.
"""
import argparse
import importlib
import io
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import jsph
from jsph.io import write_marker_block

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ["", 'solver.free_surface="soft"', 'solver.source="divergence_free"']


def compiled_unroll(pkg, static, particles, params, n_steps: int):
    """``pkg.jit(pkg.rollout.unroll)`` of ``n_steps`` (``jax.jit`` for a package without
    ``jit``), called once: ``(run, first call s, records, OR of the fault words)``."""
    jit = getattr(pkg, "jit", jax.jit)
    run = jit(lambda p, q: pkg.rollout.unroll(static, p, q, n_steps, checkpoint=False))
    t0 = time.perf_counter()
    _, records, faults = jax.block_until_ready(run(particles, params))
    first = time.perf_counter() - t0
    return run, first, records, int(np.bitwise_or.reduce(np.asarray(faults)))


def timed(run, particles, params) -> float:
    t0 = time.perf_counter()
    jax.block_until_ready(run(particles, params))
    return time.perf_counter() - t0


def time_unroll(static, particles, params, n_steps: int, repeats: int):
    """``jsph.jit(rollout.unroll)`` of ``n_steps``: ``(first call s, median of repeats s,
    records, OR of the fault words)``; the first call compiles."""
    run, first, records, word = compiled_unroll(jsph, static, particles, params, n_steps)
    times = [timed(run, particles, params) for _ in range(repeats)]
    return first, statistics.median(times), records, word


def prepare(pkg, overrides, n_steps):
    """Build and compile one row: ``(run, scene, info)`` (info without the timing)."""
    # the lists as the scene sizes them (what a run uses: the 1 s dam break re-allocates
    # none of them); a fixed-length unroll cannot re-allocate, so an overflow is a fault
    scene = pkg.scenes.build(pkg.config.load(ROOT / "configs" / "dam_break.toml", overrides))
    run, first, records, word = compiled_unroll(pkg, scene.static, scene.particles,
                                                scene.params, n_steps)
    # a skin fault is allowed only on a row that sets the skin itself, and is shown in the
    # table: a skin too narrow for the step, measured for its cost only (docs/performance.md)
    allowed = pkg.rollout.FAULT_SKIN if any(o.startswith("solver.skin=") for o in overrides) else 0
    if word & ~allowed:
        raise SystemExit(f"{overrides}: fault word {word} ({pkg.rollout.describe_fault(word)})")
    return run, scene, dict(first_call_s=first, fault=pkg.rollout.describe_fault(word) if word else None,
                            capacity=int(scene.static.capacity),
                            cg_per_step=float(np.mean(np.asarray(records["cg_iterations"]))),
                            n_particles=int(scene.static.n),
                            n_moving=int(scene.static.n_moving), dx=scene.geometry.dx,
                            dtype=scene.static.dtype)


def baseline_package(rev: str):
    """The ``jsph`` package as of git revision ``rev``, imported as ``jsph_baseline`` from a
    temporary copy (its imports are relative, so it runs beside the working tree's)."""
    archive = subprocess.run(["git", "archive", rev, "jsph"], cwd=ROOT, capture_output=True,
                             check=True).stdout
    where = Path(tempfile.mkdtemp(prefix="jsph_baseline_"))
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(where, filter="data")
    (where / "jsph").rename(where / "jsph_baseline")
    sys.path.insert(0, str(where))
    return importlib.import_module("jsph_baseline")


#: the paths whose changes make a measurement's commit "-dirty": the code that runs, not the
#: docs and JSON that the studies of one chain (benchmarks/default_studies.sh) write in turn
CODE_PATHS = ("jsph", "benchmarks", "configs", "pyproject.toml")


def machine() -> dict:
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                capture_output=True, text=True, check=True).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                  *CODE_PATHS], cwd=ROOT, capture_output=True, text=True,
                                 check=True).stdout.strip()
        commit += "-dirty" if changed else ""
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
        if r.get("code"):
            name += f", code of {r['code']}"
        if r.get("capacity"):
            name += f" (K = {r['capacity']})"
        if r.get("fault"):
            name += f" -- faults: {r['fault']}, cost only"
        lines.append(f"| {name} | {r['ms_per_step']:.1f} | {r['cg_per_step']:.1f} | "
                     f"{r['ratio']:.2f} |")
    first = rows[0]
    device = m["backend"] if m["device"] == m["backend"] else f"{m['backend']} ({m['device']})"
    load = ("" if m["load_average"] is None
            else f", load average {m['load_average'][0]:.1f} at the start")
    return ("\n".join(lines) + f"\n\n{result['n_steps']} dam-break steps from t = 0 at "
            f"dx = {first['dx']:g} m ({first['n_moving']} moving of {first['n_particles']} "
            f"particles, {first['dtype']}), median of {result['repeats']} runs after compilation, "
            f"one process, the rows' runs interleaved, ratio to the first row; JAX {m['jax']} on {device} ({m['processor']}, {m['cpu_count']} "
            f"CPUs{load}), commit {m['commit']}. Written by "
            "`benchmarks/step_cost.py` (also `docs/step_cost.json`).\n")



def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("n_steps", nargs="?", type=int, default=300)
    ap.add_argument("repeats", nargs="?", type=int, default=3)
    ap.add_argument("variants", nargs="*", default=None)
    ap.add_argument("--doc", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "step_cost.json"))
    ap.add_argument("--against", metavar="REV",
                    help="first row: the default run by the code of git revision REV")
    ap.add_argument("--render", action="store_true",
                    help="rewrite the docs block from the JSON; run nothing")
    args = ap.parse_args()
    if args.render:
        write_marker_block(Path(args.doc), "speed", table(json.loads(Path(args.json).read_text())))
        return
    variants = args.variants or VARIANTS
    result = dict(n_steps=args.n_steps, repeats=args.repeats, machine=machine(), variants=[])
    rows = []
    if args.against:
        rev = subprocess.run(["git", "rev-parse", "--short", args.against], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.strip()
        rows.append((baseline_package(rev), "", rev))
    rows += [(jsph, v, None) for v in variants]
    prepared = []
    for pkg, v, code in rows:
        run, scene, info = prepare(pkg, [o for o in v.split(",") if o], args.n_steps)
        prepared.append((run, scene, dict(info, variant=v, code=code, times=[])))
    for _ in range(args.repeats):  # interleaved: a drifting machine affects every row alike
        for run, scene, info in prepared:
            info["times"].append(timed(run, scene.particles, scene.params))
    print(f"{'variant':60s} {'first call s':>12s} {'ms/step':>8s} {'CG/step':>8s} {'ratio':>6s}")
    base = None
    for _, _, info in prepared:
        per_step = 1e3 * statistics.median(info["times"]) / args.n_steps
        base = base or per_step
        result["variants"].append(dict(info, run_s=statistics.median(info["times"]),
                                       ms_per_step=per_step, ratio=per_step / base))
        label = (info["variant"] or "(default)") + (f" [code of {info['code']}]" if info["code"] else "")
        print(f"{label:60s} {info['first_call_s']:12.1f} {per_step:8.2f} "
              f"{info['cg_per_step']:8.1f} {per_step / base:6.2f}", flush=True)
    Path(args.json).write_text(json.dumps(result, indent=2))
    write_marker_block(Path(args.doc), "speed", table(result))


if __name__ == "__main__":
    main()
