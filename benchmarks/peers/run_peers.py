"""Peer points for the speed-accuracy chart: PySPH 1.0b2 on the dam break of configs/dam_break.toml.

Usage (with jsph's interpreter):

    .venv/bin/python benchmarks/peers/run_peers.py [--schemes sisph iisph wcsph] [--repeats R]
        [--t-end T] [--dx DX] [--json docs/speed_accuracy.json] [--render]

``--schemes`` may also name ``wcsph-plain`` (WCSPH without delta-SPH).

Makes the peers' environment (``benchmarks/peers/setup.sh``) if ``benchmarks/peers/.venv``
is missing, then runs ``pysph_dam_break.py`` with that environment's interpreter ``R`` times
(default 2) for each scheme, one process per run (PySPH compiles cold in each: see that
file), and scores each front with jsph's own metrics, as benchmarks/speed_accuracy.py scores
its points: ``jsph.validation.aligned_front_error``, ``front_speed_error``, ``front_error``
and ``height_error``, with ``a`` the scene's lattice column width and ``g`` its gravity.
``wall_per_sim_s`` is the median stepping wall time of the runs per simulated second
(compilation and the script's front sampling excluded), ``compile_s`` the first run's,
``peak_memory_mb`` the largest of the runs. Fields are named as speed_accuracy.json's
points (``cg_mean`` is the scheme's mean pressure iterations per step, null for WCSPH;
``cg_tol`` its pressure tolerance -- SISPH's is on the relative pressure change, IISPH's on
the mean density error, neither the same measure as jsph's CG residual).

Names are ``PySPH 1.0b2 SISPH`` etc., with `` dx=...`` added at a ``--dx`` other than the
toml's. The results are merged into the JSON under ``peers`` (entries of the same name replaced,
everything else in the file kept); ``--render`` then redraws the chart and the tables with
``benchmarks/speed_accuracy.py --render`` (``--readme`` and ``--doc`` passed on).
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PEER_PYTHON = HERE / ".venv" / "bin" / "python"
CONFIG = ROOT / "configs" / "dam_break.toml"
#: --schemes name -> pysph_dam_break.py arguments (wcsph-plain: WCSPH without delta-SPH)
SCHEMES = {"sisph": ["--scheme", "sisph"], "iisph": ["--scheme", "iisph"],
           "wcsph": ["--scheme", "wcsph"], "wcsph-plain": ["--scheme", "wcsph", "--no-delta-sph"]}


def ensure_env():
    """Make the peers' environment if it is missing."""
    if not PEER_PYTHON.exists():
        print("making the peers' environment (benchmarks/peers/setup.sh) ...", flush=True)
        subprocess.run(["bash", str(HERE / "setup.sh")], check=True)


