"""``checkpoint.npz``: everything needed to continue a run (``jsph run --resume DIR``).

:func:`jsph.run.run_to_directory` rewrites it atomically right after ``frames.npz`` (at
most every few seconds while frames arrive), at the end of a run and when it is
interrupted; after a numerical fault it holds the last good frame. Arrays:

* ``particles.<field>``: every :class:`~jsph.state.Particles` field, ``time`` [s] and
  ``step`` included, with the pressure [Pa] (the PPE warm start) and the acceleration
  [m/s^2] (the force criterion of the next time step);
* ``series.<name>``: the per-step diagnostics up to that state;
* ``capacity``, ``cell_capacity``, ``image_capacity``, ``side_capacity``,
  ``support_capacity``: the list
  allocation in use (:data:`jsph.rollout.ALLOCATION_FIELDS`), restored so that the
  continued run does the same arithmetic as one that was never stopped;
* ``reallocations [R, 6]``: (t [s], and the five sizes) of the re-allocations so far;
* ``n_frames``: how many frames of ``frames.npz`` belong to this state (later ones, from a
  run killed between two checkpoint writes, are dropped on resume);
* ``completed``, ``fault``, ``fault_message``, ``compile_time_s``, ``wall_time_s`` [s],
  ``resumed_at [k]`` (the times [s] the run was resumed from).
"""
from __future__ import annotations

import dataclasses
import zipfile
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from . import io
from .rollout import ALLOCATION_FIELDS, FRAME_KEYS, Trajectory
from .state import Particles

FORMAT = 3  # 2: the side-wall image list sizes; 3: the PPE row capacity


class ResumeError(ValueError):
    """A run folder that cannot be resumed (one line naming the folder or file)."""


def arrays(traj: Trajectory, *, n_frames: int, resumed_at=()) -> dict:
    """The checkpoint of ``traj.final`` (host copies) with the first ``n_frames`` frames."""
    out = {f"particles.{f.name}": np.asarray(getattr(traj.final, f.name))
           for f in dataclasses.fields(Particles)}
    out.update({f"series.{k}": np.asarray(v) for k, v in traj.series.items()})
    out.update({name: getattr(traj.static, name) for name in ALLOCATION_FIELDS})
    out.update(format=FORMAT,
               reallocations=np.asarray(traj.reallocations, float).reshape(
                   -1, 1 + len(ALLOCATION_FIELDS)),
               n_frames=n_frames, completed=traj.completed, fault=traj.fault,
               fault_message=traj.fault_message, compile_time_s=traj.compile_time_s,
               wall_time_s=traj.wall_time_s, resumed_at=np.asarray(resumed_at, float))
    return out


@dataclass(frozen=True)
class Saved:
    """A run folder's saved state: the checkpoint arrays and the frames they count."""
    arrays: dict
    frames: dict

    @property
    def time(self) -> float:
        """Simulated time of the state, s."""
        return float(self.arrays["particles.time"])

    @property
    def fault(self) -> int:
        return int(self.arrays["fault"])

    @property
    def fault_message(self) -> str:
        return str(self.arrays["fault_message"])

    @property
    def resumed_at(self) -> list:
        return [float(t) for t in self.arrays["resumed_at"]]

    def trajectory(self, scene) -> Trajectory:
        """The :class:`Trajectory` to continue (``simulate(..., history=...)``) in ``scene``,
        which must be the one the run was made with."""
        a = self.arrays
        particles = Particles(**{f.name: jnp.asarray(a[f"particles.{f.name}"])
                                 for f in dataclasses.fields(Particles)})
        if (particles.n != scene.static.n or particles.position.dtype != scene.particles.position.dtype
                or not np.array_equal(a["particles.kind"], np.asarray(scene.particles.kind))):
            raise ResumeError("checkpoint.npz does not match config.toml (other particles or "
                              "precision): the config was edited after the run")
        return Trajectory(
            frames=self.frames, final=particles,
            series={k.split(".", 1)[1]: v for k, v in a.items() if k.startswith("series.")},
            compile_time_s=float(a["compile_time_s"]), wall_time_s=float(a["wall_time_s"]),
            reallocations=[(float(r[0]), *(int(v) for v in r[1:])) for r in a["reallocations"]],
            static=scene.static.replace(**{name: int(a[name]) for name in ALLOCATION_FIELDS}))


def load(folder) -> Saved:
    """``folder/checkpoint.npz`` and the frames of ``folder/frames.npz`` it counts;
    :class:`ResumeError` if either is missing, unreadable or they disagree."""
    folder = Path(folder)
    where = f"--resume {str(folder)!r}"
    if not (folder / "checkpoint.npz").is_file():
        raise ResumeError(f"{where}: no checkpoint.npz there (not a jsph run folder)")
    try:
        saved = io.read_npz(folder / "checkpoint.npz")
        frames = io.read_npz(folder / "frames.npz")
        if int(saved["format"]) != FORMAT:
            raise ValueError(f"unknown checkpoint format {saved['format']}")
        n = int(saved["n_frames"])
        if len(frames["t"]) < n:
            raise ValueError(f"frames.npz has {len(frames['t'])} frames, the checkpoint counts {n}")
        frames = {k: frames[k][:n] for k in FRAME_KEYS} | {"kind": frames["kind"]}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
        raise ResumeError(f"{where}: cannot use its checkpoint ({err})") from None
    return Saved(arrays=saved, frames=frames)
