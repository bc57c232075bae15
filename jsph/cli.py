"""Command line: ``jsph run CONFIG [--out DIR] [--set KEY=VALUE ...] [--force]`` and
``jsph run --resume DIR [--set time.t_end=T ...]`` and ``jsph validate CONFIG|RUN_DIR
[--out DIR]`` (exit 1 when a validation target is missed) and ``jsph sweep CONFIG --param
NAME=V1,V2,... [--param ...] [--set KEY=VALUE ...] [--out DIR] [--devices N]`` (the grid
product of the values as one batch; exit 1 when a member faulted) and ``jsph calibrate
CONFIG [--set KEY=VALUE ...] [--out DIR]`` (fit the ``[calibrate]`` section's parameters by
gradient; exit 1 when a fault stopped the fit).

Errors in the input are one line on stderr, ``jsph: error: ...``, naming the field, the
value and what is allowed, with exit code 2 and nothing written. A run that stops on a
numerical fault keeps every frame and writes ``summary.json`` with ``stable: false``
(exit code 1). Ctrl-C / SIGTERM stop between chunks and write a summary marked
``completed: false`` with ``stopped_by`` and a checkpoint (exit code 130), which
``--resume`` continues; a second Ctrl-C stops at once, keeping the last periodic
checkpoint.
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

EXIT_OK, EXIT_FAULT, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """Bad command-line arguments: one ``jsph: error:`` line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one ``jsph: error:`` line (no usage block)."""

    def error(self, message):
        raise UsageError(message)


def _parser():
    p = _Parser(prog="jsph", description="Differentiable incompressible SPH (MPM-I-SPH)")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scene and write frames, summary and plots")
    run.add_argument("config", nargs="?", default=None,
                     help="scene TOML file (see configs/); not with --resume")
    run.add_argument("--out", default=None, help="output folder (default runs/<config name>)")
    run.add_argument("--preset", default=None, metavar="NAME",
                     help="an accuracy preset applied before --set: " + _preset_help())
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a config value, e.g. --set physics.beta=0.9 (TOML syntax)")
    run.add_argument("--force", action="store_true",
                     help="replace the run in an existing output folder")
    run.add_argument("--resume", default=None, metavar="DIR",
                     help="continue the run in DIR from its checkpoint (--set may change only "
                          "time.t_end and output.*)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    val = sub.add_parser("validate", help="compare a run (or a config, run first) with experiment")
    val.add_argument("target", help="a run folder (with summary.json) or a scene TOML file to run")
    val.add_argument("--out", default=None, help="output folder when TARGET is a config")
    val.add_argument("--preset", default=None, metavar="NAME",
                     help="an accuracy preset applied before --set: " + _preset_help())
    val.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="config override when TARGET is a config")
    val.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    val.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw = sub.add_parser("sweep", help="run a grid of parameter values as one batch (vmap, sharded)")
    sw.add_argument("config", help="scene TOML file (see configs/)")
    sw.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...",
                    help="a swept parameter and its values, e.g. --param c=1,2.65,4 (repeat for "
                         "a grid; names: " + ", ".join(_param_names()) + ")")
    sw.add_argument("--preset", default=None, metavar="NAME",
                     help="an accuracy preset applied before --set: " + _preset_help())
    sw.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value for every member (TOML syntax)")
    sw.add_argument("--out", default=None, help="output folder (default runs/<config name>_sweep)")
    sw.add_argument("--devices", type=int, default=None,
                    help="lay the batch over this many devices (default: all; on a CPU, one per "
                         "core)")
    sw.add_argument("--force", action="store_true", help="replace an existing output folder")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    cal = sub.add_parser("calibrate", help="fit the [calibrate] parameters by gradient (optax)")
    cal.add_argument("config", help="scene TOML file with a [calibrate] section "
                                    "(e.g. configs/calibrate_c.toml)")
    cal.add_argument("--preset", default=None, metavar="NAME",
                     help="an accuracy preset applied before --set: " + _preset_help())
    cal.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a config value, e.g. --set calibrate.iterations=20")
    cal.add_argument("--out", default=None,
                     help="output folder (default runs/<config name>_calibrate)")
    cal.add_argument("--force", action="store_true", help="replace an existing output folder")
    cal.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _preset_help() -> str:
    from .config import PRESETS
    return "; ".join(f"{name} ({', '.join(sets)})" for name, sets in PRESETS.items())


def _param_names():
    from .batch import PARAM_KEYS
    return sorted(PARAM_KEYS)


def parse_param(text: str) -> tuple[str, list[float]]:
    """``"c=1,2.65"`` -> ``("c", [1.0, 2.65])`` (:class:`UsageError` naming what is wrong)."""
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise UsageError(f"--param {text!r}: expected NAME=V1,V2,... (e.g. --param c=1,2.65)")
    if name not in _param_names():
        raise UsageError(f"--param {name!r}: not a sweepable parameter; allowed: "
                         f"{', '.join(_param_names())}")
    out = []
    for item in values.split(","):
        try:
            value = float(item)
        except ValueError:
            raise UsageError(f"--param {name}: {item.strip()!r} is not a number") from None
        if not value == value or value in (float("inf"), float("-inf")):
            raise UsageError(f"--param {name}: {item.strip()!r} is not a finite number")
        out.append(value)
    return name, out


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


def _fresh(args):
    """``(config, folder, None)`` of a new run: the input validated, the folder made."""
    from . import config as config_mod, io
    if args.config is None:
        raise UsageError("the CONFIG file is missing (or continue a run with --resume DIR)")
    cfg = config_mod.load(args.config, args.set, preset=args.preset)
    out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    return cfg, io.prepare_run_dir(out, force=args.force), None


def _resumed(args):
    """``(config, folder, saved state)`` of a run to continue (nothing written)."""
    if args.config is not None:
        raise UsageError("--resume DIR runs DIR/config.toml; give no CONFIG")
    if args.out is not None:
        raise UsageError("--resume DIR writes into DIR; give no --out")
    if args.preset is not None:
        raise UsageError("--preset and --resume exclude each other: a run continues with the "
                         "settings of its checkpoint")
    if args.force:
        raise UsageError("--force and --resume exclude each other: --force replaces a run, "
                         "--resume continues it")
    from . import run as run_mod
    cfg, saved = run_mod.prepare_resume(args.resume, args.set)
    return cfg, Path(args.resume), saved


def _error(err) -> int:
    """Report bad input as one line; exit code 2."""
    text = str(err).replace("\r", "\\r").replace("\n", "\\n")
    print(f"jsph: error: {text}", file=sys.stderr)
    return EXIT_USAGE


def run_command(args) -> int:
    from . import checkpoint, config as config_mod, io, run as run_mod
    bad_input = (UsageError, config_mod.ConfigError, checkpoint.ResumeError, io.OutputExistsError,
                 OSError)
    try:
        cfg, out, saved = _resumed(args) if args.resume is not None else _fresh(args)
    except bad_input as err:
        return _error(err)
    if saved is not None and run_mod.is_complete(cfg, saved):
        print(f"jsph: {out}/ is complete to t = {saved.time:.3f} s; nothing to do "
              "(--set time.t_end=... continues it)")
        return EXIT_OK
    if cfg.solver.dtype == "float64":
        import jax
        jax.config.update("jax_enable_x64", True)

    stop = _Stop()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = run_mod.run_to_directory(cfg, out, progress=not args.no_progress,
                                          should_stop=lambda: stop.signal,
                                          config_text=cfg.to_toml(), resume=saved)
    except checkpoint.ResumeError as err:  # checkpoint and config disagree; nothing written
        return _error(err)
    except KeyboardInterrupt:
        print(f"jsph: stopped at once by a second interrupt; {out}/ keeps the frames and "
              f"checkpoint of the last periodic write (jsph run --resume {out})", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    summary = result["summary"]
    print(f"jsph: wrote {out}/ ({summary['steps']} steps, t = {summary['t_end']:.3f} s, "
          f"wall {summary['wall_time_s']:.1f} s, compile {summary['compile_time_s']:.1f} s)")
    if summary["fault"] is not None:
        print(f"jsph: {summary['fault']}", file=sys.stderr)
        return EXIT_FAULT
    if not summary["completed"]:
        print(f"jsph: interrupted by {summary['stopped_by']} at t = {summary['t_end']:.3f} s; "
              f"continue with: jsph run --resume {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


def validate_command(args) -> int:
    """``jsph validate``: exit 0 if every target is met, 1 if one is not, 2 on bad input."""
    target = Path(args.target)
    if target.is_dir():
        if args.set or args.preset is not None:
            return _error(UsageError("--set and --preset apply only when validating a config "
                                     "file"))
        out = target
    else:
        args.config, args.resume = args.target, None
        code = run_command(args)
        if code not in (EXIT_OK,):
            return code
        out = Path(args.out) if args.out else Path("runs") / target.stem
    from . import diagnostics, run as run_mod
    try:
        rows = run_mod.validate_directory(out)
    except (FileNotFoundError, ValueError) as err:
        return _error(err)
    print(run_mod.format_table(rows))
    if any(r["quantity"].startswith("front") for r in rows):
        print(f"front: {diagnostics.FRONT_DEFINITION}")
    print(f"jsph: wrote {out}/validation.json and {out}/validation.png")
    return EXIT_OK if all(r["passed"] is not False for r in rows) else EXIT_FAULT


def _use_cpu_cores(n: int):
    """Before JAX starts: n CPU devices (one per core), so that a batch on a CPU is laid over
    every core. No effect on a GPU's devices; ignored once JAX has started."""
    import os

    import jax
    try:
        jax.config.update("jax_num_cpu_devices", max(1, min(n, os.cpu_count() or 1)))
    except RuntimeError:  # JAX already running (e.g. called from Python): keep its devices
        pass


