"""Validation studies other than the dam-break ladder and the sediment sweep: the tables of
docs/validation.md and the accuracy summary of README.md.

Usage:  python benchmarks/validation_report.py [--only PART[,PART ...]] [--dx DX ...]
                                               [--doc docs/validation.md] [--readme README.md]
                                               [--json docs/validation_report.json]

Parts (default: all, a few minutes on 2 CPU cores):

* ``hydrostatic`` -- the tank at rest, ``configs/hydrostatic.toml`` (2 s), against the exact
  hydrostatic state (:func:`jsph.validation.hydrostatic_report`: pressure L2 and bottom-row
  error, max |u|/sqrt(gH) after the settle time, max displacement / dx, interior
  particles below the free-surface threshold), plus the closest approach to a wall plane, the volume drift and the
  energy;
* ``tank-convergence`` -- the tank at rest at dx = H/18, H/36, H/72 to 1 s: the pressure L2
  against the physical surface (half a spacing above the top row) and against the P = 0 row
  the PPE imposes, the bed row's error, the order of convergence;
* ``stratified`` -- the same for the two-phase tank, ``configs/stratified.toml`` (with the
  interface spread);
* ``first-step`` -- the pressure of the dam break's first step against the potential-flow
  solution of the released column (:func:`jsph.validation.dam_break_initial_pressure`) at
  each ``--dx`` (default 0.016 0.008 0.004), and the mean horizontal acceleration of the
  upper half of the face against its exact value;
* ``seed`` -- scheme ``"seed"`` (``configs/dam_break_seed.toml``): when and how it stops;
* ``gradients`` -- which ``Params`` leaves carry a gradient: d(mean x of the water after
  10 steps)/d(leaf) through :func:`jsph.unroll` in float64 at dx = 0.016 m, in the hard and
  the soft free-surface mode, without and with a sediment layer (run in a subprocess,
  which enables 64-bit JAX).

Each part replaces its block ``<!-- NAME:start -->`` ... ``<!-- NAME:end -->`` in
docs/validation.md (NAME = the part) and its entry in ``docs/validation_report.json``
(other entries are kept, so parts can be run separately); the README's
``<!-- report-summary:start -->`` block is rebuilt from the whole JSON. ``--render`` rewrites
every block from the JSON without running anything.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("hydrostatic", "tank-convergence", "stratified", "first-step", "seed", "gradients")
#: the tank at rest's resolutions (cells over the depth) and end time of ``tank-convergence``
TANK_DEPTHS = (18, 36, 72)
TANK_CONVERGENCE_T_END = 1.0
#: the PPE tolerance of ``tank-convergence``: a study of the discretisation error needs the
#: solve's own error well below it, and the tank's error (about 1e-4 of the pressure) is the
#: size of the default's cg_tol (1e-4), so the study asks 1e-6, as the default did before
TANK_CONVERGENCE_CG_TOL = 1e-6
#: targets of the extra tank rows (tests/test_validation.py): no particle closer than 0.5 dx
#: to a wall plane, volume within 1 %, energy never above E0 (1 + 1e-3)
WALL_GAP_TARGET = 0.5
VOLUME_TARGET = 0.01
ENERGY_TARGET = 1e-3
GRADIENT_STEPS = 10
GRADIENT_MODES = {
    "hard": [],
    "hard, sediment": ["sediment.bottom_layer=0.064", "physics.c=2.65"],
    "soft": ['solver.free_surface="soft"'],
    "soft, sediment": ['solver.free_surface="soft"', "sediment.bottom_layer=0.064",
                       "physics.c=2.65"],
}


def _scene(name, overrides=(), dx=None):
    """The scene of configs/NAME with ``overrides``, at spacing ``dx`` if given
    (:func:`jsph.config.at_spacing`)."""
    from jsph import config, scenes
    cfg = config.load(ROOT / "configs" / name, list(overrides))
    return scenes.build(cfg if dx is None else config.at_spacing(cfg, dx))


def _simulate(scene, t_end=None):
    from jsph import rollout
    start = time.perf_counter()
    final, traj = rollout.simulate(scene, t_end=t_end, progress=False, raise_on_fault=False)
    return final, traj, time.perf_counter() - start


def tank_convergence(depths=TANK_DEPTHS, t_end=TANK_CONVERGENCE_T_END, overrides=()) -> dict:
    """The tank at rest at dx = H/n for each n of ``depths`` to ``t_end`` (with the config
    ``overrides``): the pressure L2 against the physical surface, the bed row's error and
    the bulk pressure slope, the PPE solved to :data:`TANK_CONVERGENCE_CG_TOL` (an override
    of ``solver.cg_tol`` wins)."""
    from jsph import run as run_mod
    runs = []
    for n in depths:
        scene = _scene("hydrostatic.toml", [f"time.t_end={t_end!r}",
                                            f"solver.cg_tol={TANK_CONVERGENCE_CG_TOL!r}",
                                            *overrides], dx=1.0 / n)
        final, traj, seconds = _simulate(scene)
        rows = {r["quantity"]: r["mean"] for r in
                run_mod.validation_rows(scene, traj.stacked_frames(), traj.series)}
        m, dx = scene.static.n_moving, scene.geometry.dx
        y = np.asarray(final.position)[:m, 1]
        y0 = np.asarray(scene.particles.position)[:m, 1]
        bulk = (y0 > 3 * dx) & (y0 < scene.geometry.column_height - 3 * dx)  # 3 rows off both ends
        rho_g = float(scene.particles.rest_density[0]) * float(scene.params.gravity)
        slope = -float(np.polyfit(y[bulk], np.asarray(final.pressure)[:m][bulk], 1)[0]) / rho_g
        runs.append(dict(cells=n, dx=dx, n_moving=m,
                         t_end=float(final.time), fault=traj.fault_message or None,
                         l2=rows["pressure L2 rel. error"],
                         bed=rows["bottom-row pressure rel. error"], slope=slope,
                         wall_time_s=seconds))
    return dict(config="configs/hydrostatic.toml", cg_tol=float(scene.static.cg_tol), runs=runs)


def tank(name: str) -> dict:
    """A tank at rest against the exact hydrostatic state, plus wall gap, volume, energy."""
    from jsph import run as run_mod
    scene = _scene(name)
    final, traj, seconds = _simulate(scene)
    frames, s = traj.stacked_frames(), traj.series
    rows = [dict(quantity=r["quantity"], value=r["mean"], target=r["target"], passed=r["passed"])
            for r in run_mod.validation_rows(scene, frames, s)]
    m, dx, width = scene.static.n_moving, scene.geometry.dx, scene.geometry.tank_width
    pos = frames["position"][:, :m]
    gap = float(np.minimum(np.minimum(pos[..., 0], width - pos[..., 0]), pos[..., 1]).min()) / dx
    volume = float(np.max(np.abs(s["volume"] / s["volume"][0] - 1.0)))
    energy = s["kinetic_energy"] + s["potential_energy"]
    e_max = float(energy.max() / energy[0])
    rows += [dict(quantity="closest approach to a wall plane / dx", value=gap,
                  target=f">= {WALL_GAP_TARGET:g}", passed=gap >= WALL_GAP_TARGET),
             dict(quantity="volume drift (max)", value=volume, target=f"< {VOLUME_TARGET:g}",
                  passed=volume < VOLUME_TARGET),
             dict(quantity="E_max / E0 - 1", value=e_max - 1.0, target=f"<= {ENERGY_TARGET:g}",
                  passed=e_max - 1.0 <= ENERGY_TARGET)]
    return dict(config=f"configs/{name}", t_end=float(final.time), steps=traj.steps,
                completed=bool(traj.completed), fault=traj.fault_message or None, dx=dx,
                n_moving=m, wall_time_s=seconds, dtype=scene.static.dtype, rows=rows)


def first_step(dx: float) -> dict:
    """The dam break after its first step (dt = 1 ms) against the t = 0+ potential flow (as
    ``_first_step`` in tests/test_validation.py)."""
    from jsph import validation
    scene = _scene("dam_break.toml", dx=dx)
    final, traj, seconds = _simulate(scene, t_end=1e-3)
    m = scene.static.n_moving
    x, y = np.asarray(scene.particles.position[:m], float).T
    # the column's physical face and top, half a spacing outside its outer particles
    width, height = x.max() + 0.5 * dx, y.max() + 0.5 * dx
    exact = validation.dam_break_initial_pressure(x, y, width, height)
    p = np.asarray(final.pressure[:m], float)
    upper_face = (x > x.max() - 0.1 * dx) & (y > 0.5 * height)
    accel = np.asarray(final.velocity[:m, 0], float)[upper_face] / float(final.time) / 9.81
    accel_exact = validation.dam_break_face_acceleration(y[upper_face], width, height) / 9.81
    return dict(dx=dx, n_moving=m, steps=traj.steps, fault=traj.fault_message or None,
                l2=float(np.linalg.norm(p - exact) / np.linalg.norm(exact)),
                face_accel_g=float(accel.mean()), face_accel_exact_g=float(accel_exact.mean()),
                wall_time_s=seconds)


def seed_scheme() -> dict:
    scene = _scene("dam_break_seed.toml")
    final, traj, seconds = _simulate(scene)
    return dict(config="configs/dam_break_seed.toml", t_requested=scene.config.time.t_end,
                t_reached=float(final.time), steps=traj.steps, completed=bool(traj.completed),
                fault=traj.fault_message or None, dx=scene.geometry.dx, wall_time_s=seconds)


def gradients_worker() -> dict:
    """d(mean x of the water after GRADIENT_STEPS steps)/d(each Params leaf), float64."""
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import jsph
    from jsph import rollout

    out = {}
    for mode, extra in GRADIENT_MODES.items():
        scene = _scene("dam_break.toml", ["scene.dx=0.016", "scene.tank_width=0.576", 'solver.dtype="float64"',
                                          "solver.neighbor_capacity=64", *extra])
        water = np.asarray(scene.particles.kind) != jsph.WALL

        def loss(params, scene=scene, water=water):
            final, _, faults = jsph.unroll(scene.static, scene.particles, params, GRADIENT_STEPS)
            return jnp.mean(final.position[water, 0]), faults

        (_, faults), grads = jax.jit(jax.value_and_grad(loss, has_aux=True))(scene.params)
        word = int(np.bitwise_or.reduce(np.asarray(faults)))
        out[mode] = dict(overrides=extra, fault=word, fault_message=rollout.describe_fault(word),
                         grads={k: float(v) for k, v in vars(grads).items()})
    return dict(dx=0.016, steps=GRADIENT_STEPS, dtype="float64", modes=out)


def gradients() -> dict:
    proc = subprocess.run([sys.executable, __file__, "--gradients-worker"], capture_output=True,
                          text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"gradient worker failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --- Markdown -------------------------------------------------------------------------------
def _cell(text: str) -> str:
    """Text for a Markdown table cell (``|`` escaped)."""
    return text.replace("|", "\\|")


def _value(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    return f"{v:.3g}" if 1e-3 <= abs(v) < 1e4 or v == 0 else f"{v:.2e}"


def tank_md(r: dict) -> str:
    lines = ["| quantity | measured | target | status |", "|---|---|---|---|"]
    lines += [f"| {_cell(row['quantity'])} | {_value(row['value'])} | {row['target']} | "
              f"{'met' if row['passed'] else '**not met**'} |" for row in r["rows"]]
    ran = "completed" if r["completed"] else f"stopped: {r['fault']}"
    return ("\n".join(lines) + f"\n\n`{r['config']}`: {r['n_moving']} moving particles, "
            f"dx = {r['dx']:.4g} m, {r['steps']} steps to t = {r['t_end']:.3g} s ({ran}, "
            f"{r['dtype']}, {r['wall_time_s']:.0f} s wall). Written by "
            "`benchmarks/validation_report.py`.\n")


def _order(coarse: float, fine: float, coarse_dx: float, fine_dx: float) -> str:
    return f"{math.log(coarse / fine) / math.log(coarse_dx / fine_dx):.2f}"


def _tolerance(r: dict) -> str:
    """The study's CG tolerance, and why it is not the config's, for its block."""
    from jsph.io import cg_tol_note
    return cg_tol_note([r["cg_tol"]] if "cg_tol" in r else [], r["config"], ROOT,
                       because="about the size of the error measured, so the study solves "
                               "below it")


def tank_convergence_md(r: dict) -> str:
    lines = ["| H/dx | moving particles | L2 vs the physical surface | order | bed row | "
             "bulk slope / (rho g) | status |",
             "|---|---|---|---|---|---|---|"]
    prev = None
    for row in r["runs"]:
        order = "-" if prev is None else _order(prev["l2"], row["l2"], prev["dx"], row["dx"])
        status = "completed" if row["fault"] is None else row["fault"]
        lines.append(f"| {row['cells']} | {row['n_moving']} | {100 * row['l2']:.3f} % | {order} | "
                     f"{100 * row['bed']:.3f} % | {row['slope']:.4f} | {status} |")
        prev = row
    return ("\n".join(lines) + f"\n\n`{r['config']}` at each dx to "
            f"t = {r['runs'][0]['t_end']:.3g} s, float32" + _tolerance(r)
            + "; the errors of the last frame. Bulk slope: "
            "a straight fit of the pressure against y, three rows off the bed and the surface. "
            "Written by "
            "`benchmarks/validation_report.py`.\n")


def first_step_md(r: dict) -> str:
    lines = ["| dx (m) | moving particles | L2 error of P | order | upper face a_x / g | exact |",
             "|---|---|---|---|---|---|"]
    prev = None
    for row in sorted(r["runs"], key=lambda row: -row["dx"]):
        order = "-" if prev is None else _order(prev["l2"], row["l2"], prev["dx"], row["dx"])
        lines.append(f"| {row['dx']:g} | {row['n_moving']} | {100 * row['l2']:.2f} % | {order} | "
                     f"{row['face_accel_g']:+.3f} | {row['face_accel_exact_g']:+.3f} |")
        prev = row
    return ("\n".join(lines) + "\n\nOne step (dt = `time.dt_max`) of `configs/dam_break.toml`; "
            "the L2 error is over all water particles, against the potential flow of the "
            "physical column (its face and top half a spacing outside the face column and the "
            "top row); the exact acceleration is the face's. Written by "
            "`benchmarks/validation_report.py`.\n")


def seed_md(r: dict) -> str:
    outcome = (f"completes {r['t_reached']:.3g} s" if r["completed"] else
               f"stops at t = {r['t_reached']:.4g} s after {r['steps']} steps: {r['fault']}")
    return (f"`{r['config']}` (dx = {r['dx']:g} m, asked for {r['t_requested']:g} s) {outcome}. "
            "Written by `benchmarks/validation_report.py`.\n")


def gradients_md(r: dict) -> str:
    modes = list(r["modes"])
    leaves = list(r["modes"][modes[0]]["grads"])
    lines = ["| leaf | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes)]
    for leaf in leaves:
        values = [r["modes"][m]["grads"][leaf] for m in modes]
        cells = ["0" if v == 0.0 else f"{v:.2e}" for v in values]
        lines.append(f"| `{leaf}` | " + " | ".join(cells) + " |")
    nonzero = {m: {k for k, v in r["modes"][m]["grads"].items() if v != 0.0} for m in modes}
    always = [k for k in leaves if all(k in nonzero[m] for m in modes)]
    never = [k for k in leaves if not any(k in nonzero[m] for m in modes)]
    some = {k: [m for m in modes if k in nonzero[m]] for k in leaves if k not in always + never}
    faults = {m: r["modes"][m]["fault_message"] for m in modes}
    text = (f"Nonzero in every mode: {', '.join(f'`{k}`' for k in always) or 'none'}. "
            + "".join(f"`{k}` only in: {', '.join(v)}. " for k, v in some.items())
            + f"Zero in every mode: {', '.join(f'`{k}`' for k in never) or 'none'}. "
            + "Fault words: " + "; ".join(f"{m}: {f}" for m, f in faults.items()) + ".")
    return ("\n".join(lines) + f"\n\nd(mean x of the water after {r['steps']} steps, m) / d(leaf) "
            f"through `jsph.unroll`, {r['dtype']}, dx = {r['dx']:g} m, from rest. {text} "
            "Written by `benchmarks/validation_report.py`.\n")


def summary_md(report: dict) -> str:
    """The README's short version of the whole report (the parts run so far)."""
    lines = ["| study | quantity | measured | target | status |", "|---|---|---|---|---|"]
    pick = {"hydrostatic": ("tank at rest", ("pressure L2 rel. error", "max |u|/sqrt(gH)",
                                             "max displacement / dx")),
            "stratified": ("stratified tank", ("pressure L2 rel. error", "interface spread / dx"))}
    for part, (study, quantities) in pick.items():
        for row in report.get(part, {}).get("rows", []):
            if row["quantity"].startswith(quantities):
                lines.append(f"| {study} | {_cell(row['quantity'])} | {_value(row['value'])} | "
                             f"{row['target']} | {'met' if row['passed'] else '**not met**'} |")
    runs = sorted(report.get("first-step", {}).get("runs", []), key=lambda row: -row["dx"])
    if runs:
        falling = all(fine["l2"] < coarse["l2"] for coarse, fine in zip(runs, runs[1:]))
        lines.append("| first-step pressure | L2 rel. error vs potential flow, dx = "
                     + " / ".join(f"{r['dx']:g}" for r in runs) + " m | "
                     + " / ".join(f"{100 * r['l2']:.1f} %" for r in runs) + " | falls with dx | "
                     + ("met" if falling and len(runs) > 1 else "**not met**" if len(runs) > 1
                        else "-") + " |")
    if "seed" in report:
        r = report["seed"]
        status = ("completed" if r["completed"] else
                  "stopped: " + (r["fault"] or r.get("stopped_by") or "?").split(": ", 1)[-1])
        lines.append(f"| scheme `seed` dam break | time reached, of {r['t_requested']:g} s asked | "
                     f"{r['t_reached']:.4g} s | - | {status} |")
    return ("\n".join(lines) + "\n\nWritten by `benchmarks/validation_report.py` "
            "([details](docs/validation.md)).\n")


