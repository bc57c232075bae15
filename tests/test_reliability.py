"""Reliability: a numerical fault stops a run with its last good state, an interrupted run
keeps every frame and ``jsph run --resume`` continues it to the result of a run that was
never stopped, and output files are never half-written or silently replaced.

The runs are the dam break at dx = 0.016 m (162 water particles), frames every 0.02 s.
"""
import dataclasses
import errno
import json
import math
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jsph
from jsph import io, rollout

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "configs" / "dam_break.toml")
SMALL = ["--set", "scene.dx=0.016", "--set", "scene.tank_width=0.576", "--set", "time.frame_interval=0.02", "--set", "output.vtk=false",
         "--set", "output.snapshot_times=[0.0, 0.2]", "--no-progress"]
T_END = 0.4  # s, the reference run


def folder_bytes(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory, jsph_run):
    """The run 0 - T_END in one go."""
    out = tmp_path_factory.mktemp("reference") / "run"
    code, err = jsph_run(CONFIG, "--out", str(out), *SMALL, "--set", f"time.t_end={T_END}")
    assert code == 0, err
    return out


def assert_same_run(expected: Path, got: Path) -> float:
    """Frames, per-step series and step count of two run folders agree (float32 round-off);
    returns the largest absolute difference of the frames."""
    fa, fb = io.read_npz(expected / "frames.npz"), io.read_npz(got / "frames.npz")
    assert fa["t"].shape == fb["t"].shape
    worst = 0.0
    for k in rollout.FRAME_KEYS:
        np.testing.assert_allclose(fb[k], fa[k], rtol=1e-5, atol=1e-6, err_msg=k)
        worst = max(worst, float(np.max(np.abs(fb[k] - fa[k]))))
    sa, sb = io.read_npz(expected / "series.npz"), io.read_npz(got / "series.npz")
    assert sa.keys() == sb.keys()
    for k in sa:
        np.testing.assert_allclose(sb[k], sa[k], rtol=1e-5, atol=1e-6, err_msg=k)
    summary = json.loads((got / "summary.json").read_text())
    assert summary["completed"] and summary["stopped_by"] is None and summary["fault"] is None
    assert summary["steps"] == json.loads((expected / "summary.json").read_text())["steps"]
    print(f"\nresumed run vs one run: max |difference| of the frames = {worst:g}")
    return worst


# ------------------------------------------------------------------ resume

def test_resume_after_a_shorter_run_equals_one_run(tmp_path, reference, jsph_run):
    out = tmp_path / "run"
    code, err = jsph_run(CONFIG, "--out", str(out), *SMALL, "--set", f"time.t_end={T_END / 2}")
    assert code == 0, err
    code, err = jsph_run("--resume", str(out), "--no-progress", "--set", f"time.t_end={T_END}")
    assert code == 0, err
    worst = assert_same_run(reference, out)
    if jax.default_backend() == "cpu":
        assert worst == 0.0  # bit for bit
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_at"] == pytest.approx([T_END / 2])
    assert jsph.load_config(out / "config.toml").time.t_end == T_END


