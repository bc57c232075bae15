"""Command line: ``jsph run CONFIG [--out DIR] [--set KEY=VALUE ...] [--force]`` and
``jsph validate CONFIG|RUN_DIR [--out DIR]`` (exit 1 when a validation target is missed).

Errors in the input are one line on stderr naming the field, the value and what is
allowed, with exit code 2 and nothing written. A run that stops on a numerical fault
keeps every frame and writes ``summary.json`` with ``stable: false`` (exit code 1).
Ctrl-C / SIGTERM stop between chunks and write a summary marked ``completed: false``.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import numpy as np

EXIT_OK, EXIT_FAULT, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _parser():
    p = argparse.ArgumentParser(prog="jsph", description="Differentiable incompressible SPH (MPM-I-SPH)")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scene and write frames, summary and plots")
    run.add_argument("config", help="scene TOML file (see configs/)")
    run.add_argument("--out", default=None, help="output folder (default runs/<config name>)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a config value, e.g. --set physics.beta=0.9 (TOML syntax)")
    run.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    val = sub.add_parser("validate", help="compare a run (or a config, run first) with experiment")
    val.add_argument("target", help="a run folder (with summary.json) or a scene TOML file to run")
    val.add_argument("--out", default=None, help="output folder when TARGET is a config")
    val.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="config override when TARGET is a config")
    val.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    val.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


class _Stop:
    """Signal flag: SIGINT/SIGTERM request a stop between chunks."""

    def __init__(self):
        self.requested = False
        self.signal = None

    def __call__(self, signum, frame):
        if self.requested:  # second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested = True
        self.signal = signal.Signals(signum).name


def run_command(args) -> int:
    from . import config as config_mod
    try:
        cfg = config_mod.load(args.config, args.set)
    except config_mod.ConfigError as err:
        print(f"jsph: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    from . import io
    out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    try:
        out = io.prepare_run_dir(out, force=args.force)
    except (io.OutputExistsError, OSError) as err:
        print(f"jsph: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    if cfg.solver.dtype == "float64":
        import jax
        jax.config.update("jax_enable_x64", True)
    from . import run as run_mod

    stop = _Stop()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = run_mod.run_to_directory(cfg, out, progress=not args.no_progress,
                                          should_stop=lambda: stop.requested,
                                          config_text=cfg.to_toml())
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    summary = result["summary"]
    print(f"jsph: wrote {out}/ ({summary['steps']} steps, t = {summary['t_end']:.3f} s, "
          f"wall {summary['wall_time_s']:.1f} s, compile {summary['compile_time_s']:.1f} s)")
    if not summary["completed"] and summary["fault"] is None:
        print(f"jsph: interrupted by {stop.signal or 'user'}; frames so far kept in {out}/",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if summary["fault"] is not None:
        print(f"jsph: {summary['fault']}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def validate_command(args) -> int:
    """``jsph validate``: exit 0 if every target is met, 1 if one is not, 2 on bad input."""
    target = Path(args.target)
    if target.is_dir():
        if args.set:
            print("jsph: error: --set applies only when validating a config file", file=sys.stderr)
            return EXIT_USAGE
        out = target
    else:
        args.config = args.target
        code = run_command(args)
        if code not in (EXIT_OK,):
            return code
        out = Path(args.out) if args.out else Path("runs") / target.stem
    from . import run as run_mod
    try:
        rows = run_mod.validate_directory(out)
    except (FileNotFoundError, ValueError) as err:
        print(f"jsph: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(run_mod.format_table(rows))
    if any(r["quantity"].startswith("front") for r in rows):
        print(f"front: {run_mod.FRONT_DEFINITION}")
    print(f"jsph: wrote {out}/validation.json and {out}/validation.png")
    return EXIT_OK if all(r["passed"] for r in rows) else EXIT_FAULT


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "run":
        return run_command(args)
    if args.command == "validate":
        return validate_command(args)
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
