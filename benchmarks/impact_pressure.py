"""Impact pressure on the downstream wall: the Buchner (2002) dam break, sensors P1 and P2.

Usage: python benchmarks/impact_pressure.py [--h-over-dx 40 80] [--t-end 1.75] [--preset NAME]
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
docs/validation.md. ``--render`` redraws figure and block from the JSON. ``--preset NAME``
runs the sensors with an accuracy preset into ``docs/impact_pressure_NAME.json`` only
(compared with the default by ``benchmarks/presets.py``).

``--diagnose`` runs the diagnosis of the run-up plateau at H/dx = 40 to T = 3.8
(:func:`diagnose`): one factor of the scheme at a time (:data:`VARIANTS`, the wall part
replaced as ``benchmarks/front_speed.py`` does), the P1 mean over T in [3, 3.5] and
[3.5, 3.8], and, on the default, the pressure along the wall (extra sensors at
:data:`WALL_HEIGHTS`), how close the first row of water comes to the wall plane, and the
incoming layer against Ritter's shallow-water solution. It writes ``diagnosis`` in the JSON
and the block ``impact-pressure-diagnosis`` of docs/validation.md.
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


def run(h_over_dx: int, t_end: float, preset: str | None = None) -> dict:
    from jsph import config, probes, rollout, scenes, validation
    H = validation.BUCHNER_GEOMETRY["column_height"]
    cfg = config.load(CONFIG, [f"scene.dx={H / h_over_dx!r}", f"time.t_end={t_end!r}"],
                      preset=preset)
    scene = scenes.build(cfg)
    start = time.perf_counter()
    _, traj = rollout.simulate(scene, progress=True, raise_on_fault=False)
    s = traj.series
    values = probes.table(scene.probe_names, s)
    rows = validation.buchner_report(s["time"], values, gravity=cfg.physics.gravity,
                                     rho=cfg.physics.rho0, targets=h_over_dx >= 80)
    stride = max(1, len(s["time"]) // 4000)  # keep the JSON small: about 4000 samples
    from jsph.io import revision
    return dict(h_over_dx=h_over_dx, dx=cfg.scene.dx, n_moving=scene.static.n_moving,
                revision=revision(ROOT), preset=preset,
                steps=traj.steps, t_reached=float(traj.final.time), completed=traj.completed,
                fault=traj.fault_message or None, wall_time_s=traj.wall_time_s,
                total_time_s=time.perf_counter() - start, rows=rows,
                t=s["time"][::stride].tolist(),
                probes={n: np.asarray(values[n])[::stride].tolist() for n in scene.probe_names})


#: the diagnosis (:func:`diagnose`): one factor at a time, as front_speed.py's variants
VARIANTS = {
    "default": ([], None),
    "no artificial viscosity, no shifting": (["solver.artificial_viscosity=0.0",
                                              "solver.shifting=0.0"], None),
    "beta 0.9": (["physics.beta=0.9"], None),
    "no wall guard": ([], "guard"),
}
DIAGNOSIS_H_OVER_DX = 40
DIAGNOSIS_T_END = 0.95                        # s: T = 3.84
DIAGNOSIS_WINDOWS = ((3.0, 3.5), (3.5, 3.8))  # T: the first part of the plateau, where it misses
WALL_HEIGHTS = (0.02, 0.06, 0.10, 0.16, 0.25, 0.40)  # m: extra sensors on the downstream wall
LAYER_X = (2.4, 2.8)                          # m: where the incoming layer is compared with Ritter
LAYER_T = (2.8, 3.2, 3.6)                     # T of the snapshots (frames every 0.025 s)


def _window_means(T, P, windows):
    return [float(np.mean(P[(T >= a) & (T < b)])) if T[-1] >= b else None for a, b in windows]


def diagnose() -> dict:
    """The run-up plateau at H/dx = 40 (module docstring): per variant the P1 means over
    :data:`DIAGNOSIS_WINDOWS` and the status; on the default the wall pressure at
    :data:`WALL_HEIGHTS` over the same windows, the first row's distance to the wall plane
    (particles below 0.4 m within dx of it, in dx) and the incoming layer at :data:`LAYER_X`
    (depth = particles in a strip 2 dx wide x dx^2 / 2 dx, mean u, momentum flux
    rho sum u^2 dx / 2) with Ritter's (:func:`jsph.validation.ritter`, a reservoir of depth H
    behind x = W; past its validity once the rarefaction has met the back wall at
    t = W / sqrt(g H), T = 2, where it is an upper bound)."""
    from front_speed import patched

    from jsph import config, probes, rollout, scenes, validation
    H, W = (validation.BUCHNER_GEOMETRY[k] for k in ("column_height", "column_width"))
    wall = config.load(CONFIG).scene.tank_width  # the sensors' wall plane
    extra = "".join(f'\n[[probes]]\nname = "W{round(y * 100):03d}"\nkind = "pressure"\n'
                    f"position = [{wall!r}, {y!r}]\nsize = 0.009\n" for y in WALL_HEIGHTS)
    text = CONFIG.read_text() + extra
    dx = H / DIAGNOSIS_H_OVER_DX
    out = dict(h_over_dx=DIAGNOSIS_H_OVER_DX, t_end=DIAGNOSIS_T_END, windows=DIAGNOSIS_WINDOWS,
               variants={})
    for name, (overrides, part) in VARIANTS.items():
        cfg = config.loads(text, [f"scene.dx={dx!r}", f"time.t_end={DIAGNOSIS_T_END!r}",
                                  "output.snapshot_times=[]", *overrides])
        scene = scenes.build(cfg)
        g, rho = cfg.physics.gravity, cfg.physics.rho0
        with patched(part):
            _, traj = rollout.simulate(scene, progress=False, raise_on_fault=False)
        s = traj.series
        T = np.asarray(s["time"]) * math.sqrt(g / H)
        values = probes.table(scene.probe_names, s)
        scale = rho * g * H
        out["variants"][name] = dict(
            status="completed" if traj.completed else traj.fault_message,
            t_reached=float(traj.final.time), steps=traj.steps,
            p1=_window_means(T, np.asarray(values["P1"]) / scale, DIAGNOSIS_WINDOWS))
        if name != "default":
            continue
        out["wall_profile"] = {f"{y:g}": _window_means(
            T, np.asarray(values[f"W{round(y * 100):03d}"]) / scale, DIAGNOSIS_WINDOWS)
            for y in WALL_HEIGHTS}
        frames = traj.stacked_frames()
        n = scene.static.n_moving
        ft = np.asarray(frames["t"]) * math.sqrt(g / H)
        rows, layers = [], []
        for T_snap in LAYER_T:
            k = int(np.argmin(np.abs(ft - T_snap)))
            pos = np.asarray(frames["position"][k, :n], float)
            vel = np.asarray(frames["velocity"][k, :n], float)
            first = (pos[:, 0] > wall - dx) & (pos[:, 1] < 0.4)
            gap = (wall - pos[first, 0]) / dx
            rows.append(dict(T=float(ft[k]), n=int(first.sum()), median=float(np.median(gap)),
                             min=float(gap.min()), below_0_3=float(np.mean(gap < 0.3))))
            t_snap = float(frames["t"][k])
            for x0 in LAYER_X:
                strip = np.abs(pos[:, 0] - x0) < dx
                u = vel[strip, 0]
                h_r, u_r = validation.ritter(x0, t_snap, H, W, g)
                layers.append(dict(T=float(ft[k]), x=x0, depth=float(strip.sum() * dx / 2),
                                   u=float(u.mean()), flux=float(rho * np.sum(u ** 2) * dx / 2),
                                   ritter_depth=float(h_r), ritter_u=float(u_r),
                                   ritter_flux=float(rho * u_r ** 2 * h_r)))
        out["first_row"], out["layer"] = rows, layers
    return out


def experiment_mean(a, b) -> float:
    """The experiment's P1 mean over T in [a, b) (its points linearly interpolated)."""
    from jsph import validation
    T, P = validation.pressure_reference("P1")
    return float(np.mean(np.interp(np.arange(a, b, 0.005), T, P)))