def write_block(path: Path, name: str, body: str):
    """Rewrite the ``name`` marker block of ``path`` (:func:`jsph.io.write_marker_block`;
    imported here, as every jsph import of this script, after the x64 choice)."""
    from jsph.io import write_marker_block
    write_marker_block(path, name, body)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(PARTS),
                    help=f"comma-separated parts, of {', '.join(PARTS)}")
    ap.add_argument("--dx", nargs="+", type=float, default=[0.016, 0.008, 0.004],
                    help="resolutions of the first-step part, m")
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--json", default=str(ROOT / "docs" / "validation_report.json"))
    ap.add_argument("--render", action="store_true",
                    help="rewrite every block from the JSON; run nothing")
    ap.add_argument("--gradients-worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.gradients_worker:
        print(json.dumps(gradients_worker()))
        return
    parts = [p.strip() for p in args.only.split(",") if p.strip()]
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise SystemExit(f"--only: unknown part(s) {', '.join(unknown)}; "
                         f"allowed: {', '.join(PARTS)}")
    path = Path(args.json)
    report = json.loads(path.read_text()) if path.is_file() else {}
    render = {"hydrostatic": tank_md, "tank-convergence": tank_convergence_md,
              "stratified": tank_md, "first-step": first_step_md,
              "seed": seed_md, "gradients": gradients_md}
    if args.render:
        for part in PARTS:
            if part in report:
                write_block(Path(args.doc), part, render[part](report[part]))
        write_block(Path(args.readme), "report-summary", summary_md(report))
        return
    for part in parts:
        print(f"validation_report: {part} ...", flush=True)
        if part == "hydrostatic":
            report[part] = tank("hydrostatic.toml")
        elif part == "tank-convergence":
            report[part] = tank_convergence()
        elif part == "stratified":
            report[part] = tank("stratified.toml")
        elif part == "first-step":
            report[part] = dict(runs=[first_step(dx) for dx in sorted(args.dx, reverse=True)])
        elif part == "seed":
            report[part] = seed_scheme()
        else:
            report[part] = gradients()
        report[part]["machine"] = platform.processor() or platform.machine()
        md = render[part](report[part])
        write_block(Path(args.doc), part, md)
        print(md, flush=True)
    path.write_text(json.dumps(report, indent=2))
    write_block(Path(args.readme), "report-summary", summary_md(report))


if __name__ == "__main__":
    main()
