"""Gradient checks: jax.grad of short rollouts against central differences, every leaf.

Usage: python benchmarks/gradient_checks.py [--steps 1,5,20] [--json docs/gradient_checks.json]
                                            [--doc docs/validation.md] [--render]

Two scenes with a sediment layer at the bed (c = 2.65, so ``c`` acts), in both free-surface
modes (``beta`` acts only in the soft one): the tank at rest (``configs/hydrostatic.toml``)
and the dam break (``configs/dam_break.toml`` at dx = 0.016 m), the soft one at width
``SOFT_WIDTH`` = 0.05 sigma0 (below). For n = 1, 5 and 20 steps of
:func:`jsph.unroll`, the derivative of a scalar of the final state -- the dam break: the mean x
of the water; the tank at rest: the mean pressure of the water, in kPa (at rest nothing moves
sideways) -- with respect to ``c``, ``beta``, ``kappa``, ``gravity``, ``nu`` and the initial
positions (the derivative along a fixed random direction of the moving particles, taken
``POSITION_OFFSET`` dx along that direction from the start lattice: the lattice itself is a kink
of the loss, see below), by
``jax.grad`` against central differences with several steps (relative to the value; for the
positions, in units of dx: every moving particle moved by about that much along its own
random direction). Float64 with cg_tol 1e-11; and float32 (cg_tol 1e-6) for the dam
break in hard mode. A row whose finite differences are all below the noise floor of the loss
is reported as zero (both), not as a ratio. Writes the JSON and the block
``gradient-checks`` of docs/validation.md; ``tests/test_calibrate.py`` runs it (slow) and
asserts the float64 rows.

Why the soft mode is checked at width 0.05: at the default 0.01 the tank's surface particles
(``sigma*/sigma0`` about 0.75, against beta = 0.95) sit 20 widths into the sigmoid's tail and the
rows below them are interior (indicator 0 whatever beta), so beta moves the tank's mean
pressure by about 3e-9 kPa per unit (AD and FD at cg_tol 1e-13), 6e-10 of the loss: no
central difference resolves it to 1e-4 (at cg_tol 1e-11 both read -6.6e-7, the solver's
tolerance, not beta). At width 0.05 the surface particles' indicator is 0.98 and beta acts.

Why the positions are checked off the lattice: scheme ``"jsph"`` counts only compression,
``min(sigma0 - sigma*, 0)``, on the rows whose support the free surface cuts, and on the start
lattice the lowest of those rows has a full support, ``sigma* = sigma0`` to round-off: the
loss has a kink there, whose one-sided derivatives differ, and jax.grad takes one side while a
central difference averages both (the tank at rest's mean pressure: AD 225.06 against FD
221.29 after one step, at every difference step). 0.01 dx off the lattice along the random
direction the kink is passed and jax.jvp of every particle's pressure equals its central
difference to 1e-7 (relative to the largest). Every leaf is checked from that start state: on
the lattice the kink also sat inside the differences of c and kappa after 20 steps of the
dam break (misses of 1e-4-5e-4 that vanish off the lattice). Where the flow itself brings
a row to the kink within a difference step (the tank at rest's positions after 20 steps,
a kink within 1e-5 dx), the differences down to 1e-7 reach the smooth side of the V.
"""
from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEAVES = ("c", "beta", "kappa", "gravity", "nu", "positions")
SEDIMENT = ["physics.c=2.65"]
SCENES = {
    "tank at rest": ("hydrostatic.toml", SEDIMENT + ["sediment.bottom_layer=0.112"]),
    "dam break": ("dam_break.toml", SEDIMENT + ["scene.dx=0.016", "scene.tank_width=0.576", "sediment.bottom_layer=0.064",
                                                "solver.neighbor_capacity=64"]),
}
#: soft mode at width 0.05 sigma0 (docstring: at the default 0.01 beta has no resolvable
#: derivative on the tank at rest)
SOFT_WIDTH = 0.05
MODES = {"hard": [], "soft": ['solver.free_surface="soft"', f"solver.soft_width={SOFT_WIDTH}"]}
POSITION_OFFSET = 0.01  # dx: the positions' base point off the start lattice (docstring)
EPS = {"float64": (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7), "float32": (1e-1, 3e-2, 1e-2, 3e-3)}
#: float64 target of the issue, and float32's own (round-off of a 1e-6 CG and a float32 state)
TOLERANCE = {"float64": 1e-4, "float32": 5e-2}