def wall_force(profile: dict, rho=1000.0, gravity=9.81) -> list[float]:
    """Per window, ``int p dy`` over the wall sensors' heights (trapezoid, from the bed with
    the lowest sensor's value), N/m: to set against the incoming layer's momentum flux."""
    from jsph import validation
    H = validation.BUCHNER_GEOMETRY["column_height"]
    y = np.array([0.0] + [float(k) for k in profile])
    columns = np.array(list(profile.values()), float).T  # [window, sensor]
    return [float(rho * gravity * H * np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(y)))
            for p in (np.concatenate([c[:1], c]) for c in columns)]


def diagnosis_block(d) -> str:
    w = [f"T in [{a:g}, {b:g}]" for a, b in d["windows"]]
    lines = ["| variant | status | P1, " + " | P1, ".join(w) + " |", "|---|---|---|---|"]
    for name, v in d["variants"].items():
        cells = " | ".join(_num(m) for m in v["p1"])
        lines.append(f"| {name} | {v['status']} | {cells} |")
    lines.append("| Buchner (2002), experiment | - | " + " | ".join(
        f"{experiment_mean(a, b):.3f}" for a, b in d["windows"]) + " |")
    lines += ["", "| wall sensor at y (m) | " + " | ".join(w) + " |", "|---|---|---|"]
    for y, means in d["wall_profile"].items():
        lines.append(f"| {y} | " + " | ".join(f"{m:.3f}" for m in means) + " |")
    lines.append("| force on the wall, N/m | " + " | ".join(
        f"{f:.0f}" for f in wall_force(d["wall_profile"])) + " |")
    lines += ["", "| T | first-row particles (within dx of the wall, below 0.4 m) | median gap "
              "to the wall plane (dx) | smallest (dx) | share under 0.3 dx |",
              "|---|---|---|---|---|"]
    for r in d["first_row"]:
        lines.append(f"| {r['T']:.2f} | {r['n']} | {r['median']:.2f} | {r['min']:.2f} | "
                     f"{100 * r['below_0_3']:.0f} % |")
    lines += ["", "| T | x (m) | depth (m) | Ritter | mean u (m/s) | Ritter | "
              "momentum flux (N/m) | Ritter |", "|---|---|---|---|---|---|---|---|"]
    for r in d["layer"]:
        lines.append(f"| {r['T']:.2f} | {r['x']:g} | {r['depth']:.3f} | {r['ritter_depth']:.3f} | "
                     f"{r['u']:.2f} | {r['ritter_u']:.2f} | {r['flux']:.0f} | "
                     f"{r['ritter_flux']:.0f} |")
    return ("\n".join(lines) + f"\n\nP = p / (rho g H), T = t sqrt(g/H), H/dx = {d['h_over_dx']}, "
            f"to t = {d['t_end']:g} s; the guard keeps particles 0.25 dx from the wall plane. "
            "Written by `benchmarks/impact_pressure.py --diagnose` "
            "(`docs/impact_pressure.json`, `diagnosis`).\n")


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


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _num(value) -> str:
    return "-" if _missing(value) else f"{value:.3f}"


