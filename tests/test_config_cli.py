"""Config validation and the `jsph run` command line."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jsph
from jsph import config

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("text, field", [
    ("[physics]\nbeta = 1.5", "physics.beta"),
    ("[physics]\nbeta = 0.0", "physics.beta"),
    ("[scene]\ndx = -0.008", "scene.dx"),
    ("[physics]\nc = 0", "physics.c"),
    ("[time]\ncourant = 2.0", "time.courant"),
    ("[physics]\nkappa = \"big\"", "physics.kappa"),
    ("[physics]\nbeta_typo = 0.9", "physics.beta_typo"),
    ("[nosuch]\nx = 1", "nosuch"),
    ("[solver]\nsource = \"magic\"", "solver.source"),
    ("[scene]\ncolumn_width = 1.0\ntank_width = 0.5", "scene.column_width"),
    ("[solver]\nkappa_max = 1.1", "solver.kappa_max"),
    ("[solver]\nsoft_width = 0.0", "solver.soft_width"),
    ("[solver]\nskin = 0.05", "solver.skin"),
    ("[scene]\nwall_layers = 2", "scene.wall_layers"),
    ("[physics\nbeta = 0.9", "malformed TOML"),
])
def test_bad_config_names_the_field(text, field):
    with pytest.raises(config.ConfigError) as err:
        config.loads(text)
    message = str(err.value)
    assert field in message and "\n" not in message


@pytest.mark.parametrize("text, field, nearest", [
    ("[scene]\ncolumn_width = 0.146", "scene.column_width", "use 0.144 or 0.152"),
    ("[scene]\ncolumn_height = 0.292", "scene.column_height", "use 0.288 or 0.296"),
    ("[scene]\ndx = 0.016", "scene.tank_width", "use 0.576 or 0.592"),
    ("[scene]\nkind = \"hydrostatic\"\ndx = 0.03\ncolumn_height = 0.3\ntank_width = 0.3\n"
     "wall_height = 0.5", "scene.wall_height", "use 0.48 or 0.51"),
])
def test_a_scene_length_off_the_lattice_is_an_error(text, field, nearest):
    """The particles fill whole cells of dx: a length that is not a whole number of dx would
    build another scene than the one asked for (it used to be rounded, silently)."""
    with pytest.raises(config.ConfigError) as err:
        config.loads(text)
    message = str(err.value)
    assert field in message and "whole number" in message and nearest in message


def test_a_hydrostatic_tank_ignores_the_column_width():
    """The tank at rest fills the tank: its column_width (unused) need not fit the lattice."""
    cfg = config.loads("[scene]\nkind = \"hydrostatic\"\ndx = 0.03\ncolumn_width = 0.1\n"
                       "column_height = 0.3\ntank_width = 0.3\nwall_height = 0.51")
    assert cfg.scene.column_width == 0.1


def test_at_spacing_rounds_to_whole_cells_and_keeps_wall_probes_on_the_wall():
    """config.at_spacing, the named rounding of resolution studies: lengths to whole cells
    of the new dx, a probe on the right wall moved with it, the scene built as written."""
    from jsph import scenes
    buchner = config.load(ROOT / "configs" / "dam_break_buchner.toml")
    coarse = config.at_spacing(buchner, 0.035)
    s = coarse.scene
    assert s.dx == 0.035 and s.column_width == pytest.approx(1.19)  # 34 cells
    assert s.tank_width == pytest.approx(3.22) and s.wall_height == pytest.approx(2.03)
    assert all(p.position[0] == s.tank_width for p in coarse.probes)
    geometry = scenes.build(coarse).geometry
    assert geometry.column_width == pytest.approx(s.column_width)
    assert config.at_spacing(buchner, buchner.scene.dx) == buchner


@pytest.mark.parametrize("override", ["physics.beta", "beta=0.9", "physics.beta=", "a.b.c=1",
                                      "physics.beta=[1,"])
def test_bad_override_is_rejected(override):
    with pytest.raises(config.ConfigError):
        config.loads("", [override])


def test_override_and_resolved_config_roundtrip():
    cfg = config.loads("", ["physics.beta=0.9", "solver.source=divergence_free"])
    assert cfg.physics.beta == 0.9 and cfg.solver.source == "divergence_free"
    again = config.loads(cfg.to_toml())
    assert again == cfg


def test_a_preset_sets_its_keys_before_the_overrides():
    path = ROOT / "configs" / "dam_break.toml"
    default = jsph.load_config(path)
    fast = jsph.load_config(path, preset="fast")
    for text in config.PRESETS["fast"]:
        section, key, value = config.parse_override(text)
        assert getattr(getattr(fast, section), key) == value  # over the file's own value
        assert getattr(getattr(default, section), key) != value
    # everything else is the file's
    assert fast.scene == default.scene and fast.physics == default.physics
    # a --set of a preset's key wins over the preset
    mine = jsph.load_config(path, ["time.courant=0.3"], preset="fast")
    assert mine.time.courant == 0.3 and mine.solver.cg_tol == fast.solver.cg_tol
    with pytest.raises(config.ConfigError, match="'fastest'.*allowed: 'fast'"):
        jsph.load_config(path, preset="fastest")


def test_shipped_configs_load_and_their_resolved_form_roundtrips():
    for path in sorted((ROOT / "configs").glob("*.toml")):
        cfg = jsph.load_config(path)
        assert config.loads(cfg.to_toml()) == cfg, path.name  # [calibrate] tables included


def _jsph(*args, cwd):
    return subprocess.run([sys.executable, "-m", "jsph.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_cli_run_writes_every_output(tmp_path):
    out = tmp_path / "run"
    res = _jsph("run", str(ROOT / "configs" / "dam_break.toml"), "--out", str(out),
                "--set", "time.t_end=0.05", "--set", "output.snapshot_times=[0.0, 0.05]",
                "--no-progress", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    for name in ("config.toml", "summary.json", "frames.npz", "series.npz", "checkpoint.npz",
                 "snapshots.png", "front.png", "height.png", "diagnostics.png"):
        assert (out / name).is_file(), name
    assert len(list((out / "vtk").glob("frame_*.vtk"))) == 6
    summary = json.loads((out / "summary.json").read_text())
    for key in ("n_fluid", "n_sediment", "n_wall", "steps", "t_end", "compile_time_s",
                "wall_time_s", "cg_iterations_mean", "cg_iterations_max", "stable", "front",
                "column_height", "max_density_error"):
        assert key in summary, key
    assert summary["stable"] and summary["n_fluid"] == 648
    frames = np.load(out / "frames.npz")
    assert frames["position"].shape[0] == len(frames["t"]) == 6
    assert frames["kind"].shape == (frames["position"].shape[1],)
    np.testing.assert_allclose(frames["t"], np.arange(6) * 0.01, atol=1e-6)
    # the resolved config reproduces the run's settings, and names the scheme
    resolved = jsph.load_config(out / "config.toml")
    assert resolved.time.t_end == 0.05 and resolved.solver.scheme == "jsph"
    assert 'scheme = "jsph"' in (out / "config.toml").read_text()
    # an existing folder is not overwritten without --force
    again = _jsph("run", str(ROOT / "configs" / "dam_break.toml"), "--out", str(out),
                  "--set", "time.t_end=0.05", cwd=tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr


def test_cli_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path):
    out = tmp_path / "never"
    res = _jsph("run", str(ROOT / "configs" / "dam_break.toml"), "--out", str(out),
                "--set", "physics.beta=1.7", cwd=tmp_path)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "physics.beta" in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()
    missing = _jsph("run", str(tmp_path / "nope.toml"), cwd=tmp_path)
    assert missing.returncode == 2 and "not found" in missing.stderr


def test_cli_preset_is_applied_recorded_and_checked(tmp_path):
    out = tmp_path / "fast"
    res = _jsph("run", str(ROOT / "configs" / "dam_break.toml"), "--out", str(out),
                "--preset", "fast", "--set", "time.t_end=0.02", "--set", "output.vtk=false",
                "--set", "output.snapshot_times=[0.0]", "--no-progress", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    resolved = jsph.load_config(out / "config.toml")  # the run's own record of its settings
    assert resolved == jsph.load_config(
        ROOT / "configs" / "dam_break.toml",
        ["time.t_end=0.02", "output.vtk=false", "output.snapshot_times=[0.0]"], preset="fast")
    assert resolved.time.courant == 0.4
    bad = _jsph("run", str(ROOT / "configs" / "dam_break.toml"), "--out", str(tmp_path / "x"),
                "--preset", "turbo", cwd=tmp_path)
    assert bad.returncode == 2 and "preset 'turbo'" in bad.stderr and "'fast'" in bad.stderr
    assert not (tmp_path / "x").exists()
    resumed = _jsph("run", "--resume", str(out), "--preset", "fast", cwd=tmp_path)
    assert resumed.returncode == 2 and "--preset and --resume" in resumed.stderr


def test_sediment_run_writes_phase_plots(tmp_path):
    """A run with sediment also writes the snapshots coloured by phase and the sediment
    front against the water front (issue: sediment diagnostics); a water-only run does not."""
    from jsph import run as run_mod

    cfg = jsph.load_config(ROOT / "configs" / "dam_break_sediment.toml",
                           ["time.t_end=0.03", "output.snapshot_times=[0.0, 0.03]",
                            "output.vtk=false"])
    (tmp_path / "sed").mkdir()
    (tmp_path / "water").mkdir()
    run_mod.run_to_directory(cfg, tmp_path / "sed", progress=False)
    for name in ("snapshots_phase.png", "sediment.png"):
        assert (tmp_path / "sed" / name).stat().st_size > 10_000, name
    water = jsph.load_config(ROOT / "configs" / "dam_break.toml",
                             ["time.t_end=0.01", "output.vtk=false"])
    run_mod.run_to_directory(water, tmp_path / "water", progress=False)
    assert not (tmp_path / "water" / "snapshots_phase.png").exists()