def cases():
    """(scene, mode, dtype): float64 everywhere, float32 for the dam break in hard mode."""
    out = [(s, m, "float64") for s in SCENES for m in MODES]
    return out + [("dam break", "hard", "float32")]


def check(scene_name: str, mode: str, dtype: str, steps_list) -> list[dict]:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jsph import FLUID, SEDIMENT as SED, config, rollout, scenes
    file, overrides = SCENES[scene_name]
    tol = "1e-11" if dtype == "float64" else "1e-6"
    cfg = config.load(ROOT / "configs" / file, overrides + MODES[mode]
                      + [f'solver.dtype="{dtype}"', f"solver.cg_tol={tol}", "solver.kappa_max=1.45"])
    scene = scenes.build(cfg)
    static = scene.static.replace(side_capacity=2 * scene.static.side_capacity,
                                  image_capacity=2 * scene.static.image_capacity)
    kind = np.asarray(scene.particles.kind)
    water = jnp.asarray((kind == FLUID) | (kind == SED))
    m = static.n_moving
    direction = np.zeros(scene.particles.position.shape)  # each moving particle by ~s
    direction[:m] = np.random.default_rng(0).standard_normal((m, 2)) / np.sqrt(2.0)
    direction = jnp.asarray(direction, scene.particles.position.dtype)
    dx = scene.geometry.dx
    rows = []
    for n in steps_list:
        def loss(params, s):
            p = scene.particles.replace(position=scene.particles.position + s * direction)
            final, _, faults = rollout.unroll(static, p, params, n)
            if scene_name == "dam break":
                value = jnp.sum(jnp.where(water, final.position[:, 0], 0.0)) / jnp.sum(water)
            else:
                value = jnp.sum(jnp.where(water, final.pressure, 0.0)) / jnp.sum(water) / 1e3
            return value, jnp.bitwise_or.reduce(faults)

        f = jax.jit(loss)
        g = jax.jit(jax.grad(lambda p, s: loss(p, s)[0], argnums=(0, 1)))
        zero = jnp.zeros((), scene.particles.position.dtype)
        s0 = zero + POSITION_OFFSET * dx  # every check starts off the lattice (docstring)
        value, fault = f(scene.params, s0)
        grads, grad_s = g(scene.params, s0)
        start_fault = int(fault)
        for leaf in LEAVES:
            fault = start_fault
            ad = float(grad_s) if leaf == "positions" else float(getattr(grads, leaf))
            base = dx if leaf == "positions" else float(getattr(scene.params, leaf))
            fds = {}
            for eps in EPS[dtype]:
                h = eps * base
                if leaf == "positions":
                    hi, f1 = f(scene.params, s0 + h)
                    lo, f2 = f(scene.params, s0 - h)
                else:
                    hi, f1 = f(scene.params.replace(**{leaf: base + h}), s0)
                    lo, f2 = f(scene.params.replace(**{leaf: base - h}), s0)
                fault |= int(f1) | int(f2)
                fds[eps] = (float(hi) - float(lo)) / (2 * h)
            # the loss's noise (round-off, or the CG tolerance where larger), carried into a
            # difference quotient at the largest step: below it a derivative is not resolved
            rel_noise = max(float(np.finfo(np.dtype(dtype)).eps), float(tol))
            floor = 10 * rel_noise * max(abs(float(value)), 1e-30) / (max(EPS[dtype]) * base)
            if all(abs(v) <= floor for v in fds.values()) and abs(ad) <= floor:
                rel, best = 0.0, None
                status = "zero (both)"
            else:
                errors = {e: abs(ad - v) / max(abs(v), 1e-300) for e, v in fds.items()}
                best = min(errors, key=errors.get)
                rel = errors[best]
                status = "ok" if rel <= TOLERANCE[dtype] else "miss"
            rows.append(dict(scene=scene_name, mode=mode, dtype=dtype, steps=n, leaf=leaf,
                             ad=ad, fd={f"{e:g}": v for e, v in fds.items()},
                             best_eps=best, rel_error=rel, status=status, fault=fault))
        print(scene_name, mode, dtype, n, [(r["leaf"], f"{r['rel_error']:.1e}", r["status"])
                                          for r in rows if r["steps"] == n], flush=True)
    return rows


