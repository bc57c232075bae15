"""Dam-break resolution ladder against Martin & Moyce (1952): the validation table of
docs/validation.md and its summary in README.md.

Usage:  python benchmarks/resolution_ladder.py [DX ...] [--t-end 0.4] [--out docs]
                                               [--doc docs/validation.md] [--readme README.md]
        python benchmarks/resolution_ladder.py --render    (tables from OUT/validation_ladder.json)

Runs the default dam break (configs/dam_break.toml, nothing tuned to the data) at each dx
(default 0.016 0.008 0.004) on one geometry (:data:`GEOMETRY`: a column a = 0.144 m wide and
2a high in a tank 4a wide, lengths that every dx of the ladder divides, so every rung is the
same problem) to ``t_end`` (0.4 s covers T <= 4.7 and tau <= 3.3). For every run it measures
the front against Table 2 (T in [0.8, 3]) raw and aligned at the experiment's own time origin
(the simulated front crossing Z = 1.44 at T = 1.19; no parameter), the front speed dZ/dT over
Z in [1.5, 3.5] against Table 2's (no time shift changes it), the residual-column-height error
against Table 6 (tau <= 3), the volume drift and the energy; and between successive rungs the
largest difference of the fronts. Writes ``OUT/validation_ladder.json``,
``OUT/validation_ladder_fronts.npz`` (the curves) and ``OUT/validation_front.png``, replaces
the table between ``<!-- ladder:start -->`` and ``<!-- ladder:end -->`` in docs/validation.md
and the summary between ``<!-- ladder-summary:start -->`` and ``<!-- ladder-summary:end -->``
in the README. ``--render`` rewrites both blocks from the JSON of the last run, without
running anything.
"""
from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from jsph import config, plotting, rollout, scenes, validation
from jsph.io import write_marker_block

ROOT = Path(__file__).resolve().parents[1]
#: the ladder's one geometry, m: the default column (a = 0.144 m, 2a high) in a tank 4a wide
#: (the default tank, 0.584 m, is not a whole number of dx = 0.016)
GEOMETRY = dict(column_width=0.144, column_height=0.288, tank_width=0.576)
#: fronts at successive dx must agree within this (max |dZ|/Z over T in [0, 3]), as in the
#: slow test tests/test_validation.py::test_dam_break_fronts_converge_under_refinement
CONVERGENCE_TARGET = 0.03


def overrides(dx: float, t_end: float) -> list[str]:
    """The ladder's rung at ``dx`` as ``--set`` overrides of configs/dam_break.toml."""
    return ([f"scene.dx={dx!r}", f"time.t_end={t_end!r}", "time.frame_interval=0.01"]
            + [f"scene.{k}={v!r}" for k, v in GEOMETRY.items()])


def run(dx: float, t_end: float) -> dict:
    cfg = config.load(ROOT / "configs" / "dam_break.toml", overrides(dx, t_end))
    scene = scenes.build(cfg)
    start = time.perf_counter()
    _, traj = rollout.simulate(scene, progress=False, raise_on_fault=False)
    s = traj.series
    energy = s["kinetic_energy"] + s["potential_energy"]
    a = scene.geometry.column_width
    return dict(
        dx=dx, dtype=cfg.solver.dtype, particles=scene.n_fluid, n_total=int(scene.static.n),
        steps=traj.steps,
        t_end=float(traj.final.time), fault=traj.fault_message or None,
        wall_time_s=traj.wall_time_s, compile_time_s=traj.compile_time_s,
        total_time_s=time.perf_counter() - start, a=a,
        cg_mean=float(np.mean(s["cg_iterations"])),
        volume_drift_max=float(np.max(np.abs(s["volume"] / s["volume"][0] - 1.0))),
        energy_max_relative=float(np.max(energy) / energy[0]),
        front_raw=validation.front_error(s["time"], s["front"], a),
        front_aligned=validation.aligned_front_error(s["time"], s["front"], a),
        front_speed=validation.front_speed_error(s["time"], s["front"], a),
        height=validation.height_error(s["time"], s["column_height"], a),
        t=s["time"], front=s["front"], column_height=s["column_height"])


def _pct(x) -> str:
    return f"{100 * x:.1f} %"


def table(rows) -> str:
    head = ("| dx (m) | fluid particles | steps | wall time (s) | front raw, mean / max | "
            "front aligned, mean / max | front speed dZ/dT (error) | height mean / max | "
            "volume drift | E_max/E0 |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {r['dx']:g} | {r['particles']} | {r['steps']} | {r['wall_time_s']:.0f} "
             f"(+{r['compile_time_s']:.0f} compile) | {_pct(r['front_raw']['mean'])} / "
             f"{_pct(r['front_raw']['max'])} | {_pct(r['front_aligned']['mean'])} / "
             f"{_pct(r['front_aligned']['max'])} | {r['front_speed']['simulated']:.3f} "
             f"({100 * r['front_speed']['error']:+.1f} %) | "
             f"{r['height']['mean']:.3f} / {r['height']['max']:.3f} | "
             f"{100 * r['volume_drift_max']:.2f} % | {r['energy_max_relative']:.5f} |"
             for r in rows]
    return head + "\n".join(lines) + "\n"


