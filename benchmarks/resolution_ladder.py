"""Dam-break resolution ladder against Martin & Moyce (1952): the validation table of
docs/validation.md and its summary in README.md.

Usage:  python benchmarks/resolution_ladder.py [DX ...] [--t-end 0.4] [--out docs]
                                               [--doc docs/validation.md] [--readme README.md]
        python benchmarks/resolution_ladder.py --render    (tables from OUT/validation_ladder.json)

Runs the default dam break (configs/dam_break.toml, nothing tuned to the data) at each dx
(default 0.016 0.008 0.004), all with the same physical setup, to ``t_end`` (0.4 s covers
T <= 4.7 and tau <= 3.3). For every run it measures the front error against Table 2
(T in [0.8, 3], raw and after one time shift dT), the residual-column-height error against
Table 6 (tau <= 3), the volume drift and the energy. dT is fitted once, on the dx = 0.008
run, and applied unchanged at every resolution. Writes ``OUT/validation_ladder.json``,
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
FIT_DX = 0.008
#: fronts at successive dx must agree within this (max |dZ|/Z over T in [0, 3]), as in the
#: slow test tests/test_validation.py::test_dam_break_dx_0004_front_and_convergence
CONVERGENCE_TARGET = 0.03


def run(dx: float, t_end: float) -> dict:
    cfg = config.load(ROOT / "configs" / "dam_break.toml",
                      [f"scene.dx={dx!r}", f"time.t_end={t_end!r}", "time.frame_interval=0.01"])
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
        height=validation.height_error(s["time"], s["column_height"], a),
        t=s["time"], front=s["front"], column_height=s["column_height"])


def table(rows, shift) -> str:
    head = ("| dx (m) | fluid particles | steps | wall time (s) | front mean / max, raw | "
            f"front mean, dT = {shift:g} | height mean / max | volume drift | E_max/E0 |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {r['dx']:g} | {r['particles']} | {r['steps']} | {r['wall_time_s']:.0f} "
             f"(+{r['compile_time_s']:.0f} compile) | {100 * r['front_raw']['mean']:.1f} % / "
             f"{100 * r['front_raw']['max']:.1f} % | {100 * r['front_shifted']['mean']:.1f} % | "
             f"{r['height']['mean']:.3f} / {r['height']['max']:.3f} | "
             f"{100 * r['volume_drift_max']:.2f} % | {r['energy_max_relative']:.5f} |"
             for r in rows]
    return head + "\n".join(lines) + "\n"


def footer(meta) -> str:
    conv = "; ".join(f"dx {fine['dx']:g} vs {coarse['dx']:g}: "
                     f"{100 * fine['front_difference_to_coarser']:.1f} %"
                     for coarse, fine in zip(meta["runs"], meta["runs"][1:]))
    return (f"\nTime shift dT = {meta['time_shift_T']:g} (T units) fitted at dx = {FIT_DX}. Front "
            f"convergence (max |dZ|/Z over T in [0, 3]): {conv}. Produced by "
            f"`benchmarks/resolution_ladder.py` (t_end = {meta['t_end']:g} s, {meta['machine']}, "
            f"{meta['dtype']}).\n")


def summary(meta) -> str:
    """The README's short version: errors against the experiment and between resolutions."""
    shift = meta["time_shift_T"]
    head = (f"| dx (m) | front vs Table 2, raw (mean / max) | front after dT = {shift:g} (mean) | "
            "column height vs Table 6 (mean abs.) | front vs the next coarser dx |\n"
            "|---|---|---|---|---|\n")
    lines = []
    for r in meta["runs"]:
        diff = r.get("front_difference_to_coarser")
        lines.append(f"| {r['dx']:g} | {100 * r['front_raw']['mean']:.1f} % / "
                     f"{100 * r['front_raw']['max']:.1f} % | "
                     f"{100 * r['front_shifted']['mean']:.1f} % | "
                     f"{r['height']['mean']:.3f} | "
                     + ("-" if diff is None else f"{100 * diff:.1f} %") + " |")
    targets = (f"| target | <= {100 * validation.FRONT_MEAN_TARGET:g} % / "
               f"<= {100 * validation.FRONT_MAX_TARGET:g} % | "
               f"<= {100 * validation.FRONT_SHIFTED_MEAN_TARGET:g} % | "
               f"<= {validation.HEIGHT_MEAN_TARGET:g} | <= {100 * CONVERGENCE_TARGET:g} % |")
    return (head + "\n".join(lines + [targets]) + "\n\nDam break to t = "
            f"{meta['t_end']:g} s, written by `benchmarks/resolution_ladder.py` "
            "([details](docs/validation.md#resolution-ladder)).\n")



def render(meta, doc: Path, readme: Path) -> str:
    md = table(meta["runs"], meta["time_shift_T"]) + footer(meta)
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
        # runs before these fields were stored: the ladder's defaults of that time
        meta.setdefault("t_end", round(meta["runs"][0]["t_end"], 6))
        meta.setdefault("machine", "x86_64")
        meta.setdefault("dtype", "float32")
        print(render(meta, Path(args.doc), Path(args.readme)))
        return
    if FIT_DX not in args.dx:
        raise SystemExit(f"the ladder must include dx = {FIT_DX} (dT is fitted there)")
    rows = [run(dx, args.t_end) for dx in sorted(args.dx, reverse=True)]
    fit = next(r for r in rows if r["dx"] == FIT_DX)
    shift, _ = validation.fit_time_shift(fit["t"], fit["front"], fit["a"])
    for r in rows:
        r["front_shifted"] = validation.front_error(r["t"], r["front"], r["a"], time_shift=shift)
    for coarse, fine in zip(rows, rows[1:]):
        fine["front_difference_to_coarser"] = validation.front_difference(
            coarse["t"], coarse["front"], fine["t"], fine["front"], fine["a"])
    out.mkdir(parents=True, exist_ok=True)
    plotting.front_vs_experiment([(np.r_[0.0, r["t"]], np.r_[r["a"], r["front"]]) for r in rows],
                                 fit["a"], out / "validation_front.png",
                                 labels=[f"jsph dx = {r['dx']:g} m" for r in rows])
    keep = [{k: v for k, v in r.items() if k not in ("t", "front", "column_height")} for r in rows]
    meta = dict(time_shift_T=shift, t_end=args.t_end, dtype=rows[0]["dtype"],
                machine=platform.processor() or platform.machine(), runs=keep)
    (out / "validation_ladder.json").write_text(json.dumps(meta, indent=2))
    # the curves themselves (per-step time, front, column height, all in m and s), for re-analysis
    np.savez(out / "validation_ladder_fronts.npz",
             **{f"{k}_{r['dx']:g}": r[k] for r in rows for k in ("t", "front", "column_height")})
    print(render(meta, Path(args.doc), Path(args.readme)))


if __name__ == "__main__":
    main()
