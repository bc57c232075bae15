"""Where one dam-break step's time goes, and the floor of XLA:CPU under it.

Usage: python benchmarks/step_profile.py [--t 0.13] [--repeats 9]
                                         [--doc docs/performance.md] [--json docs/step_profile.json]
                                         [--render]

Two measurements, in one process:

* **Stages.** The default dam break is run to ``--t`` (0.13 s: the surge is on the floor, the
  column still high). On that state the step is cut after each of its stages
  (:func:`jsph.step.make_step`), each prefix compiled (``jsph.jit``) and run 50 times in a
  ``lax.scan`` (median of ``--repeats`` scans, all prefixes timed round by round); a stage's
  cost is the difference of two successive prefixes. A prefix keeps every output so far,
  which the step does not, so the stages sum to more than the step: read the shares. (A stage compiled alone on constant inputs would be measured short:
  XLA hoists whatever does not depend on the scanned state out of the loop.)
* **Unit costs** of the operations every pass is made of, at the scene's own sizes: one
  gathered element of a gather-multiply-reduce over ``[M, K]``, one scattered element of a
  scatter-add, one element of a pair pass with a transcendental (the kernel of a distance),
  and one iteration of a ``lax.while_loop`` whose body is one elementwise op on [M] (the
  fixed cost of running a thunk).

Writes ``docs/step_profile.json`` and the ``step-profile`` block of docs/performance.md
(``--render``: the block from the JSON, without running).
"""
import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

import jsph
from jsph import config, neighbors, rollout, scenes, schemes
from jsph import step as stepmod
from jsph.io import write_marker_block
from jsph.pairs import pair_geometry
from jsph.physics import density

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_cost import ROOT, machine  # noqa: E402

SCAN = 50


def scanned(fn):
    """``fn`` called :data:`SCAN` times inside a ``lax.scan``, compiled (the output folded
    into the carry, so nothing is dead code)."""
    def loop(x):
        def body(carry, _):
            x, acc = carry
            leaves = jax.tree_util.tree_leaves(fn(x))
            total = sum(jnp.sum(jnp.asarray(v, jnp.float32)) for v in leaves)
            x = jax.tree_util.tree_map(
                lambda v: v + (0.0 * total).astype(v.dtype)
                if jnp.issubdtype(v.dtype, jnp.floating) else v, x)
            return (x, acc + total), None
        return lax.scan(body, (x, jnp.float32(0.0)), None, length=SCAN)[0]
    return jsph.jit(loop)


def interleaved_costs(fns, x, repeats: int) -> list:
    """Median seconds of one call of each of ``fns`` (see :func:`scanned`), all compiled
    first, then timed round by round so that a machine whose speed drifts affects every
    one alike."""
    runs = [scanned(fn) for fn in fns]
    for run in runs:
        jax.block_until_ready(run(x))
    times = [[] for _ in runs]
    for _ in range(repeats):
        for run, out in zip(runs, times):
            t0 = time.perf_counter()
            jax.block_until_ready(run(x))
            out.append(time.perf_counter() - t0)
    return [statistics.median(t) / SCAN for t in times]


def loop_cost(fn, x, n: int, repeats: int) -> float:
    """Median seconds of one ``x -> fn(x)`` in a ``fori_loop`` of ``n``."""
    run = jsph.jit(lambda x: lax.fori_loop(0, n, lambda i, q: fn(q), x))
    jax.block_until_ready(run(x))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(x))
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / n