def test_resume_refuses_what_would_break_the_run_and_writes_nothing(tmp_path, reference, jsph_run):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    before = folder_bytes(run)
    cases = [
        (["--set", "physics.beta=0.9"], "physics.beta cannot change on --resume"),
        (["--set", "time.frame_interval=0.01"], "time.frame_interval cannot change"),
        (["--set", "time.t_end=0.1"], "already at t = 0.4000 s"),
        (["--set", "time.t_end=-1"], "time.t_end = -1.0: must be in"),
        (["--force"], "--force and --resume exclude each other"),
        (["--out", str(tmp_path / "elsewhere")], "give no --out"),
        ([CONFIG], "give no CONFIG"),
    ]
    for extra, words in cases:
        code, err = jsph_run("--resume", str(run), *extra)
        assert code == 2 and err.startswith("jsph: error:") and err.count("\n") == 1, (extra, err)
        assert words in err, (extra, err)
    code, err = jsph_run("--resume", str(tmp_path / "nothing"))
    assert code == 2 and "no checkpoint.npz" in err
    # a complete run resumed to the same t_end: nothing to do, exit 0
    assert jsph_run("--resume", str(run), "--no-progress") == (0, "")
    assert folder_bytes(run) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def _wait_for_checkpoint_past_zero(path: Path, proc, timeout=300.0):
    """Block until ``path`` holds a state with t > 0 (the run is stepping)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if path.is_file() and float(io.read_npz(path)["particles.time"]) > 0:
            return
        time.sleep(0.02)
    raise AssertionError("no checkpoint past t = 0")


def test_sigint_keeps_every_frame_and_resume_completes(tmp_path, reference, jsph_run):
    """A real SIGINT to a ``jsph run`` process: exit 130, a summary marked incomplete, every
    frame so far readable; ``--resume`` then gives the run that was never interrupted."""
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "jsph.cli", "run", CONFIG, "--out", str(out),
                             *SMALL, "--set", "time.t_end=1.0"], cwd=tmp_path, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_for_checkpoint_past_zero(out / "checkpoint.npz", proc)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted by SIGINT" in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False and summary["stable"] is False
    assert summary["stopped_by"] == "SIGINT" and summary["fault"] is None
    assert 0 < summary["t_end"] < T_END and summary["t_requested"] == 1.0
    frames = io.read_npz(out / "frames.npz")
    n = len(frames["t"])
    assert n >= 2
    np.testing.assert_allclose(frames["t"], 0.02 * np.arange(n), atol=1e-6)
    expected = io.read_npz(reference / "frames.npz")
    for k in rollout.FRAME_KEYS:
        assert np.isfinite(frames[k]).all()
        np.testing.assert_allclose(frames[k], expected[k][:n], rtol=1e-5, atol=1e-6, err_msg=k)
    saved = io.read_npz(out / "checkpoint.npz")
    assert float(saved["particles.time"]) == pytest.approx(summary["t_end"], abs=1e-9)
    assert int(saved["n_frames"]) == n and not saved["completed"]
    code, err = jsph_run("--resume", str(out), "--no-progress", "--set", f"time.t_end={T_END}")
    assert code == 0, err
    assert_same_run(reference, out)


# ------------------------------------------------------------------ runtime faults

def test_numerical_fault_keeps_the_last_good_frame_and_is_not_resumed(tmp_path, jsph_run):
    """The seed method as written blows up before 0.2 s (NaN, or particles thrown more than
    half the skin in one step, depending on the wall treatment): exit 1, every frame finite,
    the checkpoint is the last good frame; --resume refuses."""
    out = tmp_path / "seed"
    code, err = jsph_run(str(ROOT / "configs" / "dam_break_seed.toml"), "--out", str(out),
                         "--set", "time.t_end=0.2", "--set", "time.frame_interval=0.02",
                         "--set", "output.vtk=false", "--set", "output.snapshot_times=[0.0]",
                         "--no-progress")
    assert code == 1 and "run stopped" in err, err
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["stable"] and not summary["completed"] and summary["stopped_by"] == "fault"
    assert "NaN" in summary["fault"] or "skin" in summary["fault"]
    frames = io.read_npz(out / "frames.npz")
    assert all(np.isfinite(frames[k]).all() for k in rollout.FRAME_KEYS)
    assert frames["t"][-1] < summary["t_end"] < frames["t"][-1] + 0.02
    saved = io.read_npz(out / "checkpoint.npz")
    assert int(saved["fault"]) & (rollout.FAULT_NONFINITE | rollout.FAULT_SKIN)
    assert int(saved["n_frames"]) == len(frames["t"])
    assert float(saved["particles.time"]) == pytest.approx(frames["t"][-1], abs=1e-7)
    np.testing.assert_array_equal(saved["particles.position"], frames["position"][-1])
    assert all(np.isfinite(saved[f"particles.{k}"]).all() for k in ("velocity", "pressure"))
    assert len(io.read_npz(out / "series.npz")["time"]) == summary["steps"]
    code, err = jsph_run("--resume", str(out), "--no-progress")
    assert code == 2 and "stopped on a fault" in err


def _scene(extra=""):
    return jsph.build_scene(jsph.loads_config(
        "[scene]\ndx = 0.016\ntank_width = 0.576\n[time]\nframe_interval = 0.002\n" + extra))


def test_particle_leaving_the_domain_is_a_fault_not_dropped():
    """A water particle put between the right wall and the edge of the binning grid, moving
    out at 4 m/s (scheme "seed": no kinematic wall guard, which would stop it)."""
    scene = _scene('[solver]\nscheme = "seed"\n')
    st, p = scene.static, scene.particles
    i = st.n_moving - 1
    x = 0.5 * (scene.geometry.tank_width + 3 * st.dx + st.domain_hi[0])
    p = p.replace(position=p.position.at[i].set([x, 0.4]), velocity=p.velocity.at[i].set([4.0, 0.0]))
    with pytest.raises(jsph.SimulationError) as err:
        jsph.simulate(dataclasses.replace(scene, particles=p), t_end=0.05, progress=False)
    assert err.value.fault & rollout.FAULT_DOMAIN and "left the domain" in str(err.value)
    traj = err.value.trajectory
    positions = np.stack(traj.frames["position"])
    assert positions.shape[1] == st.n and len(positions) >= 3 and np.isfinite(positions).all()
    last_good = np.asarray(traj.final.position)
    assert (last_good[:st.n_moving] < st.domain_hi).all() and last_good[i, 0] > x
    assert traj.stopped_by == "fault" and not traj.completed


def test_cg_iteration_cap_is_a_fault():
    """Each detector fires on a case built to trip it (the stability issue): a PPE that needs
    ~20 iterations at dx = 0.016 m, capped at 3."""
    scene = _scene("[solver]\ncg_maxiter = 3\n")
    _, traj = jsph.simulate(scene, t_end=0.01, progress=False, raise_on_fault=False)
    assert traj.fault & rollout.FAULT_CG and "CG did not converge" in traj.fault_message
    assert traj.steps == 0 and not traj.completed  # the faulty step is not kept


def test_nonfinite_state_inside_the_loop_is_a_fault():
    """A NaN that appears inside the compiled loop (the start-state check on the host would
    refuse one at t = 0): the chunk stops at that step with FAULT_NONFINITE, keeps the last
    finite state and takes no further step."""
    scene = _scene()
    st = scene.static
    p = scene.particles
    bad = p.replace(velocity=p.velocity.at[5].set(jnp.nan))
    chunk = jax.jit(rollout.chunk_function(st, 16))
    from jsph.step import phase_properties
    bad = phase_properties(bad, scene.params, st.fluid_mass, st.fluid_rest_density)
    new, _, count, fault = chunk(bad, scene.params, jnp.asarray(0.01, bad.position.dtype))
    assert int(fault) & rollout.FAULT_NONFINITE, rollout.describe_fault(int(fault))
    assert int(count) == 0 and float(new.time) == 0.0


def test_neighbour_list_past_its_hard_limit_is_a_fault():
    """The list re-allocates when it overflows (tests/test_dam_break.py) up to
    ``max_capacity``; a run that would need more stops with the overflow named."""
    scene = _scene("[solver]\nneighbor_capacity = 8\n")
    _, traj = jsph.simulate(scene, t_end=0.01, progress=False, raise_on_fault=False,
                            max_capacity=8)
    assert traj.fault & rollout.FAULT_OVERFLOW and "overflow" in traj.fault_message
    assert traj.steps == 0


@pytest.mark.parametrize("field, value", [("velocity", math.nan), ("pressure", math.inf),
                                          ("position", 50.0)])
def test_bad_start_state_is_refused(field, value):
    scene = _scene()
    p = scene.particles
    bad = p.replace(**{field: getattr(p, field).at[3].set(value)})
    with pytest.raises(ValueError, match="start state: .*particle 3"):
        jsph.simulate(scene, particles=bad, t_end=0.01, progress=False)


def test_walls_other_than_the_scene_counted_are_refused():
    """The side-wall image search has one row per side-wall particle
    (``Static.n_side_walls``, counted by the scene): a start state whose walls differ is
    refused with the field named, never run with images assigned to the wrong walls."""
    scene = _scene()
    p, m = scene.particles, scene.static.n_moving
    walls = np.asarray(p.position[m:])
    side = np.flatnonzero((walls[:, 0] < 0.0) & (walls[:, 1] > 0.0))[0]  # left wall, moved below the bed
    bad = p.replace(position=p.position.at[m + side, 1].set(-0.5 * scene.static.dx))
    with pytest.raises(ValueError, match="n_side_walls"):
        jsph.simulate(scene, particles=bad, t_end=0.01, progress=False)


def test_collapsing_time_step_is_a_fault_not_a_hang():
    """An absurd artificial-viscosity speed makes the viscous time step ~1e-31 s: without
    the check the run crawls for ever at t = 0."""
    scene = _scene("[solver]\nsound_speed = 1e30\n")
    _, traj = jsph.simulate(scene, t_end=0.01, progress=False, raise_on_fault=False)
    assert traj.fault & rollout.FAULT_DT and "time step collapsed" in traj.fault_message
    assert traj.steps == 0 and float(traj.final.time) == 0.0


# ------------------------------------------------------------------ output safety

class _DiskFull:
    """A file that takes half of what is written to it, then fails like a full disk."""

    def __init__(self, fh):
        self.fh = fh

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.fh.close()

    def write(self, data):
        self.fh.write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize("failure", ["disk full", "rename", "interrupt"])
def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch, failure):
    path = tmp_path / "summary.json"
    io.write_json(path, {"old": 1})
    real_fdopen = io.os.fdopen
    if failure == "disk full":
        monkeypatch.setattr(io.os, "fdopen", lambda fd, mode: _DiskFull(real_fdopen(fd, mode)))
    else:
        error = OSError(errno.EXDEV, "rename failed") if failure == "rename" else KeyboardInterrupt()

        def replace(src, dst):
            raise error
        monkeypatch.setattr(io.os, "replace", replace)
    with pytest.raises((OSError, KeyboardInterrupt)):
        io.write_json(path, {"new": 2})
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"old": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_existing_folder_needs_force_which_replaces_only_run_files(tmp_path, jsph_run):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    args = [CONFIG, "--out", str(out), *SMALL, "--set", "time.t_end=0.02", "--set", "output.vtk=true"]
    code, err = jsph_run(*args)
    assert code == 2 and "--force" in err and err.count("\n") == 1
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    # files of an earlier, longer run: none may survive as if the new run had written them
    (out / "vtk").mkdir()
    (out / "vtk" / "frame_0099.vtk").write_text("old")
    (out / "checkpoint.npz").write_text("old")
    code, err = jsph_run(*args, "--force")
    assert code == 0, err
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in (out / "vtk").iterdir()) == ["frame_0000.vtk", "frame_0001.vtk"]
    assert float(io.read_npz(out / "checkpoint.npz")["particles.time"]) == pytest.approx(0.02)


def test_float64_without_x64_is_an_error_not_float32():
    """Without jax_enable_x64 every float64 array silently becomes float32: asking for
    solver.dtype = "float64" then raises instead (an earlier float64 check ran in float32)."""
    import jax

    from jsph import config, scenes

    assert not jax.config.jax_enable_x64
    cfg = config.load(ROOT / "configs" / "dam_break.toml", ['solver.dtype="float64"'])
    with pytest.raises(config.ConfigError, match="jax_enable_x64"):
        scenes.build(cfg)


def test_float64_frames_are_reached_without_a_sliver_step():
    """The last step before a frame takes the whole remainder: in float64 a remainder of
    up to 1e-6 dt above the step limit used to be cut to the limit, leaving a ~1e-15 s
    step whose div(u*)/dt source blew the tank at rest up at t = 1.05 s."""
    import jax
    import jax.numpy as jnp

    from jsph import config, scenes
    from jsph.step import time_step

    with jax.enable_x64(True):
        cfg = config.load(ROOT / "configs" / "hydrostatic.toml", ['solver.dtype="float64"'])
        scene = scenes.build(cfg)  # at rest: the step limit is dt_max = 1e-3 s
        t_stop = 1.05
        for excess in (0.0, 1e-12, 1e-9, 5e-7):
            rest = 1e-3 * (1.0 + excess)
            p = scene.particles.replace(time=jnp.asarray(t_stop - rest, jnp.float64))
            dt = float(time_step(p, scene.params, scene.static, jnp.asarray(t_stop)))
            assert float(p.time) + dt == pytest.approx(t_stop, abs=1e-15), excess
        # a remainder clearly above the limit is split into equal steps
        p = scene.particles.replace(time=jnp.asarray(t_stop - 1.5e-3, jnp.float64))
        dt = float(time_step(p, scene.params, scene.static, jnp.asarray(t_stop)))
        assert dt == pytest.approx(0.75e-3, rel=1e-12)
