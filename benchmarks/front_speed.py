"""Why the simulated dam-break front is slower than Martin & Moyce's: the front speed with each
dissipation or drag of the scheme taken out, one at a time.

Usage:  python benchmarks/front_speed.py [--dx 0.008 0.004] [--t-end 0.25] [--render]

The resolution ladder (benchmarks/resolution_ladder.py) finds the front speed dZ/dT over Z in
[1.5, 3.5] below Table 2's at every dx (docs/validation.md, the ladder block).
A 2D inviscid model usually runs ahead of these experiments, so a slow front points to
dissipation or drag at the toe. Each variant (:data:`VARIANTS`) runs the ladder's geometry
(``resolution_ladder.GEOMETRY``) to ``--t-end`` (0.25 s: the front reaches the far wall at
T ~ 2.6) and reports its front speed and the aligned front error (the same measures as the
ladder, :func:`jsph.validation.front_speed_error` and :func:`aligned_front_error`).
Writes ``docs/front_speed.json`` and the block ``front-speed`` of docs/validation.md;
``--render`` rewrites the block from the JSON.
"""
from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

#: name -> (--set overrides on top of the ladder's rung, what it takes out)
VARIANTS = {
    "default": ([], "the default scheme"),
    "no artificial viscosity": (["solver.artificial_viscosity=0.0"],
                                "the Monaghan artificial viscosity between approaching pairs"),
    "no shifting": (["solver.shifting=0.0"], "particle shifting (Fickian, Lind et al. 2012)"),
    "inviscid": (["physics.nu=0.0"], "the laminar viscosity, water and walls (nu = 0)"),
    "no AV, no shifting, inviscid": (["solver.artificial_viscosity=0.0", "solver.shifting=0.0",
                                      "physics.nu=0.0"], "all three"),
    "Courant 0.05": (["time.courant=0.05"], "half the time step (time-discretisation error)"),
    "kappa 1.5": (["physics.kappa=1.5"], "a wider kernel (h = 1.5 dx): smoothing at the toe"),
    "beta 0.9": (["physics.beta=0.9"], "a thinner P = 0 layer (free-surface threshold 0.9)"),
}


def measure(dxs, t_end: float) -> dict:
    from jsph import config, rollout, scenes, validation
    from resolution_ladder import GEOMETRY, overrides
    runs = []
    for dx in dxs:
        for name, (extra, _) in VARIANTS.items():
            cfg = config.load(ROOT / "configs" / "dam_break.toml", overrides(dx, t_end) + extra)
            scene = scenes.build(cfg)
            _, traj = rollout.simulate(scene, progress=False, raise_on_fault=False)
            s, a = traj.series, scene.geometry.column_width
            speed = validation.front_speed_error(s["time"], s["front"], a)
            aligned = validation.aligned_front_error(s["time"], s["front"], a)
            runs.append(dict(dx=dx, variant=name, overrides=extra, status=traj.fault_message or "completed",
                             steps=traj.steps, speed=speed["simulated"],
                             speed_experiment=speed["experiment"], speed_error=speed["error"],
                             aligned_mean=aligned["mean"], aligned_max=aligned["max"]))
            print(f"dx={dx:g} {name:32s} speed {speed['simulated']:.3f} ({100 * speed['error']:+.1f} %) "
                  f"aligned {100 * aligned['mean']:.1f} %", flush=True)
    import jax
    return dict(t_end=t_end, geometry=GEOMETRY, runs=runs,
                machine=f"JAX {jax.__version__}, {platform.machine()}")


def block(data: dict) -> str:
    lines = ["| dx (m) | variant | takes out | front speed dZ/dT | vs Table 2 | "
             "change vs default | aligned mean |", "|---|---|---|---|---|---|---|"]
    for dx in sorted({r["dx"] for r in data["runs"]}, reverse=True):
        rows = [r for r in data["runs"] if r["dx"] == dx]
        base = next(r for r in rows if r["variant"] == "default")
        for r in rows:
            change = "-" if r is base else f"{100 * (r['speed'] / base['speed'] - 1):+.1f} %"
            status = "" if r["status"] == "completed" else f" ({r['status']})"
            lines.append(f"| {dx:g} | {r['variant']}{status} | {VARIANTS[r['variant']][1]} | "
                         f"{r['speed']:.3f} | {100 * r['speed_error']:+.1f} % | {change} | "
                         f"{100 * r['aligned_mean']:.1f} % |")
    exp = data["runs"][0]["speed_experiment"]
    return ("\n".join(lines) + f"\n\nTable 2's speed: {exp:.3f} (the same straight fit over Z in "
            f"[1.5, 3.5]). The ladder's geometry to t = {data['t_end']:g} s, float32 "
            f"({data['machine']}). Written by `benchmarks/front_speed.py` "
            "(`docs/front_speed.json`).\n")


def main(argv=None):
    from jsph.io import refresh_block
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, nargs="+", default=[0.008, 0.004])
    ap.add_argument("--t-end", type=float, default=0.25)
    ap.add_argument("--render", action="store_true", help="rewrite the block from the JSON")
    args = ap.parse_args(argv)
    text = refresh_block(ROOT / "docs" / "front_speed.json", ROOT / "docs" / "validation.md",
                         "front-speed", block,
                         None if args.render else (lambda: measure(args.dx, args.t_end)))
    print(text)


if __name__ == "__main__":
    main()