def stages(t_profile: float, repeats: int) -> dict:
    scene = scenes.build(config.load(ROOT / "configs" / "dam_break.toml"))
    p0, traj = rollout.simulate(scene, t_end=t_profile, progress=False)
    st, params = traj.static, scene.params
    m = st.n_moving
    grid = neighbors.make_grid(st.domain_lo, st.domain_hi, st.cutoff)
    scheme = schemes.get(st.scheme)
    walls = scheme.walls(st)
    whole = stepmod.make_step(st)

    def build(p):
        return neighbors.build(p.position, n_rows=m, cutoff=st.cutoff, grid=grid,
                               capacity=st.capacity, cell_capacity=st.cell_capacity)

    def prefix(upto: str):
        """The step from ``p`` up to and including stage ``upto``, returning every stage's
        output so far (so nothing computed is dead code, and the difference of two
        prefixes is the cost of the stage between them)."""
        def run(p):
            out = [build(p)]
            nb = out[0]
            if upto == "list":
                return out
            pred = stepmod.predict(p, nb, params, st, stepmod.time_step(p, params, st))
            out.append(pred)
            if upto == "predict":
                return out
            wall_pos, _ = walls.predicted(p.position[m:], params.gravity, pred.dt)
            pairs = pair_geometry(pred.r_star, jnp.concatenate([pred.r_star, wall_pos]), nb.idx,
                                  params.kappa * st.dx)
            out.append(pairs)
            if upto == "pairs":
                return out
            sigma = density.number_density(pairs)
            out.append(scheme.free_surface(pairs, sigma, pred.sigma0, params.beta,
                                           mode=st.free_surface, width=st.soft_width))
            if upto == "surface":
                return out
            # predicted_state recomputes the same pairs and surface: XLA merges the
            # identical computations, so this prefix adds the walls and the physical surface
            # (its distances and ghost sums) only
            state = stepmod.predicted_state(pred, p, nb, params, st, scheme, walls)
            out.append(state)
            if upto == "walls":
                return out
            p_new, solve = stepmod.pressure_solve(state, pred, p.pressure[:m], params, st, scheme)
            out.append((p_new, solve))
            if upto == "solve":
                return out
            velocity = stepmod.correct(state, pred, p_new, params, st, scheme, walls)
            out.append(velocity)
            if upto == "correct":
                return out
            moved = stepmod.move_and_shift(pred, state, velocity, p, nb, params, st, walls)
            out.append(moved)
            if upto == "move":
                return out
            out.append(stepmod.advance_particles(p, pred, moved, p_new, st))
            out.append(stepmod.step_info(pred, state, solve, moved, p_new, out[-1], nb))
            return out
        return run

    stages_named = [
        ("list", "neighbour list (cell binning, every step)"),
        ("predict", "time step and predictor (viscosity pass at r^n)"),
        ("pairs", "pair geometry at r*"),
        ("surface", "number density and free surface"),
        ("walls", "walls at r* (side-wall image search, coupling), the physical surface"),
        ("solve", "pressure solve (source, PPE setup, CG)"),
        ("correct", "correct (pressure gradient)"),
        ("move", "move and shift (pair geometry at r^{n+1}, shifting)"),
        ("step", "advance and diagnostics"),
    ]
    # every prefix and the step as make_step composes it, timed in the same rounds
    costs = interleaved_costs([prefix(key) for key, _ in stages_named]
                              + [lambda p: whole(p, build(p), params)], p0, repeats)
    cumulative = [1e3 * c for c in costs[:-1]]
    out = [dict(stage=name, ms=cumulative[0] if i == 0 else cumulative[i] - cumulative[i - 1])
           for i, (_, name) in enumerate(stages_named)]
    step_ms = 1e3 * costs[-1]
    solve = jsph.jit(prefix("solve"))(p0)[-1][1]
    nb = build(p0)
    pred = stepmod.predict(p0, nb, params, st, stepmod.time_step(p0, params, st))
    state = stepmod.predicted_state(pred, p0, nb, params, st, scheme, walls)
    pairs = state.pairs
    return dict(t=float(p0.time), dx=st.dx, n_moving=m, n_particles=st.n, capacity=st.capacity,
                support_capacity=st.support_capacity, side_capacity=st.side_capacity,
                image_capacity=st.image_capacity, cg_iterations=int(solve.iterations),
                inside_support_mean=float(jnp.mean(jnp.sum(pairs.moving | pairs.wall, axis=1))),
                stages=out, step_ms=step_ms)