def block(result) -> str:
    lines = ["| H/dx | sensor | quantity | jsph | experiment | target | result |",
             "|---|---|---|---|---|---|---|"]
    for r in result["runs"]:
        for row in r["rows"]:
            verdict = ("not measured: the run ends too early" if _missing(row["mean"]) else
                       "reported" if row["passed"] is None else
                       "met" if row["passed"] else "missed")
            sensor, quantity = row["quantity"].split(" ", 1)
            lines.append(f"| {r['h_over_dx']} | {sensor} | {quantity} | {_num(row['mean'])} | "
                         f"{_num(row['max'])} | {row['target'].replace('|', chr(92) + '|')} | "
                         f"{verdict} |")
    runs = "; ".join(f"H/dx = {r['h_over_dx']}: {r['n_moving']} particles to t = "
                     f"{r['t_reached']:g} s, {r['steps']} steps, {r['wall_time_s']:.0f} s"
                     + ("" if r["completed"] else f", {r['fault']}")
                     + f", commit {r.get('revision') or 'not recorded'}" for r in result["runs"])
    return ("\n".join(lines) + f"\n\nP = p / (rho g H), T = t sqrt(g/H). {runs} "
            f"(stepping time, {result['machine']}). Written by `benchmarks/impact_pressure.py` "
            "(`docs/impact_pressure.json`, figure `docs/impact_pressure.png`).\n")


