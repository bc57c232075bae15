"""Speed against accuracy for the dam break: every point a full run, charted one against the other.

Usage: python benchmarks/speed_accuracy.py [--points all|quick|NAME...] [--repeats R]
                                           [--t-end T] [--json docs/speed_accuracy.json]
                                           [--render] [--scaling] [--scaling-sizes N...]

Each point is ``configs/dam_break.toml`` with ``--set`` overrides along one factor through
the default: dx, dtype, CG tolerance, source term and Courant number (:data:`POINTS`). A
point runs in its own process (so its peak resident memory is its own): the scene is built,
``jsph.simulate`` runs to ``t_end`` (1 s) ``R`` times (default 2), and the point records

* ``compile_s`` (first run), ``wall_per_sim_s`` (median stepping wall time of the runs per
  simulated second; compilation excluded), ``steps``, ``cg_mean``, ``cg_max``,
  ``peak_memory_mb`` (the process's peak resident set, ``ru_maxrss``);
* ``front_error_aligned``: mean ``|dZ|/Z`` against Martin & Moyce Table 2 over T in
  [0.8, 3] after aligning the front where it crosses Z = 1.44 with T = 1.19, the
  experiment's own time origin (no fitted parameter); ``front_error_aligned_max``;
* ``front_speed_error``: ``dZ/dT`` over Z in [1.5, 3.5] against Table 2's, relative;
* ``front_error_raw``, ``height_error`` (Table 6 mean |dH|), ``status`` (completed or the fault).

Results go to ``docs/speed_accuracy.json`` (``points``, ``peers`` -- written by
``benchmarks/peers/run_peers.py``, PySPH 1.0b2 on the same scene -- and ``machine``), the chart to
``docs/speed_accuracy.png`` (stepping time per simulated second, log, against the aligned
front error, the Pareto front marked), a summary (the default, each accuracy preset of
``jsph.config.PRESETS`` -- the point with the preset's overrides --, the cheapest Pareto point,
the peers) to the README block ``speed-accuracy`` and every point to the block ``speed-accuracy-points`` of docs/performance.md. ``--scaling`` adds the cost per particle per CG iteration (the PPE
matvec, the unit of the solve) for tanks of 1k to 100k+ particles (``scaling`` in the JSON,
``scaling_machine`` the machine and commit it ran on,
``docs/matvec_scaling.png``). ``--render`` redraws chart and README block from the JSON.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

#: name -> --set overrides of configs/dam_break.toml (one factor at a time through the default, then
#: the combinations of the factors that cost least for the same front)
POINTS = {
    "default": [],
    "dx=0.016": ["scene.dx=0.016", "scene.tank_width=0.576"],
    "dx=0.004": ["scene.dx=0.004"],
    "dx=0.002": ["scene.dx=0.002"],
    "float64": ['solver.dtype="float64"'],
    "cg_tol=1e-3": ["solver.cg_tol=1e-3"],
    "cg_tol=1e-5": ["solver.cg_tol=1e-5"],
    "cg_tol=1e-6": ["solver.cg_tol=1e-6"],
    "cg_tol=1e-8": ['solver.dtype="float64"', "solver.cg_tol=1e-8"],
    "source=density_invariant": ['solver.source="density_invariant"'],
    "source=divergence_free": ['solver.source="divergence_free"'],
    "courant=0.05": ["time.courant=0.05"],
    "courant=0.2": ["time.courant=0.2"],
    "courant=0.4": ["time.courant=0.4"],
    # the tolerance the default had until the chart moved it (cg_tol 1e-6), at every dx:
    # the front of the two tolerances is the same to the digits shown; then the preset
    "dx=0.016,cg_tol=1e-6": ["scene.dx=0.016", "scene.tank_width=0.576", "solver.cg_tol=1e-6"],
    "dx=0.004,cg_tol=1e-6": ["scene.dx=0.004", "solver.cg_tol=1e-6"],
    "dx=0.002,cg_tol=1e-6": ["scene.dx=0.002", "solver.cg_tol=1e-6"],
    "dx=0.016,courant=0.4": ["scene.dx=0.016", "scene.tank_width=0.576", "time.courant=0.4"],
    "dx=0.004,courant=0.4": ["scene.dx=0.004", "time.courant=0.4"],
    "dx=0.002,courant=0.4": ["scene.dx=0.002", "time.courant=0.4"],
}
QUICK = ["default", "dx=0.016", "cg_tol=1e-6"]


def run_point(name: str, repeats: int, t_end: float) -> dict:
    """Run one point in this process (see module docstring)."""
    import jax
    import numpy as np

    from jsph import config, rollout, scenes, validation
    overrides = POINTS[name]
    if any("float64" in o for o in overrides):
        jax.config.update("jax_enable_x64", True)
    cfg = config.load(ROOT / "configs" / "dam_break.toml", overrides)
    scene = scenes.build(cfg)
    walls, compile_s, traj = [], None, None
    for _ in range(repeats):
        _, traj = rollout.simulate(scene, t_end=t_end, progress=False, raise_on_fault=False)
        compile_s = traj.compile_time_s if compile_s is None else compile_s
        walls.append(traj.wall_time_s)
        if not traj.completed:
            break
    s = traj.series
    t_reached = float(s["time"][-1]) if len(s.get("time", [])) else 0.0
    a = scene.geometry.column_width
    g = cfg.physics.gravity
    aligned = validation.aligned_front_error(s["time"], s["front"], a, gravity=g)
    speed = validation.front_speed_error(s["time"], s["front"], a, gravity=g)
    raw = validation.front_error(s["time"], s["front"], a, gravity=g)
    height = validation.height_error(s["time"], s["column_height"], a, gravity=g)
    st = scene.static
    return dict(
        name=name, overrides=overrides, dx=cfg.scene.dx, dtype=cfg.solver.dtype,
        cg_tol=cfg.solver.cg_tol, source=cfg.solver.source, courant=cfg.time.courant,
        n_particles=st.n, n_moving=st.n_moving, t_end=t_end, t_reached=t_reached,
        status="completed" if traj.completed else rollout.describe_fault(traj.fault),
        repeats=len(walls), wall_s=walls, wall_per_sim_s=statistics.median(walls) / max(t_reached, 1e-12),
        compile_s=compile_s, steps=int(traj.steps), cg_mean=float(np.mean(s["cg_iterations"])),
        cg_max=int(np.max(s["cg_iterations"])),
        peak_memory_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        reallocations=[list(r) for r in traj.reallocations],
        front_error_aligned=aligned["mean"], front_error_aligned_max=aligned["max"],
        alignment_shift_T=aligned["shift"], front_speed=speed["simulated"],
        front_speed_experiment=speed["experiment"], front_speed_error=speed["error"],
        front_error_raw=raw["mean"], height_error=height["mean"])


def scaling(sizes, repeats: int = 20) -> list[dict]:
    """Cost of one PPE matvec per particle for tanks at rest of about ``sizes`` water
    particles (the tank at rest of configs/hydrostatic.toml, square, at its own dx)."""
    import jax

    from jsph import config, neighbors, schemes, scenes, xla
    from jsph import step as stepmod
    from jsph.physics import ppe
    out = []
    dx = config.load(ROOT / "configs" / "hydrostatic.toml").scene.dx
    for n_target in sizes:
        cells = round(math.sqrt(n_target))  # lengths are whole cells (config checks)
        side, wall = f"{cells * dx:.10f}", f"{(cells + 2) * dx:.10f}"
        cfg = config.load(ROOT / "configs" / "hydrostatic.toml",
                          [f"scene.tank_width={side}", f"scene.column_width={side}",
                           f"scene.column_height={side}", f"scene.wall_height={wall}"])
        scene = scenes.build(cfg)
        st, p, prm = scene.static, scene.particles, scene.params
        grid = neighbors.make_grid(st.domain_lo, st.domain_hi, st.cutoff)
        scheme = schemes.get(st.scheme)
        walls = scheme.walls(st)

        @xla.jit
        def hundred(p):
            nb = neighbors.build(p.position, n_rows=st.n_moving, cutoff=st.cutoff, grid=grid,
                                 capacity=st.capacity, cell_capacity=st.cell_capacity)
            dt = stepmod.time_step(p, prm, st)
            pred = stepmod.predict(p, nb, prm, st, dt)
            state = stepmod.predicted_state(pred, p, nb, prm, st, scheme, walls)
            w = state.walls
            matvec = ppe.operator(state.pairs, density=state.density, mass=pred.mass,
                                  dirichlet=state.surface.dirichlet, image=w.image,
                                  wall_volume=w.wall_volume, wall_density=w.wall_density,
                                  support_capacity=st.support_capacity)[0]
            q0 = p.pressure[:st.n_moving]
            return jax.lax.fori_loop(0, 100, lambda i, q: q + 1e-9 * matvec(q), q0)

        def timed(f):
            jax.block_until_ready(f(p))
            t0 = time.perf_counter()
            jax.block_until_ready(f(p))
            return time.perf_counter() - t0

        one = [timed(hundred) for _ in range(3)]
        out.append(dict(n_particles=st.n, n_moving=st.n_moving, capacity=st.capacity,
                        matvec_us=1e6 * statistics.median(one) / 100.0,
                        ns_per_particle=1e9 * statistics.median(one) / 100.0 / st.n_moving))
        print(f"scaling N = {st.n_moving}: {out[-1]['ns_per_particle']:.1f} ns per particle "
              "per matvec", flush=True)
    return out


def pareto(points) -> list[str]:
    """Names of the points no other point beats in both cost and aligned front error."""
    ok = [p for p in points if p["status"] == "completed" and math.isfinite(p["front_error_aligned"])]
    front = []
    for p in ok:
        if not any(q["wall_per_sim_s"] <= p["wall_per_sim_s"]
                   and q["front_error_aligned"] <= p["front_error_aligned"]
                   and (q["wall_per_sim_s"] < p["wall_per_sim_s"]
                        or q["front_error_aligned"] < p["front_error_aligned"]) for q in ok):
            front.append(p["name"])
    return front


def chart(result, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    points = [p for p in result["points"] if p["status"] == "completed"]
    best = set(result["pareto"])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for p in points:
        on = p["name"] in best
        ax.scatter(100 * p["front_error_aligned"], p["wall_per_sim_s"], s=40 if on else 20,
                   color="C3" if on else "C0", zorder=3)
        ax.annotate(p["name"], (100 * p["front_error_aligned"], p["wall_per_sim_s"]),
                    fontsize=7, xytext=(3, 3), textcoords="offset points")
    front = sorted((p for p in points if p["name"] in best), key=lambda p: p["wall_per_sim_s"])
    ax.plot([100 * p["front_error_aligned"] for p in front], [p["wall_per_sim_s"] for p in front],
            color="C3", lw=1, label="Pareto front")
    for i, peer in enumerate(result.get("peers", [])):  # a failed peer: open marker
        x, y = 100 * peer["front_error_aligned"], peer["wall_per_sim_s"]
        done = peer["status"] == "completed"
        ax.scatter(x, y, marker="sDv^"[i % 4], facecolors=f"C{4 + i}" if done else "none",
                   edgecolors=f"C{4 + i}", zorder=3,
                   label=peer["name"] + ("" if done else f" ({peer['status']})"))
        ax.annotate(peer["name"].removeprefix("PySPH 1.0b2 "), (x, y), fontsize=7,
                    xytext=(3, -9), textcoords="offset points")
    ax.set_yscale("log")
    ax.set_xlabel("front error vs Martin & Moyce, aligned at Z = 1.44 (mean, %)")
    ax.set_ylabel("stepping wall time per simulated second (s)")
    ax.set_title("dam break, 1 s: speed against accuracy")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def scaling_chart(result, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = result["scaling"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([r["n_moving"] for r in rows], [r["ns_per_particle"] for r in rows], "o-")
    ax.set_xscale("log")
    ax.set_ylim(0, 1.2 * max(r["ns_per_particle"] for r in rows))
    ax.set_xlabel("water particles")
    ax.set_ylabel("PPE matvec, ns per particle")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def preset_points(result) -> dict:
    """``{preset name: its point}``: the point whose overrides are the preset's
    (``jsph.config.PRESETS``); SystemExit naming the preset if that point was not run."""
    from jsph.config import PRESETS
    by_overrides = {tuple(sorted(p["overrides"])): p for p in result["points"]}
    out = {}
    for name, sets in PRESETS.items():
        if tuple(sorted(sets)) not in by_overrides:
            raise SystemExit(f"preset {name!r} ({', '.join(sets)}): no point has its overrides; "
                             "add it to POINTS and run it")
        out[name] = by_overrides[tuple(sorted(sets))]
    return out


def readme_summary(result) -> str:
    """The README block: the default, each preset, the cheapest Pareto point and the peers,
    one row each."""
    from jsph.config import PRESETS
    points = {p["name"]: p for p in result["points"]}
    d = points["default"]
    rows = [("default (`configs/dam_break.toml`)", d)]
    rows += [(f"`--preset {name}` ({', '.join(f'`{x}`' for x in PRESETS[name])})", p)
             for name, p in preset_points(result).items()]
    cheap = min((points[n] for n in result["pareto"]), key=lambda p: p["wall_per_sim_s"])
    if all(cheap is not p for _, p in rows):
        rows.append((f"cheapest on the Pareto front: {cheap['name']}", cheap))
    rows += [(p["name"], p) for p in result.get("peers", []) if p["status"] == "completed"]
    lines = ["| setting | s per simulated s | vs default | steps | front error (aligned) | "
             "front speed |", "|---|---|---|---|---|---|"]
    for label, p in rows:
        lines.append(f"| {label} | {p['wall_per_sim_s']:.1f} | "
                     f"{d['wall_per_sim_s'] / p['wall_per_sim_s']:.2f}x | {p['steps']} | "
                     f"{100 * p['front_error_aligned']:.1f} % | "
                     f"{100 * p['front_speed_error']:+.1f} % |")
    return ("\n".join(lines) + f"\n\nThe 1 s dam break ({d['n_moving']} water particles, "
            "float32; the peers in their own settings), stepping time per simulated second "
            "(compilation apart), front against Martin & Moyce aligned at the experiment's time "
            f"origin. Commit {commits([p for _, p in rows if any(p is q for q in result['points'])])}, "
            f"{result['machine']['cpu_count']} CPUs; every point: docs/performance.md.\n")


def commits(points) -> str:
    """The commits the points were measured at (each point records its own), most points
    first: ``"abc123 (19 points), def456 (2 points)"``."""
    count: dict = {}
    for p in points:
        count[p.get("commit")] = count.get(p.get("commit"), 0) + 1
    return ", ".join(f"{c or 'not recorded'} ({n} point{'s' if n > 1 else ''})"
                     for c, n in sorted(count.items(), key=lambda kv: -kv[1]))


def table(result) -> str:
    """Every point as a markdown table (docs/performance.md)."""
    rows = {p["name"]: p for p in result["points"]}
    lines = ["| setting | s per simulated s | compile s | steps | CG it. mean | peak MB | "
             "front error (aligned) | front speed error |", "|---|---|---|---|---|---|---|---|"]
    for p in sorted(result["points"], key=lambda p: p["wall_per_sim_s"]):
        if p["status"] != "completed":
            lines.append(f"| {p['name']} | {p['status']} at t = {p['t_reached']:.3f} s | | | | | | |")
            continue
        mark = " (Pareto)" if p["name"] in result["pareto"] else ""
        lines.append(
            f"| {p['name']}{mark} | {p['wall_per_sim_s']:.1f} | {p['compile_s']:.1f} | {p['steps']} | "
            f"{p['cg_mean']:.1f} | {p['peak_memory_mb']:.0f} | {100 * p['front_error_aligned']:.1f} % | "
            f"{100 * p['front_speed_error']:+.1f} % |")
    for p in result.get("peers", []):  # the established code, measured on the same machine
        cg = "" if p.get("cg_mean") is None else f"{p['cg_mean']:.1f}"
        speed = p.get("front_speed_error")
        state = "" if p["status"] == "completed" else f" ({p['status']})"
        lines.append(
            f"| {p['name']}{state} | {p['wall_per_sim_s']:.1f} | {p['compile_s']:.1f} | {p['steps']} | "
            f"{cg} | {p['peak_memory_mb']:.0f} | {100 * p['front_error_aligned']:.1f} % | "
            + ("" if speed is None or not math.isfinite(speed) else f"{100 * speed:+.1f} %") + " |")
    m = result["machine"]
    d = rows.get("default")
    repeats = sorted({p["repeats"] for p in result["points"]})
    runs = ("a single run" if repeats == [1] else
            "the median of " + "-".join(str(r) for r in (repeats[0], repeats[-1])) + " runs")
    text = "\n".join(lines) + (
        f"\n\nThe dam break of `configs/dam_break.toml` to t = {result['t_end']:g} s, one factor "
        f"changed at a time, then combinations of the cheap ones; stepping time is {runs} in one process per point (compilation apart), front errors against Martin & Moyce "
        f"Table 2 aligned at the experiment's time origin. JAX {m['jax']} on {m['backend']} "
        f"({m['cpu_count']} CPUs), commit {commits(result['points'])}. Written by `benchmarks/speed_accuracy.py` "
        "(`docs/speed_accuracy.json`, chart `docs/speed_accuracy.png`).")
    if result.get("peers"):
        text += (" PySPH rows (`benchmarks/peers/run_peers.py`, serial, float64, its own example "
                 "settings): their pressure iterations in the CG column, each with its own "
                 "tolerance measure; compile is PySPH's cold Cython build.")
    cores = result["machine"]["cpu_count"] or 1
    loaded = [f"{p['name']} ({p['load_average_at_start']:.1f})" for p in result["points"]
              if (p.get("load_average_at_start") or 0.0) > cores]
    if loaded:
        text += (f" Started with the load average above the {cores} cores (other work on the "
                 "machine): " + ", ".join(loaded) + ".")
    unmeasured = [name for name in POINTS if name not in rows]
    if unmeasured:
        text += " Defined in `POINTS` and not measured yet: " + ", ".join(unmeasured) + "."
    if d is not None:
        text += (f" Default: {d['n_moving']} water particles, {d['steps']} steps, "
                 f"{1e3 * d['wall_per_sim_s'] / d['steps'] * d['t_reached']:.1f} ms per step.")
    if result.get("scaling"):
        rows_s = result["scaling"]
        text += (" PPE matvec per particle: " + ", ".join(
            f"{r['ns_per_particle']:.0f} ns at {r['n_moving']}" for r in rows_s)
            + " water particles (`docs/matvec_scaling.png`"
            + (f", commit {result['scaling_machine']['commit']}" if result.get("scaling_machine")
               else "") + ").")
    return text + "\n"


def main():
    from jsph.io import write_marker_block
    from step_cost import machine
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", nargs="*", default=["all"])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--json", default=str(ROOT / "docs" / "speed_accuracy.json"))
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--render", action="store_true")
    ap.add_argument("--scaling", action="store_true")
    ap.add_argument("--scaling-sizes", nargs="*", type=int,
                    default=[1000, 4000, 16000, 64000, 128000])
    ap.add_argument("--one", help=argparse.SUPPRESS)  # internal: run one point, print JSON
    args = ap.parse_args()
    if args.one:
        print("RESULT " + json.dumps(run_point(args.one, args.repeats, args.t_end)), flush=True)
        return
    path = Path(args.json)
    if args.render:
        result = json.loads(path.read_text())
    else:
        names = (QUICK if args.points == ["quick"] else
                 list(POINTS) if args.points == ["all"] else args.points)
        result = json.loads(path.read_text()) if path.exists() else {}
        old = {p["name"]: p for p in result.get("points", [])}
        for name in names:
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
            proc = subprocess.run([sys.executable, __file__, "--one", name, "--repeats",
                                   str(args.repeats), "--t-end", str(args.t_end)],
                                  capture_output=True, text=True, cwd=ROOT)
            line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
            if proc.returncode or not line:
                raise SystemExit(f"point {name} failed:\n{proc.stderr[-3000:]}")
            old[name] = dict(json.loads(line[0][7:]), commit=machine()["commit"],
                             load_average_at_start=load)
            p = old[name]
            print(f"{name:28s} {p['status']:10s} {p['wall_per_sim_s']:7.1f} s/s  compile "
                  f"{p['compile_s']:5.1f} s  steps {p['steps']:5d}  CG {p['cg_mean']:5.1f}  "
                  f"aligned {100 * p['front_error_aligned']:.2f} %  speed "
                  f"{100 * p['front_speed_error']:+.2f} %", flush=True)
            result.update(points=[old[k] for k in POINTS if k in old], t_end=args.t_end,
                          machine=machine())
            result.setdefault("peers", [])
            result["pareto"] = pareto(result["points"])
            path.write_text(json.dumps(result, indent=2))
        if args.scaling:
            result["scaling"] = scaling(args.scaling_sizes)
            result["scaling_machine"] = machine()
            path.write_text(json.dumps(result, indent=2))
    result["pareto"] = pareto(result["points"])
    chart(result, path.with_suffix(".png"))
    if result.get("scaling"):
        scaling_chart(result, path.parent / "matvec_scaling.png")
    write_marker_block(Path(args.readme), "speed-accuracy", readme_summary(result))
    write_marker_block(Path(args.doc), "speed-accuracy-points", table(result))


if __name__ == "__main__":
    main()
