"""Sediment dam break: sweep of the density ratio c, the sediment-front lag and stability.

Usage:  python benchmarks/sediment_sweep.py [C ...] [--t-end 2.0] [--out docs] [--doc docs/validation.md]
        python benchmarks/sediment_sweep.py --render    (the table from OUT/sediment_sweep.json)

Runs configs/dam_break_sediment.toml (bottom quarter of the column is sediment) for each c
(default 1 1.5 2 2.65 4 8 20) to ``t_end``, all values as one batch (``jsph.sweep``, one CPU
device per core), and reports per c: how far it ran and why it stopped,
the sediment front at 0.2/0.4/0.8 s, its lag behind the c = 1 sediment front (the same
particles as plain water), the water front, spray, CG iterations and energy. Writes
``OUT/sediment_sweep.json``, ``OUT/sediment_front.png`` and ``OUT/sediment_lag.png`` and
replaces the table between ``<!-- sediment:start -->`` and ``<!-- sediment:end -->`` in
docs/validation.md. ``--render`` rewrites the table from the JSON of the last run (one
written by this version, which stores the table's cells), without running anything.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from jsph import batch, config, plotting
from jsph.io import cg_tol_note, write_marker_block

ROOT = Path(__file__).resolve().parents[1]
REPORT_TIMES = (0.2, 0.4, 0.8)


def run(values, t_end: float) -> list[dict]:
    """Every c of ``values`` as one batch (:func:`jsph.sweep`, each member as its own
    ``jsph run --set physics.c=...`` would be), one result dict per member."""
    cfg = config.load(ROOT / "configs" / "dam_break_sediment.toml",
                      [f"time.t_end={t_end!r}", "time.frame_interval=0.01"])
    scene, params, particles, labels = batch.members(cfg, {"c": list(values)})
    result = batch.sweep(scene, params, particles=particles, labels=labels, progress=True)
    out = []
    for label, traj in zip(labels, result.members):
        s = traj.series
        energy = s["kinetic_energy"] + s["potential_energy"]
        out.append(dict(
            c=label["c"], dx=cfg.scene.dx, dtype=cfg.solver.dtype, cg_tol=cfg.solver.cg_tol,
            t_reached=float(traj.final.time), stable=traj.fault == 0 and traj.completed,
            fault=traj.fault_message or None, steps=traj.steps, wall_time_s=traj.wall_time_s,
            cg_mean=float(np.mean(s["cg_iterations"])), cg_max=int(np.max(s["cg_iterations"])),
            spray_max=float(np.max(s["spray_fraction"])),
            min_pressure=float(np.min(s["min_pressure"])),
            max_pressure=float(np.max(s["max_pressure"])),
            energy_max_relative=float(np.max(energy) / energy[0]),
            t=s["time"], sediment_front=s["sediment_front"], water_front=s["front"],
            centroid_y=s["sediment_centroid_y"]))
    return out


def at(r, key, t):
    return float(np.interp(t, r["t"], r[key])) if t <= r["t"][-1] else float("nan")


def table(runs, meta) -> str:
    head = ("| c | ran to (s) | stopped by | steps | CG mean | spray max | "
            + " | ".join(f"sediment front / lag at {t:g} s (m)" for t in meta["report_times"])
            + " | min lag after 0.2 s (m) |\n|" + "---|" * (7 + len(meta["report_times"])) + "\n")
    lines = []
    for r in runs:
        cells = [f"{front:.3f} / {lag:.3f}" for front, lag in zip(r["front_at"], r["lag_at"])]
        lines.append(f"| {r['c']:g} | {r['t_reached']:.3f} | {r['fault'] or 'completed'} | {r['steps']} | "
                     f"{r['cg_mean']:.0f} | {100 * r['spray_max']:.1f} % | " + " | ".join(cells)
                     + f" | {r['lag_min_after_0.2s']:.4f} |")
    return (head + "\n".join(lines) + f"\n\nProduced by `benchmarks/sediment_sweep.py` "
            f"(dx = {meta['dx']:g} m, t_end = {meta['t_end']:g} s, {meta['dtype']}"
            + cg_tol_note([meta["cg_tol"]] if "cg_tol" in meta else [],
                          "configs/dam_break_sediment.toml", ROOT)
            + (f", commit {meta['revision']}" if meta.get("revision") else "") + ").\n")



def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("c", nargs="*", type=float, default=[1.0, 1.5, 2.0, 2.65, 4.0, 8.0, 20.0])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--render", action="store_true",
                    help="rewrite the table from OUT/sediment_sweep.json; run nothing")
    args = ap.parse_args()
    out = Path(args.out)
    if not args.render:  # one CPU device per core, before JAX starts
        import jax
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    if args.render:
        saved = json.loads((out / "sediment_sweep.json").read_text())
        if not isinstance(saved, dict) or "runs" not in saved:
            raise SystemExit(f"{out / 'sediment_sweep.json'} was written by an older version "
                             "without the table's cells; rerun the sweep")
        md = table(saved["runs"], saved)
        write_marker_block(Path(args.doc), "sediment", md)
        print(md)
        return
    if 1.0 not in args.c:
        raise SystemExit("the sweep needs c = 1 (the reference the lag is measured against)")
    runs = run(sorted(args.c), args.t_end)
    ref = runs[0]
    # lag of the sediment front behind the c = 1 run, on the c = 1 time grid
    for r in runs:
        t_common = ref["t"][ref["t"] <= r["t"][-1]]
        r["lag"] = (t_common, np.interp(t_common, ref["t"], ref["sediment_front"])
                    - np.interp(t_common, r["t"], r["sediment_front"]))
        late = t_common > 0.2
        r["lag_min_after_0.2s"] = float(np.min(r["lag"][1][late])) if late.any() else float("nan")
        r["front_at"] = [at(r, "sediment_front", t) for t in REPORT_TIMES]
        r["lag_at"] = [float(np.interp(t, *r["lag"])) if t <= r["lag"][0][-1] else float("nan")
                       for t in REPORT_TIMES]
    out.mkdir(parents=True, exist_ok=True)
    plotting.curves([(r["t"], r["sediment_front"]) for r in runs] + [(ref["t"], ref["water_front"])],
                    [f"sediment front, c = {r['c']:g}" for r in runs] + ["water front, c = 1"],
                    "t (s)", "front x (m)", out / "sediment_front.png")
    plotting.curves([r["lag"] for r in runs[1:]], [f"c = {r['c']:g}" for r in runs[1:]],
                    "t (s)", "sediment-front lag behind c = 1 (m)", out / "sediment_lag.png")
    keep = [{k: (v if not isinstance(v, (np.ndarray, tuple)) else None) for k, v in r.items()
             if k not in ("t", "sediment_front", "water_front", "centroid_y", "lag")} for r in runs]
    from jsph.io import revision
    meta = dict(dx=ref["dx"], t_end=args.t_end, dtype=ref["dtype"], cg_tol=ref["cg_tol"],
                revision=revision(ROOT), report_times=list(REPORT_TIMES))
    md = table(keep, meta)
    (out / "sediment_sweep.json").write_text(json.dumps(dict(meta, runs=keep), indent=2))
    write_marker_block(Path(args.doc), "sediment", md)
    print(md)


if __name__ == "__main__":
    main()