def noise_block(results: dict) -> str:
    """Where P1's noise sits in frequency, for every stored run (``{label: result}``: the
    default's and each preset's JSON): :func:`jsph.validation.impact_noise_spectrum`."""
    from jsph import validation
    lines = ["| run | H/dx | dx (m) | median step (ms) | noise peak (Hz) | period (steps) | "
             "peak x dx (m/s) | share of the noise's power within 20 % of the peak |",
             "|---|---|---|---|---|---|---|---|"]
    for label, result in results.items():
        for r in result["runs"]:
            sp = validation.impact_noise_spectrum(r["t"], r["probes"]["P1"])
            if _missing(sp["frequency"]):
                lines.append(f"| {label} | {r['h_over_dx']} | {r['dx']:.4f} | - | "
                             "not measured: the run ends too early | | | |")
                continue
            lines.append(f"| {label} | {r['h_over_dx']} | {r['dx']:.4f} | {1e3 * sp['dt']:.3f} | "
                         f"{sp['frequency']:.0f} | {1 / (sp['frequency'] * sp['dt']):.1f} | "
                         f"{sp['frequency'] * r['dx']:.2f} | {100 * sp['share']:.0f} % |")
    return ("\n".join(lines) + "\n\nP1 minus its running mean over 0.2 T, over T in [3, 5], "
            "at each run's own step, Hann-windowed; the peak is the largest of its power "
            "spectrum above the running mean's cut-off. Written by `benchmarks/impact_pressure.py` "
            "from `docs/impact_pressure.json` and each preset's `impact_pressure_NAME.json`.\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--h-over-dx", type=int, nargs="*", default=[40])
    ap.add_argument("--t-end", type=float, default=1.75)
    ap.add_argument("--json", default=str(ROOT / "docs" / "impact_pressure.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--render", action="store_true")
    ap.add_argument("--diagnose", action="store_true")
    ap.add_argument("--preset", default=None,
                    help="run with an accuracy preset (jsph.config.PRESETS): the runs go to "
                         "docs/impact_pressure_<preset>.json (or --json), and no figure or "
                         "block of the default is written (benchmarks/presets.py compares them)")
    args = ap.parse_args(argv)
    if args.preset is not None:
        if args.render or args.diagnose:
            raise SystemExit("--preset runs the sensors only (no --render, no --diagnose)")
        if args.json == str(ROOT / "docs" / "impact_pressure.json"):
            args.json = str(ROOT / "docs" / f"impact_pressure_{args.preset}.json")
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    path = Path(args.json)
    from jsph import io
    if args.diagnose:
        result = json.loads(path.read_text())
        result["diagnosis"] = diagnose()
        io.write_json(path, result)
    elif args.render:
        result = json.loads(path.read_text())
    else:
        import os

        import jax
        old = json.loads(path.read_text()) if path.exists() else {"runs": []}
        runs = {r["h_over_dx"]: r for r in old["runs"]}
        for n in args.h_over_dx:
            runs[n] = run(n, args.t_end, args.preset)
        result = {**old, "runs": [runs[k] for k in sorted(runs)],
                  "machine": f"JAX {jax.__version__} on {jax.default_backend()}, "
                             f"{os.cpu_count()} CPUs"}
        io.write_json(path, result)
        if args.preset is not None:
            return
    figure(result, path.with_suffix(".png"))
    from jsph.io import write_marker_block
    write_marker_block(args.doc, "impact-pressure", block(result))
    print(block(result))
    from jsph.config import PRESETS
    stored = {"default": result}
    for name in sorted(PRESETS):
        extra = path.parent / f"impact_pressure_{name}.json"
        if extra.exists():
            stored[f"`--preset {name}`"] = json.loads(extra.read_text())
    write_marker_block(args.doc, "impact-pressure-noise", noise_block(stored))
    if "diagnosis" in result:
        text = diagnosis_block(result["diagnosis"])
        write_marker_block(args.doc, "impact-pressure-diagnosis", text)
        print(text)


if __name__ == "__main__":
    main()
