"""Validation suite (docs/validation.md): the tank at rest against the exact hydrostatic state,
the dam break against Martin & Moyce (1952), volume and energy, ``jsph validate``.

Targets are those of the validation issue and live in :mod:`jsph.validation`. Targets the
method does not meet yet are asserted as strict xfails with the measured numbers: they
fail loudly the day they start passing, and they are never loosened to pass.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import simulate_config, wall_gap
from jsph import cli, config, rollout, run as run_mod, scenes, validation

ROOT = Path(__file__).resolve().parents[1]


def _rows_by_quantity(rows):
    return {r["quantity"]: r for r in rows}


def _hydrostatic_rows(scene, traj):
    return _rows_by_quantity(run_mod.validation_rows(scene, traj.stacked_frames(), traj.series))


@pytest.fixture(scope="module")
def tank_at_rest(simulate):
    scene, final, traj = simulate("hydrostatic.toml")
    assert traj.fault == 0, traj.fault_message
    return scene, final, traj, _hydrostatic_rows(scene, traj)


@pytest.mark.slow
@pytest.mark.ci
def test_hydrostatic_tank_pressure_and_surface(tank_at_rest):
    """2 s at dx = H/36: p against rho0 g (y_top - y) (L2 < 2 %, bottom row < 2 %); no
    interior particle decompressed below beta sigma0 at any step; the wall pressure alone
    keeps every particle out of the kinematic guard's band (0.25 dx from a wall plane);
    volume and energy kept."""
    scene, final, traj, rows = tank_at_rest
    assert rows["pressure L2 rel. error"]["mean"] < validation.HYDRO_PRESSURE_L2_TARGET
    assert rows["bottom-row pressure rel. error"]["mean"] < validation.HYDRO_BOTTOM_TARGET
    assert traj.series["n_interior_low_density"].max() == 0
    assert wall_gap(scene, traj) > 0.25 * scene.geometry.dx
    volume = traj.series["volume"]
    assert np.max(np.abs(volume / volume[0] - 1)) < 0.01
    energy = traj.series["kinetic_energy"] + traj.series["potential_energy"]
    assert energy.max() <= energy[0] * (1 + 1e-3)


@pytest.mark.slow
@pytest.mark.ci
def test_hydrostatic_tank_particles_stay_in_place(tank_at_rest):
    """T2: no particle moves more than 0.1 dx in 2 s (default scheme: image side
    walls, difference-form gradient in the interior). Measured: 0.08 dx (0.6 dx before)."""
    scene, _, traj, rows = tank_at_rest
    assert rows["max displacement / dx"]["mean"] < validation.HYDRO_DISPLACEMENT_TARGET


@pytest.mark.slow
@pytest.mark.ci
def test_hydrostatic_tank_speed(tank_at_rest):
    """T2: max |u| < 1e-3 sqrt(gH) after 0.5 s (measured 2.7e-4; 1.07e-3 while the
    particles next to the walls took the difference-form gradient: the bed-corner particle
    drifted towards the side wall, docs/method.md, "Changes to the seed method")."""
    scene, _, traj, rows = tank_at_rest
    assert rows[f"max |u|/sqrt(gH), t >= {validation.HYDRO_SETTLE_TIME:g} s"]["mean"] < validation.HYDRO_SPEED_TARGET


@pytest.mark.slow
@pytest.mark.ci
@pytest.mark.xfail(strict=True, reason=(
    "T2 wall distance: the lattice starts with the first fluid row exactly 0.5 dx from each "
    "wall plane, so any motion towards a wall breaks 'no particle closer than 0.5 dx'; the "
    "closest came to 0.49 dx (0.01 dx of motion; largest displacement 0.04 dx, within the "
    "0.1 dx target). docs/validation.md."))
def test_hydrostatic_tank_wall_distance(tank_at_rest):
    """T2: no fluid particle closer than 0.5 dx to a wall plane."""
    scene, _, traj, _ = tank_at_rest
    assert wall_gap(scene, traj) >= 0.5 * scene.geometry.dx


def test_exact_hydrostatic_pressure_is_layered():
    """Two layers on a lattice column: slope rho_f g above the interface, rho_s g below."""
    dx, g = 0.1, 9.81
    y = (np.arange(10)[::-1] + 0.5) * dx
    pos = np.stack([np.full(10, 0.05), y], axis=1)
    rho = np.where(y < 0.5, 2650.0, 1000.0)
    p = validation.hydrostatic_pressure_exact(pos, rho, dx, g)
    slope = -np.diff(p) / np.diff(y)
    np.testing.assert_allclose(slope[:4], 1000 * g)
    np.testing.assert_allclose(slope[-4:], 2650 * g)
    assert p[0] == 0.0


def test_fit_time_shift_recovers_a_known_lag():
    """A front equal to Table 2 shifted by dT = 0.2 is fitted back to 0.2 with ~0 error."""
    T_exp, Z_exp = validation.load("martin_moyce_table2")
    a, g = 0.144, 9.81
    T = np.linspace(0.3, 3.5, 400)
    Z = np.interp(T + 0.2, T_exp, Z_exp)
    t = T / np.sqrt(2 * g / a)
    shift, err = validation.fit_time_shift(t, Z * a, a)
    assert abs(shift - 0.2) < 0.0051 and err < 0.01


def test_front_difference_of_identical_fronts_is_zero():
    t = np.linspace(0, 0.3, 50)
    x = 0.144 + 2.0 * t
    assert validation.front_difference(t, x, t, x, 0.144) == 0.0
    assert validation.front_difference(t, 1.02 * x, t, x, 0.144) == pytest.approx(0.02)


def test_initial_pressure_field_is_the_potential_flow_solution():
    """validation.dam_break_initial_pressure satisfies its boundary conditions: P = 0 on
    the face and the top, dP/dx = 0 on the back wall, dP/dy = -rho g on the bed, and the
    face acceleration is -dP/dx / rho there."""
    a, H, e = 0.14, 0.284, 1e-7
    p = validation.dam_break_initial_pressure
    y = np.linspace(0.02, H, 9)
    assert np.max(np.abs(p(np.full(9, a), y, a, H))) < 1e-2          # Pa, of rho g H = 2786
    assert np.max(np.abs(p(np.linspace(0, a, 9), np.full(9, H), a, H))) < 1e-9
    assert abs((p(e, 0.1, a, H) - p(0.0, 0.1, a, H)) / e) < 0.1      # Pa/m, of rho g = 9810
    assert (p(0.05, e, a, H) - p(0.05, 0.0, a, H)) / e == pytest.approx(-9810.0, rel=1e-4)
    fd = -(p(a, 0.1, a, H) - p(a - e, 0.1, a, H)) / e / 1000.0
    assert validation.dam_break_face_acceleration(0.1, a, H) == pytest.approx(fd, rel=1e-2)


def _first_step(dx, overrides=()):
    """Dam-break column after its first step (dt = 1 ms): (L2 rel. error of the PPE pressure
    against the potential-flow solution with P = 0 on the face column and top row, mean
    horizontal acceleration / g of the upper half of the face, and its exact value)."""
    scene = scenes.build(config.load(ROOT / "configs" / "dam_break.toml",
                                     [f"scene.dx={dx!r}", *overrides]))
    final, traj = rollout.simulate(scene, t_end=1e-3, progress=False)
    assert traj.steps == 1
    m = scene.static.n_moving
    x, y = np.asarray(scene.particles.position[:m], float).T
    width, height = x.max(), y.max()
    exact = validation.dam_break_initial_pressure(x, y, width, height)
    p = np.asarray(final.pressure[:m], float)
    upper_face = (x > width - 0.1 * dx) & (y > 0.5 * height)
    accel = np.asarray(final.velocity[:m, 0], float)[upper_face] / float(final.time) / 9.81
    accel_exact = validation.dam_break_face_acceleration(y[upper_face], width, height) / 9.81
    return np.linalg.norm(p - exact) / np.linalg.norm(exact), accel.mean(), accel_exact.mean()


def test_first_step_pressure_matches_the_potential_flow_and_converges():
    """The PPE of the first step is the t = 0+ pressure of the released column: L2 error
    3.3 % at dx = 0.016, 2.0 % at 0.008 (1.1 % at 0.004, first order), and the upper face
    accelerates outward (0.07 g; exact 0.10 g). docs/method.md, "Pressure at the free surface"."""
    err_coarse, _, _ = _first_step(0.016)
    err, accel, accel_exact = _first_step(0.008)
    assert err < 0.03
    assert err < 0.75 * err_coarse
    assert 0.5 * accel_exact < accel < 1.5 * accel_exact


@pytest.fixture(scope="module")
def dam_break_run(dam_break_one_second):
    scene, final, traj = dam_break_one_second
    assert traj.fault == 0, traj.fault_message
    return scene, traj, run_mod.validation_rows(scene, traj.stacked_frames(), traj.series)


@pytest.mark.slow
@pytest.mark.ci
def test_dam_break_matches_martin_moyce_after_the_gate_lag(dam_break_run):
    """dx = 0.008: front within 3 % of Table 2 after the single time shift dT (fitted once at
    this resolution), column height within |dH| <= 0.03 of Table 6, energy never above
    E0 (1 + 1e-3)."""
    scene, traj, rows = dam_break_run
    shifted = next(r for r in rows if r["quantity"].startswith("front Z (dT"))
    assert shifted["points"] >= 10 and shifted["mean"] <= validation.FRONT_SHIFTED_MEAN_TARGET
    height = next(r for r in rows if r["dataset"] == "martin_moyce_table6")
    assert height["points"] >= 5 and height["mean"] <= validation.HEIGHT_MEAN_TARGET
    s = traj.series
    energy = s["kinetic_energy"] + s["potential_energy"]
    assert energy.max() <= energy[0] * (1 + 1e-3)
    # the volume is kept to within 2 % (the 1 % target: next test)
    assert np.max(np.abs(s["volume"] / s["volume"][0] - 1)) < 0.02


@pytest.mark.slow
@pytest.mark.ci
@pytest.mark.xfail(strict=True, reason=(
    "volume within 1 % to 1 s at dx = 0.008: the largest drift is -1.06 % at 0.49 s, the "
    "run-up at the right wall, compressing the particles within 2 dx of the walls by 1.1 % "
    "(0.3 % deeper in). The volume is the mean number density of the particles with a "
    "complete kernel support; the earlier mean also took the rows under the surface, low by "
    "truncation, which hid this (0.74 %). docs/validation.md."))
def test_dam_break_volume_within_one_percent(dam_break_run):
    s = dam_break_run[1].series
    assert np.max(np.abs(s["volume"] / s["volume"][0] - 1)) < 0.01


@pytest.mark.slow
@pytest.mark.ci
@pytest.mark.xfail(strict=True, reason=(
    "raw front vs Table 2 at dx = 0.008 is 7.4 % mean / 12.9 % max (targets 7 % / 10 %): the "
    "simulated front leads the experiment's gate-removal lag; dT = 0.145 brings it to 1.5 %. docs/validation.md."))
def test_dam_break_raw_front_targets(dam_break_run):
    rows = [r for r in dam_break_run[2] if r["quantity"] == "front Z (raw)"
            and r["dataset"] == "martin_moyce_table2"]
    assert all(r["passed"] for r in rows)


def test_validate_command_on_a_run_folder(tmp_path, capsys):
    """``jsph validate CONFIG`` runs, prints the table, writes validation.json/png; the
    exit code says whether every target passed; a folder is re-validated without a run."""
    out = tmp_path / "db"
    args = ["validate", str(ROOT / "configs" / "dam_break.toml"), "--out", str(out), "--no-progress",
            "--set", "scene.dx=0.016", "--set", "time.t_end=0.3", "--set", "output.vtk=false"]
    code = cli.main(args)
    report = json.loads((out / "validation.json").read_text())
    assert code == (0 if report["passed"] else 1)
    assert (out / "validation.png").stat().st_size > 0
    names = {r["dataset"] for r in report["rows"]}
    assert {"martin_moyce_table2", "martin_moyce_table6", "koshizuka_oka_front"} <= names
    assert "3 moving neighbours" in report["front_definition"]
    text = capsys.readouterr().out
    assert "martin_moyce_table2" in text and "front Z (raw)" in text
    assert cli.main(["validate", str(out)]) == code
    assert cli.main(["validate", str(tmp_path / "missing")]) == cli.EXIT_USAGE


def test_summary_has_the_run_diagnostics(tmp_path):
    """summary.json carries front, column height, volume, energy, interior flags and CG
    iterations per frame."""
    cfg = config.load(ROOT / "configs" / "dam_break.toml",
                      ["scene.dx=0.016", "time.t_end=0.1", "time.frame_interval=0.05", "output.vtk=false"])
    result = run_mod.run_to_directory(cfg, tmp_path, progress=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("front", "column_height", "volume_relative", "energy_relative"):
        assert len(summary[key]) == 3, key  # at t = 0 and at each frame
    for key in ("interior_free_surface", "cg_iterations"):
        assert len(summary[key]) == 2, key  # the max over the steps of each frame interval
        assert all(v is not None for _, v in summary[key])
    assert summary["volume_relative"][0] == [0.0, 1.0]
    assert abs(summary["volume_relative"][-1][1] - 1) < 0.01
    assert summary["energy_relative"][-1][1] <= 1 + 1e-3
    assert summary["volume_drift_max"] == pytest.approx(
        np.max(np.abs(result["trajectory"].series["volume"] / result["trajectory"].series["volume"][0] - 1)))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "dx = 0.004: raw front 10.7 % / 16.1 % (targets 7 % / 10 %; 3.1 % after dT = 0.145, target "
    "3 %), and the front differs from dx = 0.008 by 3.4 % (target 3 %; 6.2 % between 0.016 "
    "and 0.008, so the difference shrinks). Refinement moves the front further ahead of the "
    "experiment; most of the 3.4 % is built before T = 0.6 at the toe, where the exact "
    "acceleration diverges like ln(1/y). docs/validation.md."))
def test_dam_break_dx_0004_front_and_convergence():
    _, _, fine = simulate_config("dam_break.toml", ["scene.dx=0.004", "time.frame_interval=0.01"], t_end=0.4)
    _, _, coarse = simulate_config("dam_break.toml", ["time.frame_interval=0.01"], t_end=0.4)
    a = 0.144
    f, c = fine.series, coarse.series
    rows = validation.dam_break_report(f["time"], f["front"], f["column_height"], a)
    assert all(r["passed"] for r in rows if r["dataset"] == "martin_moyce_table2")
    assert validation.front_difference(c["time"], c["front"], f["time"], f["front"], a) <= 0.03
