"""Each accuracy preset against the default, study by study, from the studies' own JSON.

Usage: python benchmarks/presets.py [--doc docs/performance.md]

Reads what the benchmarks wrote -- nothing is run here:

* ``docs/speed_accuracy.json`` (``benchmarks/speed_accuracy.py``): the 1 s dam break at
  dx = 0.008 m, the default point and the point whose overrides are the preset's;
* ``docs/long_run.json`` and ``docs/long_run_NAME.json`` (``benchmarks/long_run.py`` and
  ``--preset NAME``): the 10 s dam break against the stability issue's targets;
* ``docs/impact_pressure.json`` and ``docs/impact_pressure_NAME.json``
  (``benchmarks/impact_pressure.py`` and ``--preset NAME``): the Buchner sensors at H/dx = 40.

and writes one table per preset, default and preset side by side with the targets, to the
block ``preset-comparison`` of docs/performance.md. A study the preset has not been run on is
named as missing, never left out silently.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(ROOT / "benchmarks"))
BUCHNER_H_OVER_DX = 40
BUCHNER_ROWS = ("P1 first arrival T (P > 0.3)", "P1 plateau mean, T in [3.5, 5]",
                "P1 peak after T = 3", "P1 noise, T in [3, 5]", "P2 first arrival T (P > 0.1)",
                "P2 plateau mean, T in [3.5, 5]")


def _load(name: str):
    path = DOCS / name
    return json.loads(path.read_text()) if path.exists() else None


def _chart_rows(chart, preset: str) -> tuple[list, list]:
    from speed_accuracy import preset_points
    d = next(p for p in chart["points"] if p["name"] == "default")
    p = preset_points(chart)[preset]

    def row(label, key, fmt):
        return [f"1 s dam break, dx = {d['dx']:g} m", label, fmt(d[key]), fmt(p[key]), "-"]
    rows = [row("stepping s per simulated s", "wall_per_sim_s", lambda v: f"{v:.1f}"),
            row("steps", "steps", str),
            row("CG iterations per step (mean)", "cg_mean", lambda v: f"{v:.1f}"),
            row("front error, aligned at Z = 1.44 (mean)", "front_error_aligned",
                lambda v: f"{100 * v:.2f} %"),
            row("front speed against Table 2", "front_speed_error", lambda v: f"{100 * v:+.2f} %"),
            row("column height against Table 6 (mean abs.)", "height_error",
                lambda v: f"{v:.4f}")]
    return rows, [f"chart: commits {d.get('commit', chart['machine']['commit'])} / "
                  f"{p.get('commit', chart['machine']['commit'])}"]


def _long_rows(default, preset) -> tuple[list, list]:
    from long_run import TARGETS
    study = f"{default['t_end']:g} s long run"

    def row(label, key, fmt, target="-"):
        return [study, label, fmt(default[key]), fmt(preset[key]), target]
    rows = [row("steps", "steps", str),
            row("stepping wall time, s", "wall_time_s", lambda v: f"{v:.0f}"),
            row("energy rise above its running minimum (E0)", "energy_rise_max",
                lambda v: f"{v:.2e}", f"<= {TARGETS['energy_rise_max']:g}"),
            row("volume error after 1 s", "volume_error_after_1s", lambda v: f"{100 * v:.2f} %",
                f"<= {100 * TARGETS['volume_error_after_1s']:g} %"),
            row("closest pair, every step (dx)", "closest_pair_min", lambda v: f"{v:.2f}",
                f">= {TARGETS['closest_pair_min']:g}"),
            [study, "energy above still water at 10 s (of the released)",
             f"{100 * default['sloshing_fraction']['10']:.2f} %",
             f"{100 * preset['sloshing_fraction']['10']:.2f} %", "-"]]
    notes = [f"long run: commits {default.get('revision', 'not recorded')} / "
             f"{preset.get('revision', 'not recorded')}"]
    return rows, notes


def _buchner_rows(default, preset) -> tuple[list, list]:
    def run_at(result):
        return next((r for r in result["runs"] if r["h_over_dx"] == BUCHNER_H_OVER_DX), None)
    d, p = run_at(default), run_at(preset)
    if d is None or p is None:
        return [], [f"Buchner: no run at H/dx = {BUCHNER_H_OVER_DX} for both"]
    study = f"Buchner sensors, H/dx = {BUCHNER_H_OVER_DX}"
    rows = [[study, "steps", str(d["steps"]), str(p["steps"]), "-"],
            [study, "stepping wall time, s", f"{d['wall_time_s']:.0f}", f"{p['wall_time_s']:.0f}",
             "-"]]
    by_d = {r["quantity"]: r for r in d["rows"]}
    by_p = {r["quantity"]: r for r in p["rows"]}
    for q in BUCHNER_ROWS:
        ref = by_d[q]["max"]
        target = "<= 0.05" if "noise" in q else f"experiment {ref:.3f}"
        rows.append([study, q + (" / rho g H" if "first arrival" not in q else ""),
                     f"{by_d[q]['mean']:.3f}", f"{by_p[q]['mean']:.3f}", target])
    return rows, [f"Buchner: commits {d.get('revision')} / {p.get('revision')}"]


def comparison(preset: str) -> str:
    from jsph.config import PRESETS
    lines = [f"**`--preset {preset}`** ({', '.join(f'`{x}`' for x in PRESETS[preset])}):", "",
             f"| study | quantity | default | {preset} | target |", "|---|---|---|---|---|"]
    notes, missing = [], []
    chart = _load("speed_accuracy.json")
    studies = [("the speed-accuracy chart", chart and (lambda: _chart_rows(chart, preset))),
               ("the long run", _pair("long_run", preset, _long_rows)),
               ("the Buchner sensors", _pair("impact_pressure", preset, _buchner_rows))]
    for name, make in studies:
        if make is None:
            missing.append(name)
            continue
        rows, note = make()
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        notes += note
    text = "\n".join(lines) + "\n\nWritten by `benchmarks/presets.py` from the studies' JSON (" \
        + "; ".join(notes) + "). The long run's and the sensors' wall times are single runs " \
        "each, not interleaved, on a shared machine: compare their step counts."
    if missing:
        text += f" Not yet run with the preset: {', '.join(missing)}."
    return text + "\n"


def _pair(stem: str, preset: str, rows):
    default, other = _load(f"{stem}.json"), _load(f"{stem}_{preset}.json")
    if default is None or other is None:
        return None
    return lambda: rows(default, other)


def main(argv=None):
    from jsph.config import PRESETS
    from jsph.io import write_marker_block
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--doc", default=str(DOCS / "performance.md"))
    args = ap.parse_args(argv)
    text = "\n".join(comparison(name) for name in PRESETS)
    write_marker_block(Path(args.doc), "preset-comparison", text)
    print(text)


if __name__ == "__main__":
    main()
