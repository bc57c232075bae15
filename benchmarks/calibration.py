"""Calibration by gradient, measured: the synthetic recovery of c (configs/calibrate_c.toml)
and the fit of beta and kappa to Martin & Moyce (configs/fit_beta_kappa.toml).

Usage: python benchmarks/calibration.py [--config configs/calibrate_c.toml] [--set KEY=VALUE ...]
                                        [--json docs/calibrate_c.json] [--doc README.md]
                                        [--block NAME] [--render]

and for the Martin & Moyce fit of beta and kappa:
       python benchmarks/calibration.py --config configs/fit_beta_kappa.toml \
              --json docs/fit_beta_kappa.json

Runs ``jsph calibrate`` on the config (``jsph.run.calibrate_to_directory``, the code path of
the CLI) into a temporary folder, copies its ``calibration.json`` to ``--json`` (and
``calibration.png`` next to it, same stem) and writes the block ``calibrate-c`` of ``--doc``
(``--render`` rewrites the block from the JSON without running; the block names the
held-out error of a Martin & Moyce fit). The wall time is the
iterations' (every iteration is one value_and_grad of the rollout), compile time apart.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the marker block of README.md each shipped calibration writes (by config name)
BLOCKS = {"calibrate_c.toml": "calibrate-c", "fit_beta_kappa.toml": "fit-beta-kappa"}


def block(report: dict, config_name: str, figure: str) -> str:
    names = list(report["fitted"])
    fitted = ", ".join(f"{n} = {report['fitted'][n]:.4f}" for n in names)
    start = ", ".join(f"{n} = {report['initial'][n]:g}" for n in names)
    loss = report["loss_history"]
    n = report["iterations"]
    per = report["wall_time_s"] / max(n, 1)
    where = f", commit {report['revision']}" if report.get("revision") else ""
    cost = (f"Wall time {report['wall_time_s']:.0f} s ({per:.1f} s per value_and_grad of a "
            f"{report['max_steps']}-step rollout) plus {report['compile_time_s']:.0f} s compile, "
            f"on {os.cpu_count()} CPU cores{where} (`benchmarks/calibration.py`; convergence: "
            f"`{figure}`).")
    if report["target_kind"] == "martin_moyce":
        h, h0 = report["holdout"], report["holdout_initial"]
        return (f"\nFit to Martin & Moyce (`{config_name}`, the front at {len(report['times'])} "
                f"points of Table 2, aligned at Z = 1.44, dx = {report['dx']} m): from {start} to "
                f"**{fitted}** in {n} Adam iterations; loss (mean squared relative front "
                f"error) {loss[0]:.3g} -> {loss[-1]:.3g}, i.e. aligned front error "
                f"{h0['front_aligned_in_sample']:.1%} -> {h['front_aligned_in_sample']:.1%} "
                f"(in sample). Held out, the column height against Table 6 (mean |dH|): "
                f"{h0['column_height']:.4f} -> {h['column_height']:.4f}. {cost}\n")
    true = ", ".join(f"{n} = {report['true'][n]:g}" for n in names)
    error = ", ".join(f"|{n} - {n}_true| = {abs(report['error'][n]):.4f}" for n in names)
    return (f"\nSynthetic recovery (`{config_name}`, {', '.join(report['target'])} at "
            f"{len(report['times'])} times to {max(report['times']):g} s, dx = {report['dx']} m): "
            f"from {start} to **{fitted}** (true {true}; {error}) in {n} Adam iterations; loss "
            f"{loss[0]:.3g} -> {loss[-1]:.2g}. {cost}\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "calibrate_c.toml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", default=str(ROOT / "docs" / "calibrate_c.json"))
    ap.add_argument("--doc", default=str(ROOT / "README.md"))
    ap.add_argument("--block", default=None,
                    help="the marker block to write (default: by config name, BLOCKS)")
    ap.add_argument("--render", action="store_true", help="rewrite the block from the JSON")
    args = ap.parse_args(argv)
    json_path = Path(args.json).resolve()
    if not args.render:
        from jsph import config, run
        cfg = config.load(args.config, args.set)
        with tempfile.TemporaryDirectory() as tmp:
            result = run.calibrate_to_directory(cfg, tmp, progress=True)
            shutil.copy(Path(tmp) / "calibration.png", json_path.with_suffix(".png"))
        from jsph.io import revision
        report = dict(result["report"], revision=revision(ROOT))  # the code it measured
        json_path.write_text(json.dumps(report, indent=2) + "\n")
    report = json.loads(json_path.read_text())
    from jsph.io import write_marker_block

    def shown(path):
        path = Path(path).resolve()
        return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)
    text = block(report, shown(args.config), shown(json_path.with_suffix(".png")))
    write_marker_block(args.doc, args.block or BLOCKS[Path(args.config).name], text)
    print(text)


if __name__ == "__main__":
    main()
