"""Where the exact gradient of a rollout holds: jax.grad against central differences as the
horizon grows, float64.

Usage: python benchmarks/gradient_horizon.py [--horizons 0.005,0.02,0.05,0.1,0.2,0.3]
                                             [--eps 1e-2,1e-3,1e-4] [--json docs/gradient_horizon.json]
                                             [--doc docs/validation.md] [--render]

The sediment dam break (configs/dam_break_sediment.toml) at dx = 0.016 m with
solver.kappa_max = 1.4 (so kappa can move), in float64. For each horizon t (s) and each
leaf (c, kappa, gravity), the derivative of three observables at t -- the mean x of the
water (fluid and sediment, an integral quantity), the water front and the sediment
centroid x -- by ``jax.grad`` through :func:`jsph.calibrate.unroll_to` (one compile: t is a
traced argument) against central differences with relative steps ``--eps`` (the V-shaped
error: truncation at large eps, round-off at small). Reported: AD, the FD at each eps, and
the smallest relative difference |AD - FD| / |FD| over the eps. Writes the JSON and the block
``gradient-horizon`` of docs/validation.md.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEAVES = ("c", "kappa", "gravity")
OBSERVABLES = ("mean_x", "front", "sediment_centroid_x")
OVERRIDES = ["scene.dx=0.016", "scene.tank_width=0.576", "solver.neighbor_capacity=64", "solver.kappa_max=1.4",
             'solver.dtype="float64"', "solver.cg_tol=1e-10"]


def measure(horizons, eps_list) -> dict:
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from jsph import FLUID, SEDIMENT, calibrate, config, rollout, scenes
    cfg = config.load(ROOT / "configs" / "dam_break_sediment.toml",
                      OVERRIDES + [f"time.t_end={max(horizons)!r}"])
    scene = scenes.build(cfg)
    _, traj = rollout.simulate(scene, progress=False)  # sizes the lists and the horizon
    static = traj.static.replace(side_capacity=2 * traj.static.side_capacity,
                                 image_capacity=2 * traj.static.image_capacity)
    max_steps = int(traj.steps * 1.3) + 8
    kind = np.asarray(scene.particles.kind)
    water = jnp.asarray((kind == FLUID) | (kind == SEDIMENT))

    def observables(params, t):
        final, records, faults = calibrate.unroll_to(static, scene.particles, params, t, max_steps)
        at = jnp.reshape(t, (1,))
        values = jnp.stack([
            jnp.sum(jnp.where(water, final.position[:, 0], 0.0)) / jnp.sum(water),
            calibrate.observe(records, "front", at)[0],
            calibrate.observe(records, "sediment_centroid_x", at)[0]])
        return values, jnp.bitwise_or.reduce(faults)

    forward = jax.jit(observables)
    jac = jax.jit(jax.jacrev(lambda p, t: observables(p, t)[0]))
    start = time.perf_counter()
    forward(scene.params, jnp.float64(horizons[0]))[0].block_until_ready()
    jac(scene.params, jnp.float64(horizons[0]))
    compile_s = time.perf_counter() - start
    rows = []
    for t in horizons:
        tt = jnp.float64(t)
        values, fault = forward(scene.params, tt)
        ad = jac(scene.params, tt)
        for leaf in LEAVES:
            base = float(getattr(scene.params, leaf))
            fds = {}
            for eps in eps_list:
                h = eps * base
                hi, f_hi = forward(scene.params.replace(**{leaf: base + h}), tt)
                lo, f_lo = forward(scene.params.replace(**{leaf: base - h}), tt)
                fault = int(fault) | int(f_hi) | int(f_lo)
                fds[eps] = (np.asarray(hi) - np.asarray(lo)) / (2 * h)
            for k, name in enumerate(OBSERVABLES):
                a = float(np.asarray(getattr(ad, leaf))[k])
                errors = {eps: abs(a - fd[k]) / max(abs(fd[k]), 1e-300) for eps, fd in fds.items()}
                best = min(errors, key=errors.get)
                rows.append(dict(t=t, leaf=leaf, observable=name, ad=a,
                                 fd={f"{e:g}": float(fd[k]) for e, fd in fds.items()},
                                 rel_error={f"{e:g}": float(v) for e, v in errors.items()},
                                 best_eps=best, best_rel_error=float(errors[best])))
        rows_t = [r for r in rows if r["t"] == t]
        for r in rows_t:
            r["fault"] = int(fault)
        print(f"t = {t:g} s: " + ", ".join(f"{r['leaf']}/{r['observable']} {r['best_rel_error']:.1e}"
                                          for r in rows_t), flush=True)
    from jsph.io import revision
    return dict(horizons=list(horizons), eps=list(eps_list), overrides=OVERRIDES,
                max_steps=max_steps, compile_s=compile_s, rows=rows, jax=jax.__version__,
                revision=revision(ROOT))


def block(result: dict) -> str:
    horizons = result["horizons"]
    lines = ["", "| leaf | observable | " + " | ".join(f"t = {t:g} s" for t in horizons) + " |",
             "|---|---|" + "---|" * len(horizons)]
    for leaf in LEAVES:
        for name in OBSERVABLES:
            cells = []
            for t in horizons:
                r = next(r for r in result["rows"] if r["t"] == t and r["leaf"] == leaf
                         and r["observable"] == name)
                cells.append(f"{r['best_rel_error']:.0e}" + ("" if r["fault"] == 0 else " (fault)"))
            lines.append(f"| `{leaf}` | {name} | " + " | ".join(cells) + " |")
    eps = ", ".join(f"{e:g}" for e in result["eps"])
    lines += ["", f"Smallest relative difference |AD - FD| / |FD| over central-difference steps "
                  f"of {eps} x the value, float64 (cg_tol 1e-10), the sediment dam break at "
                  f"dx = 0.016 m; mean_x: mean x of the water at t, front: the water front, "
                  f"sediment_centroid_x: the sediment's mean x. One rollout of "
                  f"{result['max_steps']} steps, frozen at t (`calibrate.unroll_to`)"
                  + (f", commit {result['revision']}" if result.get("revision") else "")
                  + ". Written by `benchmarks/gradient_horizon.py` (`docs/gradient_horizon.json`, "
                  "with every FD value).", ""]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--horizons", default="0.005,0.02,0.05,0.1,0.2,0.3")
    ap.add_argument("--eps", default="1e-2,1e-3,1e-4")
    ap.add_argument("--json", default=str(ROOT / "docs" / "gradient_horizon.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--render", action="store_true")
    args = ap.parse_args(argv)
    from jsph.io import refresh_block
    horizons = [float(x) for x in args.horizons.split(",")]
    eps = [float(x) for x in args.eps.split(",")]
    print(refresh_block(args.json, args.doc, "gradient-horizon", block,
                        None if args.render else lambda: measure(horizons, eps)))


if __name__ == "__main__":
    main()