def footer(meta) -> str:
    runs = meta["runs"]
    conv = "; ".join(f"dx {fine['dx']:g} vs {coarse['dx']:g}: "
                     f"{_pct(fine['front_difference_to_coarser'])}"
                     for coarse, fine in zip(runs, runs[1:]))
    g = meta["geometry"]
    shifts = ", ".join(f"{r['front_aligned']['shift']:+.3f}" for r in runs)
    return (f"\nOne geometry at every dx: column {g['column_width']:g} m x "
            f"{g['column_height']:g} m in a tank {g['tank_width']:g} m wide. Aligned: the "
            f"simulated front moved in time to cross Z = {validation.ORIGIN_Z:g} at "
            f"T = {validation.ORIGIN_T:g}, the experiment's origin (the moves, in T: {shifts}); "
            f"Table 2's front speed is {runs[0]['front_speed']['experiment']:.3f} (the same "
            f"straight fit over Z in [{validation.SPEED_Z_RANGE[0]:g}, "
            f"{validation.SPEED_Z_RANGE[1]:g}]). Front convergence (max |dZ|/Z over T in "
            f"[0, 3]): {conv}. Produced by `benchmarks/resolution_ladder.py` "
            f"(t_end = {meta['t_end']:g} s, {meta['machine']}, {meta['dtype']}).\n")


def summary(meta) -> str:
    """The README's short version: errors against the experiment and between resolutions."""
    head = ("| dx (m) | front vs Table 2, raw (mean / max) | aligned at Z = 1.44 (mean / max) "
            "| front speed | column height vs Table 6 (mean abs.) | front vs the next coarser dx |\n"
            "|---|---|---|---|---|---|\n")
    lines = []
    for r in meta["runs"]:
        diff = r.get("front_difference_to_coarser")
        lines.append(f"| {r['dx']:g} | {_pct(r['front_raw']['mean'])} / "
                     f"{_pct(r['front_raw']['max'])} | {_pct(r['front_aligned']['mean'])} / "
                     f"{_pct(r['front_aligned']['max'])} | "
                     f"{100 * r['front_speed']['error']:+.1f} % | {r['height']['mean']:.3f} | "
                     + ("-" if diff is None else _pct(diff)) + " |")
    targets = (f"| target (dx <= {validation.FRONT_TARGET_DX:g}) | reported | "
               f"<= {100 * validation.FRONT_ALIGNED_MEAN_TARGET:g} % / "
               f"<= {100 * validation.FRONT_ALIGNED_MAX_TARGET:g} % | "
               f"within {100 * validation.FRONT_SPEED_TARGET:g} % | "
               f"<= {validation.HEIGHT_MEAN_TARGET:g} (every dx) | <= {100 * CONVERGENCE_TARGET:g} % |")
    return (head + "\n".join(lines + [targets]) + "\n\nDam break to t = "
            f"{meta['t_end']:g} s on one geometry, no parameter fitted to the data, written by "
            "`benchmarks/resolution_ladder.py` ([details](docs/validation.md#resolution-ladder)).\n")


def render(meta, doc: Path, readme: Path) -> str:
    md = table(meta["runs"]) + footer(meta)
    write_marker_block(doc, "ladder", md)
    write_marker_block(readme, "ladder-summary", summary(meta))
    return md


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dx", nargs="*", type=float, default=[0.016, 0.008, 0.004])
    ap.add_argument("--t-end", type=float, default=0.4)
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--render", action="store_true",
                    help="rewrite the blocks from OUT/validation_ladder.json; run nothing")
    args = ap.parse_args()
    out = Path(args.out)
    if args.render:
        meta = json.loads((out / "validation_ladder.json").read_text())
        print(render(meta, Path(args.doc), Path(args.readme)))
        return
    rows = [run(dx, args.t_end) for dx in sorted(args.dx, reverse=True)]
    for coarse, fine in zip(rows, rows[1:]):
        fine["front_difference_to_coarser"] = validation.front_difference(
            coarse["t"], coarse["front"], fine["t"], fine["front"], fine["a"])
    out.mkdir(parents=True, exist_ok=True)
    plotting.front_vs_experiment([(np.r_[0.0, r["t"]], np.r_[r["a"], r["front"]]) for r in rows],
                                 rows[0]["a"], out / "validation_front.png",
                                 labels=[f"jsph dx = {r['dx']:g} m" for r in rows])
    keep = [{k: v for k, v in r.items() if k not in ("t", "front", "column_height")} for r in rows]
    meta = dict(geometry=GEOMETRY, t_end=args.t_end, dtype=rows[0]["dtype"],
                machine=platform.processor() or platform.machine(), runs=keep)
    (out / "validation_ladder.json").write_text(json.dumps(meta, indent=2))
    # the curves themselves (per-step time, front, column height, all in m and s), for re-analysis
    np.savez(out / "validation_ladder_fronts.npz",
             **{f"{k}_{r['dx']:g}": r[k] for r in rows for k in ("t", "front", "column_height")})
    print(render(meta, Path(args.doc), Path(args.readme)))


if __name__ == "__main__":
    main()