def run_once(scheme: str, t_end: float, dx: float | None, *, config: Path = CONFIG,
             courant: float | None = None, cache_dir: str | None = None) -> dict:
    """One run of pysph_dam_break.py in its own process; its JSON result. ``courant``:
    jsph's time-step rule at that Courant number; ``cache_dir``: reuse compiled modules."""
    cmd = [str(PEER_PYTHON), str(HERE / "pysph_dam_break.py"), *SCHEMES[scheme],
           "--config", str(config), "--t-end", repr(t_end)]
    if dx is not None:
        cmd += ["--dx", repr(dx)]
    if courant is not None:
        cmd += ["--courant", repr(courant)]
    if cache_dir is not None:
        cmd += ["--cache-dir", cache_dir]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    lines = [x for x in proc.stdout.splitlines() if x.startswith("{")]
    if proc.returncode or not lines:
        raise SystemExit(f"PySPH {scheme} failed (exit {proc.returncode}):\n"
                         f"{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1])


def scene_numbers(dx: float | None):
    """(a, g, the toml's dx): a and g exactly as speed_accuracy.py takes them, the built
    scene's column width and the config's gravity."""
    from jsph import config, scenes
    cfg = config.load(CONFIG, [] if dx is None else [f"scene.dx={dx!r}"])
    return (scenes.build(cfg).geometry.column_width, cfg.physics.gravity,
            config.load(CONFIG).scene.dx)


def score(runs: list[dict], a: float, g: float) -> dict:
    """A peer entry of speed_accuracy.json from the runs of one scheme."""
    from jsph import validation
    last = runs[-1]
    front = [row for row in last["front"] if math.isfinite(row[1])]
    t, x = [r[0] for r in front], [r[1] for r in front]
    height = last.get("column_height") or []
    aligned = validation.aligned_front_error(t, x, a, gravity=g)
    speed = validation.front_speed_error(t, x, a, gravity=g)
    raw = validation.front_error(t, x, a, gravity=g)
    h_err = (validation.height_error([r[0] for r in height], [r[1] for r in height], a,
                                     gravity=g)["mean"] if height else float("nan"))
    walls = [r["wall_s"] for r in runs]
    keep = ("name", "scheme", "code", "version", "dx", "kernel", "h_over_dx", "c0",
            "n_particles", "n_fluid", "n_wall", "wall_layers", "dt_rule", "t_end",
            "t_reached", "status", "steps", "openmp", "front_definition")
    entry = {k: last.get(k) for k in keep}
    entry.update(
        dtype="float64", cg_tol=last.get("tolerance"), source=None, courant=last.get("courant"),
        n_moving=last["n_fluid"], repeats=len(runs), wall_s=walls,
        wall_per_sim_s=statistics.median(walls) / max(last["t_reached"], 1e-12),
        compile_s=runs[0]["compile_s"], compile_cold=runs[0].get("cold_compile"),
        cg_mean=last.get("pressure_iterations_mean"), cg_max=last.get("pressure_iterations_max"),
        pressure_iterations_mean=last.get("pressure_iterations_mean"),
        peak_memory_mb=max(r["peak_memory_mb"] for r in runs),
        front_error_aligned=aligned["mean"], front_error_aligned_max=aligned["max"],
        alignment_shift_T=aligned["shift"], front_speed=speed["simulated"],
        front_speed_experiment=speed["experiment"], front_speed_error=speed["error"],
        front_error_raw=raw["mean"], height_error=h_err, a=a,
        front=last["front"], column_height=height)
    return entry


def merge(path: Path, entries: list[dict]):
    """Put ``entries`` into the JSON's ``peers`` (same names replaced), the rest kept."""
    result = json.loads(path.read_text()) if path.exists() else {}
    new = {e["name"] for e in entries}
    result["peers"] = [p for p in result.get("peers", []) if p.get("name") not in new] + entries
    path.write_text(json.dumps(result, indent=2))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--schemes", nargs="+", default=["sisph", "iisph", "wcsph"],
                    choices=sorted(SCHEMES))
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--dx", type=float, default=None, help="the toml's unless given")
    ap.add_argument("--json", default=str(ROOT / "docs" / "speed_accuracy.json"))
    ap.add_argument("--render", action="store_true",
                    help="then redraw with benchmarks/speed_accuracy.py --render")
    ap.add_argument("--readme", default=None, help="passed to speed_accuracy.py --render")
    ap.add_argument("--doc", default=None, help="passed to speed_accuracy.py --render")
    args = ap.parse_args()
    ensure_env()
    a, g, dx0 = scene_numbers(args.dx)
    entries = []
    for scheme in args.schemes:
        runs = []
        for _ in range(args.repeats):
            runs.append(run_once(scheme, args.t_end, args.dx))
            if runs[-1]["status"] != "completed":
                break
        if abs(runs[-1]["column_width"] - a) > 1e-9:
            raise SystemExit(f"column width {runs[-1]['column_width']} != the scene's {a}")
        e = score(runs, a, g)
        if args.dx is not None and not math.isclose(args.dx, dx0):
            e["name"] += f" dx={args.dx:g}"    # not to replace the default-dx entry
        entries.append(e)
        cg = "    -" if e["cg_mean"] is None else f"{e['cg_mean']:5.1f}"
        print(f"{e['name']:28s} {e['status'][:24]:24s} {e['wall_per_sim_s']:7.1f} s/s  compile "
              f"{e['compile_s']:5.1f} s  steps {e['steps']:5d}  it. {cg}  aligned "
              f"{100 * e['front_error_aligned']:.2f} %  speed {100 * e['front_speed_error']:+.2f} %",
              flush=True)
    path = Path(args.json)
    merge(path, entries)
    print(f"peers written to {path}", flush=True)
    if args.render:
        cmd = [sys.executable, str(ROOT / "benchmarks" / "speed_accuracy.py"), "--render",
               "--json", str(path)]
        if args.readme:
            cmd += ["--readme", args.readme]
        if args.doc:
            cmd += ["--doc", args.doc]
        subprocess.run(cmd, check=True, cwd=ROOT)


if __name__ == "__main__":
    main()