def sweep_command(args) -> int:
    """``jsph sweep``: exit 0 if every member completed, 1 if one faulted, 2 on bad input."""
    from . import config as config_mod, io, run as run_mod
    try:
        values = {}
        for text in args.param:
            name, vals = parse_param(text)
            if name in values:
                raise UsageError(f"--param {name} given twice; give all its values in one")
            values[name] = vals
        if not values:
            raise UsageError("give at least one --param NAME=V1,V2,... (names: "
                             + ", ".join(_param_names()) + ")")
        if args.devices is not None and args.devices < 1:
            raise UsageError(f"--devices {args.devices}: must be >= 1")
        cfg = config_mod.load(args.config, args.set, preset=args.preset)
        from . import batch
        size = len(batch.member_configs(cfg, values)[0])
        out = Path(args.out) if args.out else Path("runs") / f"{Path(args.config).stem}_sweep"
        out = io.prepare_run_dir(out, force=args.force)
    except (UsageError, config_mod.ConfigError, io.OutputExistsError, OSError) as err:
        return _error(err)
    _use_cpu_cores(args.devices or size)
    import jax
    if cfg.solver.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    devices = jax.devices()[:args.devices] if args.devices else None
    try:
        result = run_mod.sweep_to_directory(cfg, values, out, progress=not args.no_progress,
                                            devices=devices)
    except config_mod.ConfigError as err:
        return _error(err)
    report = result["report"]
    bad = [m for m in report["members"] if not m["stable"]]
    print(f"jsph: wrote {out}/ ({len(report['members'])} members on {report['devices']} "
          f"device(s), wall {report['wall_time_s']:.1f} s, compile {report['compile_time_s']:.1f} s)")
    for m in bad:
        print(f"jsph: {m['status']}", file=sys.stderr)
    return EXIT_FAULT if bad else EXIT_OK


