"""Sediment dam break: sweep of the density ratio c, the sediment-front lag and stability.

Usage:  python benchmarks/sediment_sweep.py [C ...] [--t-end 2.0] [--out docs] [--readme README.md]

Runs configs/dam_break_sediment.toml (bottom quarter of the column is sediment) for each c
(default 1 1.5 2 2.65 4 8) to ``t_end`` and reports per c: how far it ran and why it stopped,
the sediment front at 0.2/0.4/0.8 s, its lag behind the c = 1 sediment front (the same
particles as plain water), the water front, spray, CG iterations and energy. Writes
``OUT/sediment_sweep.json`` and ``OUT/sediment_front.png`` and replaces the table between
``<!-- sediment:start -->`` and ``<!-- sediment:end -->`` in the README.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from jsph import config, plotting, rollout, scenes

ROOT = Path(__file__).resolve().parents[1]
REPORT_TIMES = (0.2, 0.4, 0.8)


def run(c: float, t_end: float) -> dict:
    cfg = config.load(ROOT / "configs" / "dam_break_sediment.toml",
                      [f"physics.c={c!r}", f"time.t_end={t_end!r}", "time.frame_interval=0.01"])
    scene = scenes.build(cfg)
    _, traj = rollout.simulate(scene, progress=False, raise_on_fault=False)
    s = traj.series
    energy = s["kinetic_energy"] + s["potential_energy"]
    return dict(c=c, t_reached=float(traj.final.time), stable=traj.fault == 0 and traj.completed,
                fault=traj.fault_message or None, steps=traj.steps, wall_time_s=traj.wall_time_s,
                cg_mean=float(np.mean(s["cg_iterations"])), cg_max=int(np.max(s["cg_iterations"])),
                spray_max=float(np.max(s["spray_fraction"])),
                min_pressure=float(np.min(s["min_pressure"])), max_pressure=float(np.max(s["max_pressure"])),
                energy_max_relative=float(np.max(energy) / energy[0]),
                t=s["time"], sediment_front=s["sediment_front"], water_front=s["front"],
                centroid_y=s["sediment_centroid_y"])


def at(r, key, t):
    return float(np.interp(t, r["t"], r[key])) if t <= r["t"][-1] else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("c", nargs="*", type=float, default=[1.0, 1.5, 2.0, 2.65, 4.0, 8.0])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    args = ap.parse_args()
    if 1.0 not in args.c:
        raise SystemExit("the sweep needs c = 1 (the reference the lag is measured against)")
    runs = [run(c, args.t_end) for c in sorted(args.c)]
    ref = runs[0]
    # lag of the sediment front behind the c = 1 run, on the c = 1 time grid
    for r in runs:
        t_common = ref["t"][ref["t"] <= r["t"][-1]]
        r["lag"] = (t_common, np.interp(t_common, ref["t"], ref["sediment_front"])
                    - np.interp(t_common, r["t"], r["sediment_front"]))
        late = t_common > 0.2
        r["lag_min_after_0.2s"] = float(np.min(r["lag"][1][late])) if late.any() else float("nan")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plotting.curves([(r["t"], r["sediment_front"]) for r in runs] + [(ref["t"], ref["water_front"])],
                    [f"sediment front, c = {r['c']:g}" for r in runs] + ["water front, c = 1"],
                    "t (s)", "front x (m)", out / "sediment_front.png")
    plotting.curves([r["lag"] for r in runs[1:]], [f"c = {r['c']:g}" for r in runs[1:]],
                    "t (s)", "sediment-front lag behind c = 1 (m)", out / "sediment_lag.png")
    head = ("| c | ran to (s) | stopped by | steps | CG mean | spray max | "
            + " | ".join(f"sediment front / lag at {t:g} s (m)" for t in REPORT_TIMES)
            + " | min lag after 0.2 s (m) |\n|" + "---|" * (7 + len(REPORT_TIMES)) + "\n")
    lines = []
    for r in runs:
        cells = [f"{at(r, 'sediment_front', t):.3f} / {float(np.interp(t, *r['lag'])) if t <= r['lag'][0][-1] else float('nan'):.3f}"
                 for t in REPORT_TIMES]
        lines.append(f"| {r['c']:g} | {r['t_reached']:.3f} | {r['fault'] or 'completed'} | {r['steps']} | "
                     f"{r['cg_mean']:.0f} | {100 * r['spray_max']:.1f} % | " + " | ".join(cells)
                     + f" | {r['lag_min_after_0.2s']:.4f} |")
    md = head + "\n".join(lines) + "\n\nProduced by `benchmarks/sediment_sweep.py` (dx = 0.008 m, float32).\n"
    keep = [{k: (v if not isinstance(v, (np.ndarray, tuple)) else None) for k, v in r.items()
             if k not in ("t", "sediment_front", "water_front", "centroid_y", "lag")} for r in runs]
    (out / "sediment_sweep.json").write_text(json.dumps(keep, indent=2))
    readme = Path(args.readme)
    text = readme.read_text() if readme.is_file() else ""
    a, b = "<!-- sediment:start -->", "<!-- sediment:end -->"
    if a in text and b in text:
        readme.write_text(text[: text.index(a) + len(a)] + "\n" + md + text[text.index(b):])
    print(md)


if __name__ == "__main__":
    main()