def measure(steps_list) -> dict:
    import jax
    jax.config.update("jax_enable_x64", True)
    rows = []
    for scene_name, mode, dtype in cases():
        rows += check(scene_name, mode, dtype, steps_list)
    from jsph.io import revision
    return dict(steps=list(steps_list), eps={k: list(v) for k, v in EPS.items()},
                tolerance=TOLERANCE, soft_width=SOFT_WIDTH, rows=rows, jax=jax.__version__,
                revision=revision(ROOT))


def block(result: dict) -> str:
    steps = result["steps"]
    head = "| scene, mode, dtype | leaf | " + " | ".join(f"{n} step{'s' * (n > 1)}" for n in steps)
    lines = ["", head + " |", "|---|---|" + "---|" * len(steps)]
    keys = []
    for r in result["rows"]:
        key = (r["scene"], r["mode"], r["dtype"], r["leaf"])
        if key not in keys:
            keys.append(key)
    for key in keys:
        cells = []
        for n in steps:
            r = next(r for r in result["rows"] if (r["scene"], r["mode"], r["dtype"], r["leaf"])
                     == key and r["steps"] == n)
            text = "0 (both)" if r["status"] == "zero (both)" else f"{r['rel_error']:.0e}"
            if r["status"] == "miss":
                text += " (miss)"
            if r["fault"]:
                text += " (fault)"
            cells.append(text)
        lines.append(f"| {key[0]}, {key[1]}, {key[2]} | `{key[3]}` | " + " | ".join(cells) + " |")
    eps = "; ".join(f"{k}: {', '.join(f'{e:g}' for e in v)}" for k, v in result["eps"].items())
    tol = ", ".join(f"{k} {v:g}" for k, v in result["tolerance"].items())
    lines += ["", f"Smallest |AD - FD| / |FD| over central-difference steps ({eps}; relative to "
                  f"the value, for the positions in dx), after n steps of `jsph.unroll` from the "
                  f"start state, with a c = 2.65 sediment layer at the bed; the soft mode at width "
                  f"{result.get('soft_width', 0.01):g} sigma0 (docstring). Dam break (dx = 0.016 m): "
                  f"the mean x of the water; tank at rest: its mean pressure. `positions`: every "
                  f"moving particle moved by the step along its own fixed random direction, "
                  f"from {POSITION_OFFSET:g} dx off the start lattice (the lattice is a kink of the "
                  f"compression-only density error: docstring). "
                  f"\"0 (both)\": AD and every "
                  f"FD below the loss's noise (round-off or CG tolerance). Tolerances: {tol}. "
                  + (f"Measured at commit {result['revision']}. " if result.get("revision") else "")
                  + "Written by `benchmarks/gradient_checks.py` (`docs/gradient_checks.json`).", ""]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", default="1,5,20")
    ap.add_argument("--json", default=str(ROOT / "docs" / "gradient_checks.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--render", action="store_true")
    args = ap.parse_args(argv)
    from jsph.io import refresh_block
    print(refresh_block(args.json, args.doc, "gradient-checks", block,
                        None if args.render else lambda: measure([int(x) for x in args.steps.split(",")])))


if __name__ == "__main__":
    main()