def unit_costs(m: int, k: int, repeats: int) -> dict:
    rng = np.random.default_rng(0)
    cols = jnp.asarray(np.clip(np.arange(m)[:, None] + rng.integers(-60, 60, (m, k)), 0, m - 1),
                       jnp.int32)
    w = jnp.asarray(rng.random((m, k)), jnp.float32)
    r = jnp.asarray(rng.random((m, k, 2)), jnp.float32)
    p = jnp.ones((m,), jnp.float32)
    n = 1000
    gather = loop_cost(lambda q: q + 1e-6 * jnp.sum(w * q[cols], axis=1), p, n, repeats)
    flat = cols.reshape(-1)
    # (the values depend on the carry, so the scatter cannot be hoisted out of the loop)
    scatter = loop_cost(lambda q: q + 1e-6 * jnp.zeros_like(q).at[flat].add(w.reshape(-1) * q[0]),
                        p, n, repeats)
    kernel = loop_cost(lambda q: q + 1e-6 * jnp.sum(
        jnp.exp(-jnp.sqrt(jnp.sum(r * r, axis=-1)) - q[cols]), axis=1), p, n, repeats)
    empty = loop_cost(lambda q: q * 1.0001 + 1.0, p, 20000, repeats)
    count = m * k
    return dict(m=m, k=k, gather_ns=1e9 * gather / count, scatter_ns=1e9 * scatter / count,
                kernel_pass_ns=1e9 * kernel / count, loop_iteration_us=1e6 * empty)


def table(result) -> str:
    s, u, mach = result["stages"], result["units"], result["machine"]
    lines = ["| stage (the state at t = %.2f s) | ms | share of the step |" % s["t"],
             "|---|---|---|"]
    for row in s["stages"]:
        lines.append(f"| {row['stage']} | {row['ms']:.2f} | {100 * row['ms'] / s['step_ms']:.0f} % |")
    total = sum(row["ms"] for row in s["stages"])
    lines.append(f"| sum of the stages | {total:.2f} | {100 * total / s['step_ms']:.0f} % |")
    lines.append(f"| **the whole step** (`make_step`) | **{s['step_ms']:.2f}** | 100 % |")
    per_iteration = next(row["ms"] for row in s["stages"] if row["stage"].startswith("pressure"))
    per_iteration = 1e3 * per_iteration / max(s["cg_iterations"], 1)
    return ("\n".join(lines) + "\n\n"
            f"dx = {s['dx']:g} m, {s['n_moving']} moving of {s['n_particles']} particles, "
            f"K = {s['capacity']} list slots per row ({s['inside_support_mean']:.1f} inside 2h on "
            f"average), PPE rows of {s['support_capacity']}, {s['cg_iterations']} CG iterations "
            f"at this state (about {per_iteration:.0f} us each, the solve's setup included). "
            f"Unit costs at M = {u['m']}, K = {u['k']} (float32, `jsph.jit`): "
            f"**{u['gather_ns']:.1f} ns per gathered element** of a gather-multiply-reduce, "
            f"{u['scatter_ns']:.1f} ns per element of a scatter-add, {u['kernel_pass_ns']:.1f} ns "
            f"per element of a pair pass with a square root and an exponential, "
            f"{u['loop_iteration_us']:.2f} us per iteration of a `while_loop` with one elementwise op. "
            f"JAX {mach['jax']} on {mach['backend']} ({mach['cpu_count']} CPUs, load average "
            f"{mach['load_average'][0]:.1f} at the start), commit {mach['commit']}. Written by "
            "`benchmarks/step_profile.py` (`docs/step_profile.json`).\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t", type=float, default=0.13)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--doc", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "step_profile.json"))
    ap.add_argument("--render", action="store_true")
    args = ap.parse_args()
    if not args.render:
        mach = machine()
        s = stages(args.t, args.repeats)
        result = dict(machine=mach, stages=s,
                      units=unit_costs(s["n_moving"], s["capacity"], args.repeats))
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    result = json.loads(Path(args.json).read_text())
    print(table(result))
    write_marker_block(Path(args.doc), "step-profile", table(result))


if __name__ == "__main__":
    main()