def calibrate_command(args) -> int:
    """``jsph calibrate``: exit 0 if the fit ran its iterations, 1 if a fault stopped it, 2 on
    bad input (nothing written)."""
    from . import config as config_mod, io, run as run_mod
    try:
        cfg = config_mod.load(args.config, args.set, preset=args.preset)
        config_mod.require_calibration(cfg)
        out = Path(args.out) if args.out else Path("runs") / f"{Path(args.config).stem}_calibrate"
        out = io.prepare_run_dir(out, force=args.force)
    except (UsageError, config_mod.ConfigError, io.OutputExistsError, OSError) as err:
        return _error(err)
    if cfg.solver.dtype == "float64":
        import jax
        jax.config.update("jax_enable_x64", True)
    try:
        result = run_mod.calibrate_to_directory(cfg, out, progress=not args.no_progress)
    except config_mod.ConfigError as err:
        return _error(err)
    report = result["report"]
    fitted = ", ".join(f"{n} = {v:.4g}" for n, v in report["fitted"].items())
    print(f"jsph: wrote {out}/ ({report['iterations']} iterations, {fitted}, loss "
          f"{report['loss_history'][0]:.3g} -> {report['loss_history'][-1]:.3g}, wall "
          f"{report['wall_time_s']:.1f} s, compile {report['compile_time_s']:.1f} s)")
    if report["status"] != "completed":
        print(f"jsph: the fit stopped: {report['status']}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def main(argv=None) -> int:
    try:
        args = _parser().parse_args(argv)
    except UsageError as err:
        return _error(err)
    if args.command == "validate":
        return validate_command(args)
    if args.command == "sweep":
        return sweep_command(args)
    if args.command == "calibrate":
        return calibrate_command(args)
    return run_command(args)


if __name__ == "__main__":
    sys.exit(main())
