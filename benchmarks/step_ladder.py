"""Cost of a dam-break step against particle count: the resolution ladder, on any device.

Usage: python benchmarks/step_ladder.py [--dx 0.008 0.004 ...] [--steps 20] [--repeats 2]
                                        [--budget-s 480] [--json docs/step_ladder.json]
                                        [--doc docs/performance.md] [--render]

For each dx, ``configs/dam_break.toml`` at that spacing (648 water particles at 0.008 m,
about 1.04 million at 0.0002 m) runs ``--steps`` steps from rest under
``jsph.jit(rollout.unroll)`` (the neighbour list sized from the start lattice with room for
the first steps; a fault is reported, not hidden). Per rung: compile + first call, the
median of ``--repeats`` further calls as ms per step, CG iterations per step, ns per
particle per step and per particle per CG iteration, and the peak memory (the device's
``peak_bytes_in_use`` where it reports one, else the process's resident set). The ladder
stops before a rung whose projected cost (the last rung's, scaled by N^1.5 for the
growing CG count) would overrun ``--budget-s``. ``benchmarks/gpu.sh`` runs it on a GPU.
Each rung also records the run's memory (:func:`run_memory`: XLA's account of the compiled
rollout chunk, bytes per water particle: the water rows' [M, K] pair arrays dominate it);
``--doc`` writes the table to a Markdown block
``step-ladder`` (the CPU ladder of docs/performance.md).
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LADDER = (0.016, 0.008, 0.004, 0.002, 0.001, 0.0005, 0.00035, 0.00025, 0.0002)


def peak_memory_mb(device) -> float:
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and "peak_bytes_in_use" in stats:
        return stats["peak_bytes_in_use"] / 2 ** 20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_memory(static, particles, params, buffer_steps: int = 256) -> dict:
    """What a run holds on the device, from XLA's ``memory_analysis()`` of the compiled
    rollout chunk that ``jsph.simulate`` calls (``buffer_steps`` records, its default):
    arguments (state and parameters), outputs and temporary buffers, MB. Unlike the process's
    resident set it leaves out the JAX runtime and the compiler, so it is the part that
    grows with the particle count."""
    import jax.numpy as jnp

    from jsph import rollout
    start = time.perf_counter()
    compiled = rollout.make_chunk(static, buffer_steps).lower(
        particles, params, jnp.asarray(1.0, particles.time.dtype)).compile()
    m = compiled.memory_analysis()
    parts = dict(run_argument_mb=m.argument_size_in_bytes / 1e6,
                 run_output_mb=m.output_size_in_bytes / 1e6,
                 run_temp_mb=m.temp_size_in_bytes / 1e6)
    return dict(parts, run_mb=sum(parts.values()),
                memory_compile_s=time.perf_counter() - start)


def rung(dx: float, steps: int, repeats: int) -> dict:
    import jax
    import numpy as np

    from jsph import config, rollout, scenes
    from step_cost import time_unroll
    scene = scenes.build(config.at_spacing(config.load(ROOT / "configs" / "dam_break.toml"), dx))
    st = scene.static
    st = st.replace(capacity=max(st.capacity, 56))  # unroll cannot grow it: room up front
    first, median, records, word = time_unroll(st, scene.particles, scene.params, steps, repeats)
    per_step = median / steps
    memory = run_memory(st, scene.particles, scene.params)
    cg = float(np.mean(np.asarray(records["cg_iterations"])))
    m = st.n_moving
    return dict(dx=dx, n_particles=st.n, n_moving=m, steps=steps, capacity=st.capacity,
                first_call_s=first, ms_per_step=1e3 * per_step, cg_per_step=cg,
                ns_per_particle_step=1e9 * per_step / m,
                ns_per_particle_cg_iteration=1e9 * per_step / m / max(cg, 1.0),
                peak_memory_mb=peak_memory_mb(jax.devices()[0]), **memory,
                run_bytes_per_water_particle=1e6 * memory["run_mb"] / m, fault=word,
                fault_message=rollout.describe_fault(word) if word else None)


def table(result) -> str:
    """The ladder as the block ``step-ladder`` of docs/performance.md."""
    m = result.get("machine", {})
    lines = ["| dx (m) | water particles | all particles | K | ms per step | CG it. per step "
             "| ns per particle per CG it. | run memory MB | bytes per water particle |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in result["rungs"]:
        lines.append(f"| {r['dx']:g} | {r['n_moving']} | {r['n_particles']} | {r['capacity']} | "
                     f"{r['ms_per_step']:.1f} | {r['cg_per_step']:.1f} | "
                     f"{r['ns_per_particle_cg_iteration']:.0f} | {r['run_mb']:.1f} | "
                     f"{r['run_bytes_per_water_particle']:.0f} |"
                     + (f" fault: {r['fault_message']}" if r.get("fault") else ""))
    return "\n".join(lines) + (
        f"\n\n`configs/dam_break.toml` at each dx, {result['steps']} steps from rest, median of "
        f"{result['repeats']} calls after the compiling one. Run memory: arguments, outputs and "
        "temporary buffers of the compiled rollout chunk that `jsph.simulate` calls "
        "(XLA's `memory_analysis()`), without the JAX runtime and the compiler that set the "
        "process's resident set (largest here "
        f"{max(r['peak_memory_mb'] for r in result['rungs']):.0f} MB). JAX {result['jax']} on "
        f"{result['backend']} ({result['device']}, {m.get('cpu_count')} CPUs), commit "
        f"{m.get('commit')}. Written by `benchmarks/step_ladder.py --doc` "
        "(`docs/step_ladder.json`).\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dx", type=float, nargs="*", default=list(LADDER))
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--budget-s", type=float, default=480.0)
    ap.add_argument("--json", default=str(ROOT / "docs" / "step_ladder.json"))
    ap.add_argument("--doc", default=None,
                    help="also write the table to this Markdown file's block step-ladder")
    ap.add_argument("--render", action="store_true", help="rewrite --doc from --json; run nothing")
    args = ap.parse_args(argv)
    if args.render and not args.doc:
        ap.error("--render rewrites the block of --doc: give --doc")
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import jax

    from jsph.io import write_marker_block
    from step_cost import machine
    if args.render:
        write_marker_block(Path(args.doc), "step-ladder", table(json.loads(Path(args.json).read_text())))
        return
    began, rows = time.perf_counter(), []
    for dx in sorted(args.dx, reverse=True):
        if rows:
            last = rows[-1]
            scale = (last["dx"] / dx) ** 3  # N ~ dx^-2, CG iterations ~ dx^-1
            cost = (last["first_call_s"] + last["memory_compile_s"]
                    + args.repeats * last["ms_per_step"] * args.steps / 1e3 * scale)
            if time.perf_counter() - began + cost > args.budget_s:
                print(f"stop before dx = {dx}: projected {cost:.0f} s would pass the budget",
                      flush=True)
                break
        rows.append(rung(dx, args.steps, args.repeats))
        r = rows[-1]
        print(f"dx = {dx}: N = {r['n_moving']}, {r['ms_per_step']:.2f} ms/step, CG "
              f"{r['cg_per_step']:.1f}, {r['ns_per_particle_cg_iteration']:.1f} ns per particle "
              f"per CG iteration, peak {r['peak_memory_mb']:.0f} MB, run {r['run_mb']:.1f} MB "
              f"({r['run_bytes_per_water_particle']:.0f} B per water particle)"
              + (f", FAULT {r['fault_message']}" if r["fault"] else ""), flush=True)
        result = dict(device=str(jax.devices()[0].device_kind), backend=jax.default_backend(),
                      jax=jax.__version__, steps=args.steps, repeats=args.repeats,
                      machine=machine(), rungs=rows)
        Path(args.json).write_text(json.dumps(result, indent=2))
    if args.doc and rows:
        write_marker_block(Path(args.doc), "step-ladder", table(result))


if __name__ == "__main__":
    main()
