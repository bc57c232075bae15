"""Run directories: resolved config, frames.npz, summary.json, VTK frames.

Every file is written to a temporary name in the same folder and renamed into place
(``os.replace`` is atomic on POSIX), so a crash never leaves a half-written file.
``frames.npz`` is rewritten as frames arrive, so an interrupted run keeps every frame
written so far.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


#: the files a run writes into its folder (besides ``vtk/frame_XXXX.vtk``)
RUN_FILES = ("config.toml", "summary.json", "frames.npz", "series.npz", "checkpoint.npz",
             "snapshots.png", "front.png", "height.png", "diagnostics.png",
             "snapshots_phase.png", "sediment.png", "sweep.json", "sweep_fronts.png",
             "probes.csv", "probes.png")


class OutputExistsError(FileExistsError):
    """The output folder holds something and ``--force`` was not given."""


def revision(root) -> str | None:
    """The short commit of the git checkout at ``root`` (a benchmark records the code it
    measured), or None outside a checkout."""
    import subprocess
    try:
        return subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def cg_tol_note(used, config_path, root, because: str = "") -> str:
    """``", solver.cg_tol 1e-6"`` for a study's block: the tolerances ``used`` (any iterable
    of floats) its runs had, and the config's own (``config_path`` relative to ``root``) when
    it differs: a study measured before the default moved says the config "now has" it, one
    that chose its own says ``because``. Empty if none is known."""
    from . import config
    used = sorted(set(used))
    if not used:
        return ""

    def short(t):
        return f"{t:.0e}".replace("e-0", "e-")
    now = config.load(Path(root) / config_path).solver.cg_tol
    text = ", solver.cg_tol " + " / ".join(short(t) for t in used)
    if used == [now]:
        return text
    return text + (f" (`{config_path}` has {short(now)}, {because})" if because
                   else f" (`{config_path}` now has {short(now)})")


def atomic_write_bytes(path, data: bytes):
    """Write ``data`` to a temporary file next to ``path`` and rename it into place: ``path``
    is the old file or the new one, never a part; no temporary file is left on failure."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str):
    atomic_write_bytes(path, text.encode())


def replace_marker_block(text: str, name: str, body: str) -> str:
    """``text`` with the lines between ``<!-- name:start -->`` and ``<!-- name:end -->``
    replaced by ``body`` (how the scripts in benchmarks/ write the generated tables of the
    README and docs/). Raises ``ValueError`` if the block is missing."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in text or end not in text[text.find(start):]:
        raise ValueError(f"no {start} ... {end} block")
    return text[: text.index(start) + len(start)] + "\n" + body + text[text.index(end):]


def write_marker_block(path, name: str, body: str):
    """Rewrite the ``name`` block of the text file ``path`` (:func:`replace_marker_block`)."""
    path = Path(path)
    try:
        text = replace_marker_block(path.read_text(), name, body)
    except ValueError as err:
        raise SystemExit(f"{path}: {err}") from None
    atomic_write_text(path, text)


def refresh_block(json_path, doc, name: str, block, measure=None) -> str:
    """A benchmark's last two moves: store ``measure()`` (when given) as JSON at
    ``json_path``, then rewrite the block ``name`` of ``doc`` as ``block(result)`` from the
    stored JSON (so ``--render`` can redo the text without measuring). Returns the text."""
    json_path = Path(json_path)
    if measure is not None:
        json_path.write_text(json.dumps(_jsonable(measure()), indent=2) + "\n")
    text = block(json.loads(json_path.read_text()))
    write_marker_block(doc, name, text)
    return text


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def write_json(path, data: dict):
    atomic_write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")


def write_npz(path, arrays: dict):
    """``np.savez`` of ``arrays``, written atomically."""
    import io as _io
    buf = _io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def write_frames(path, frames: dict):
    """``frames.npz``: ``t [F]``, ``position [F,N,2]``, ``velocity [F,N,2]``, ``pressure [F,N]``,
    ``density [F,N]``, ``kind [N]``."""
    write_npz(path, {k: np.asarray(v) if k == "kind" else np.stack(v) if len(v) else np.zeros((0,))
                     for k, v in frames.items()})


def read_npz(path) -> dict:
    """Every array of an ``.npz`` file (``frames.npz``, ``series.npz``, ``checkpoint.npz``)."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def prepare_run_dir(path, *, force: bool = False) -> Path:
    """Create the output folder. An existing non-empty one needs ``force``, which removes the
    files of a previous run there (:data:`RUN_FILES` and ``vtk/frame_*.vtk``, nothing else),
    so that none of them (a checkpoint above all) can pass for the new run's."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputExistsError(f"--out {str(path)!r}: exists and is not a directory")
    if path.exists() and any(path.iterdir()):
        if not force:
            raise OutputExistsError(f"--out {str(path)!r}: folder exists and is not empty; "
                                    "use --force to overwrite or --resume to continue")
        for old in [path / name for name in RUN_FILES] + sorted(path.glob("vtk/frame_*.vtk")):
            old.unlink(missing_ok=True)
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_vtk(path, position, fields: dict):
    """Legacy-VTK polydata (ASCII) of particles: points + point-data scalars/vectors.

    Readable by ParaView (File > Open, 'Points' representation)."""
    position = np.asarray(position, float)
    n = len(position)
    lines = ["# vtk DataFile Version 3.0", "jsph particles", "ASCII", "DATASET POLYDATA",
             f"POINTS {n} float"]
    lines += [f"{x:.7g} {y:.7g} 0" for x, y in position]
    lines += [f"VERTICES {n} {2 * n}"] + [f"1 {i}" for i in range(n)]
    lines.append(f"POINT_DATA {n}")
    for name, value in fields.items():
        value = np.asarray(value)
        if value.ndim == 2:
            lines.append(f"VECTORS {name} float")
            lines += [f"{u:.7g} {v:.7g} 0" for u, v in value]
        else:
            kind = "int" if np.issubdtype(value.dtype, np.integer) else "float"
            lines += [f"SCALARS {name} {kind} 1", "LOOKUP_TABLE default"]
            lines += [f"{v:.7g}" if kind == "float" else str(int(v)) for v in value]
    atomic_write_text(path, "\n".join(lines) + "\n")
