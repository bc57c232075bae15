"""Impact pressure on the downstream wall: the Buchner (2002) dam break, sensors P1 and P2.

Usage: python benchmarks/impact_pressure.py [--h-over-dx 40 80] [--t-end 1.75]
                                            [--json docs/impact_pressure.json]
                                            [--doc docs/validation.md] [--render]

Runs ``configs/dam_break_buchner.toml`` at each H/dx (dx = 0.6 m / (H/dx)) to ``t_end``,
samples P1 and P2 every step (``[[probes]]``) and scores them with
``jsph.validation.buchner_report``: first arrival (P > 0.3 rho g H at P1), the plateau mean over
T in [3.5, 5], the largest sample after T = 3 against twice the experiment's peak, and the
noise (std of P minus its 0.2-T running mean over T in [3, 5]); the targets grade P1 at
H/dx >= 80, every other row is reported. Writes the JSON (with the probe series), the figure
``docs/impact_pressure.png`` (every resolution, the experiment and the delta-SPH curves of
Marrone et al. 2011 and De Courcy et al. 2024) and the block ``impact-pressure`` of
docs/validation.md. ``--render`` redraws figure and block from the JSON.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dam_break_buchner.toml"


def run(h_over_dx: int, t_end: float) -> dict:
    from jsph import config, probes, rollout, scenes, validation
    H = validation.BUCHNER_GEOMETRY["column_height"]
    cfg = config.load(CONFIG, [f"scene.dx={H / h_over_dx!r}", f"time.t_end={t_end!r}"])
    scene = scenes.build(cfg)
    start = time.perf_counter()
    _, traj = rollout.simulate(scene, progress=True, raise_on_fault=False)
    s = traj.series
    values = probes.table(scene.probe_names, s)
    rows = validation.buchner_report(s["time"], values, gravity=cfg.physics.gravity,
                                     rho=cfg.physics.rho0, targets=h_over_dx >= 80)
    stride = max(1, len(s["time"]) // 4000)  # keep the JSON small: about 4000 samples
    return dict(h_over_dx=h_over_dx, dx=cfg.scene.dx, n_moving=scene.static.n_moving,
                steps=traj.steps, t_reached=float(traj.final.time), completed=traj.completed,
                fault=traj.fault_message or None, wall_time_s=traj.wall_time_s,
                total_time_s=time.perf_counter() - start, rows=rows,
                t=s["time"][::stride].tolist(),
                probes={n: np.asarray(values[n])[::stride].tolist() for n in scene.probe_names})


def figure(result, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jsph import validation
    H, g, rho = validation.BUCHNER_GEOMETRY["column_height"], 9.81, 1000.0
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.4), sharex=True, constrained_layout=True)
    for ax, name in zip(axes, validation.BUCHNER_PROBES):
        for k, (label, _, _) in enumerate(validation.PRESSURE_DATASETS[name]["references"]):
            ax.plot(*validation.pressure_reference(name, label), lw=0.7, alpha=0.7,
                    color=f"C{k + 3}", label=label)
        for k, r in enumerate(result["runs"]):
            T = np.asarray(r["t"]) * math.sqrt(g / H)
            ax.plot(T, np.asarray(r["probes"][name]) / (rho * g * H), lw=0.9, color=f"C{k}",
                    label=f"jsph, H/dx = {r['h_over_dx']}")
        ax.plot(*validation.pressure_reference(name), "o", ms=3, color="k",
                label="Buchner (2002), experiment")
        ax.set_ylabel(f"{name}: p / (rho g H)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    axes[-1].set_xlim(2.0, 7.0)
    axes[-1].set_xlabel("T = t sqrt(g/H)")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def block(result) -> str:
    lines = ["| H/dx | sensor | quantity | jsph | experiment | target | result |",
             "|---|---|---|---|---|---|---|"]
    for r in result["runs"]:
        for row in r["rows"]:
            verdict = ("reported" if row["passed"] is None else
                       "met" if row["passed"] else "missed")
            sensor, quantity = row["quantity"].split(" ", 1)
            lines.append(f"| {r['h_over_dx']} | {sensor} | {quantity} | {row['mean']:.3f} | "
                         f"{row['max']:.3f} | {row['target']} | {verdict} |")
    runs = "; ".join(f"H/dx = {r['h_over_dx']}: {r['n_moving']} particles, {r['steps']} steps, "
                     f"{r['wall_time_s']:.0f} s" + ("" if r["completed"] else f", {r['fault']}")
                     for r in result["runs"])
    return ("\n".join(lines) + f"\n\nP = p / (rho g H), T = t sqrt(g/H). {runs} "
            f"(stepping time, {result['machine']}). Written by `benchmarks/impact_pressure.py` "
            "(`docs/impact_pressure.json`, figure `docs/impact_pressure.png`).\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--h-over-dx", type=int, nargs="*", default=[40])
    ap.add_argument("--t-end", type=float, default=1.75)
    ap.add_argument("--json", default=str(ROOT / "docs" / "impact_pressure.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--render", action="store_true")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    path = Path(args.json)
    if args.render:
        result = json.loads(path.read_text())
    else:
        import os

        import jax
        old = json.loads(path.read_text()) if path.exists() else {"runs": []}
        runs = {r["h_over_dx"]: r for r in old["runs"]}
        for n in args.h_over_dx:
            runs[n] = run(n, args.t_end)
        result = dict(runs=[runs[k] for k in sorted(runs)],
                      machine=f"JAX {jax.__version__} on {jax.default_backend()}, "
                              f"{os.cpu_count()} CPUs")
        from jsph import io
        io.write_json(path, result)
    figure(result, path.with_suffix(".png"))
    from jsph.io import write_marker_block
    write_marker_block(args.doc, "impact-pressure", block(result))
    print(block(result))


if __name__ == "__main__":
    main()
