"""Soft against hard free surface: the dam break's front in both modes to t = 1 s.

Usage: python benchmarks/soft_surface.py [--t-end 1.0] [--json docs/soft_surface.json]
                                         [--doc docs/validation.md] [--render]

``solver.free_surface = "soft"`` (the sigmoid indicator of width ``solver.soft_width``, so that
beta has a derivative) must not change the forward result that "hard" validates: runs
configs/dam_break.toml in each mode to ``--t-end`` and reports the largest relative
difference of the fronts, ``|x_soft - x_hard| / x_hard`` over every step of the hard run (the
soft front interpolated to its times), and at 0.2 s intervals. Target (the calibration
issue): within 1 % to 1 s. Writes the JSON and the block ``soft-hard`` of docs/validation.md.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "dam_break.toml"
TARGET = 0.01


def fronts(t_end: float, mode: str, overrides=()):
    """``(t, front, trajectory)`` of the dam break in free-surface ``mode``."""
    import jsph
    from jsph import config, scenes
    cfg = config.load(CONFIG, [f'solver.free_surface="{mode}"', f"time.t_end={t_end!r}",
                               "time.frame_interval=0.05", "output.snapshot_times=[]",
                               *overrides])
    _, traj = jsph.simulate(scenes.build(cfg), progress=False, raise_on_fault=False)
    return np.asarray(traj.series["time"]), np.asarray(traj.series["front"]), traj, cfg


def compare(t_end: float) -> dict:
    t, hard, th, cfg = fronts(t_end, "hard")
    ts, soft, tsf, _ = fronts(t_end, "soft")
    rel = np.abs(np.interp(t, ts, soft) - hard) / hard
    k = int(np.argmax(rel))
    at = {f"{x:.1f}": float(np.interp(x, t, rel)) for x in np.arange(0.2, t_end + 1e-9, 0.2)}
    from jsph.io import revision
    return dict(t_end=t_end, dx=cfg.scene.dx, soft_width=cfg.solver.soft_width,
                beta=cfg.physics.beta, faults={"hard": th.fault, "soft": tsf.fault},
                steps={"hard": th.steps, "soft": tsf.steps}, max_rel=float(rel[k]),
                max_rel_time_s=float(t[k]), at=at, target=TARGET, revision=revision(ROOT))


def block(r: dict) -> str:
    return (f"Soft against hard free surface (`benchmarks/soft_surface.py`): the dam break of "
            f"`configs/dam_break.toml` (dx = {r['dx']:g} m, beta = {r['beta']:g}) in both modes "
            f"to t = {r['t_end']:g} s ({r['steps']['hard']} and {r['steps']['soft']} steps), "
            f"soft width {r['soft_width']:g} sigma0: the fronts differ by at most "
            f"{r['max_rel']:.2%} (at t = {r['max_rel_time_s']:.2f} s; target "
            f"{r['target']:.0%}); at " + ", ".join(f"{k} s {v:.2%}" for k, v in r["at"].items())
            + (f". Measured at commit {r['revision']}" if r.get("revision") else "") + ".\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--json", default=str(ROOT / "docs" / "soft_surface.json"))
    ap.add_argument("--doc", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--render", action="store_true")
    args = ap.parse_args(argv)
    from jsph.io import refresh_block
    print(refresh_block(args.json, args.doc, "soft-hard", block,
                        None if args.render else lambda: compare(args.t_end)))


if __name__ == "__main__":
    sys.exit(main())
