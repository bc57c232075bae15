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
import contextlib
import platform
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

CLEAN = ["solver.artificial_viscosity=0.0", "solver.shifting=0.0", "physics.nu=0.0"]

#: name -> (--set overrides on top of the ladder's rung, what it takes out, patch): ``patch``
#: names a part of the wall model that this benchmark replaces for the run (:func:`patched`;
#: these are comparisons, not options of the solver)
VARIANTS = {
    "default": ([], "the default scheme", None),
    "no artificial viscosity": (["solver.artificial_viscosity=0.0"],
                                "the Monaghan artificial viscosity between approaching pairs", None),
    "no shifting": (["solver.shifting=0.0"], "particle shifting (Fickian, Lind et al. 2012)", None),
    "inviscid": (["physics.nu=0.0"], "the laminar viscosity, water and walls (nu = 0)", None),
    "no AV, no shifting, inviscid": (CLEAN, "all three: every dissipation of the scheme", None),
    "Courant 0.05": (["time.courant=0.05"], "half the time step (time-discretisation error)", None),
    "kappa 1.5": (["physics.kappa=1.5"], "a wider kernel (h = 1.5 dx): smoothing at the toe", None),
    "beta 0.9": (["physics.beta=0.9"], "fewer free-surface particles (threshold 0.9)", None),
    "divergence-free source": (["solver.source=divergence_free"],
                               "the density relaxation of the mixed PPE source", None),
    "bed without the jump": ([], "the hydrostatic jump of the bed mirror (P_w = P_a)", "jump"),
    "no wall guard": ([], "the kinematic guard at the wall planes", "guard"),
}

#: variants run at every dx; the others at the coarsest dx asked for only (each is one
#: factor; the two that are run everywhere bound what the factors can do together)
EVERY_DX = ("default", "no AV, no shifting, inviscid")


@contextlib.contextmanager
def patched(part):
    """The wall model with one part replaced (``"jump"``: the bed and lid mirror carries the
    particle's own pressure, ``P_w = P_a``; ``"guard"``: no kinematic guard), or as it is."""
    from jsph.physics import walls
    saved = walls.bed_lid_jump, walls.guard
    if part == "jump":
        walls.bed_lid_jump = lambda pairs, density, *args: jnp.zeros(pairs.r.shape, density.dtype)
    elif part == "guard":
        walls.guard = lambda position, velocity, tank, dx: velocity
    try:
        yield
    finally:
        walls.bed_lid_jump, walls.guard = saved


def dissipated(series, a, T=2.5, gravity=9.81):
    """Energy lost by dimensionless time T, as a fraction of the potential energy released by
    then: ``(E_0 - E(T)) / (PE_0 - PE(T))`` (0 for an energy-conserving flow)."""
    t = np.asarray(series["time"])
    kinetic, potential = np.asarray(series["kinetic_energy"]), np.asarray(series["potential_energy"])
    i = min(int(np.searchsorted(t * np.sqrt(2.0 * gravity / a), T)), t.size - 1)
    energy = kinetic + potential
    return float((energy[0] - energy[i]) / (potential[0] - potential[i]))


def measure(dxs, t_end: float) -> dict:
    from jsph import config, rollout, scenes, validation
    from resolution_ladder import GEOMETRY, overrides
    runs = []
    for dx in dxs:
        names = list(VARIANTS) if dx == max(dxs) else list(EVERY_DX)
        for name in names:
            extra, _, part = VARIANTS[name]
            cfg = config.load(ROOT / "configs" / "dam_break.toml", overrides(dx, t_end) + extra)
            with patched(part):
                scene = scenes.build(cfg)
                _, traj = rollout.simulate(scene, progress=False, raise_on_fault=False)
            s, a = traj.series, scene.geometry.column_width
            speed = validation.front_speed_error(s["time"], s["front"], a)
            aligned = validation.aligned_front_error(s["time"], s["front"], a)
            runs.append(dict(dx=dx, variant=name, overrides=extra, patch=part,
                             status=traj.fault_message or "completed",
                             steps=traj.steps, speed=speed["simulated"],
                             speed_experiment=speed["experiment"], speed_error=speed["error"],
                             aligned_mean=aligned["mean"], aligned_max=aligned["max"],
                             dissipated=dissipated(s, a)))
            print(f"dx={dx:g} {name:32s} speed {speed['simulated']:.3f} ({100 * speed['error']:+.1f} %) "
                  f"aligned {100 * aligned['mean']:.1f} % dissipated {100 * runs[-1]['dissipated']:.1f} %",
                  flush=True)
    import jax
    return dict(t_end=t_end, geometry=GEOMETRY, runs=runs,
                machine=f"JAX {jax.__version__}, {platform.machine()}")


def block(data: dict) -> str:
    lines = ["| dx (m) | variant | takes out | front speed dZ/dT | vs Table 2 | "
             "change vs default | aligned mean | energy dissipated by T = 2.5 |",
             "|---|---|---|---|---|---|---|---|"]
    for dx in sorted({r["dx"] for r in data["runs"]}, reverse=True):
        rows = [r for r in data["runs"] if r["dx"] == dx]
        base = next(r for r in rows if r["variant"] == "default")
        for r in rows:
            change = "-" if r is base else f"{100 * (r['speed'] / base['speed'] - 1):+.1f} %"
            status = "" if r["status"] == "completed" else f" ({r['status']})"
            lines.append(f"| {dx:g} | {r['variant']}{status} | {VARIANTS[r['variant']][1]} | "
                         f"{r['speed']:.3f} | {100 * r['speed_error']:+.1f} % | {change} | "
                         f"{100 * r['aligned_mean']:.1f} % | {100 * r['dissipated']:.1f} % |")
    exp = data["runs"][0]["speed_experiment"]
    return ("\n".join(lines) + f"\n\nTable 2's speed: {exp:.3f} (the same straight fit over Z in "
            f"[1.5, 3.5]). Energy dissipated: the energy lost by T = 2.5, before the front meets "
            "the wall, as a share of the potential energy released by then. The ladder's "
            f"geometry to t = {data['t_end']:g} s, float32 "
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
