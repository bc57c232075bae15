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

from conftest import load_benchmark, wall_gap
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
def test_hydrostatic_tank_keeps_its_state(tank_at_rest):
    """2 s at dx = H/36: no interior particle decompressed below beta sigma0 at any step; the
    wall pressure alone keeps every particle out of the kinematic guard's band (0.25 dx from
    a wall plane); volume and energy kept."""
    scene, final, traj, rows = tank_at_rest
    assert traj.series["n_interior_low_density"].max() == 0
    assert wall_gap(scene, traj) > 0.25 * scene.geometry.dx
    volume = traj.series["volume"]
    assert np.max(np.abs(volume / volume[0] - 1)) < 0.01
    energy = traj.series["kinetic_energy"] + traj.series["potential_energy"]
    assert energy.max() <= energy[0] * (1 + 1e-3)


@pytest.mark.slow
@pytest.mark.ci
def test_hydrostatic_tank_pressure_against_the_physical_surface(tank_at_rest):
    """The tank at rest against rho0 g (H - y), H the water's depth (its surface half a
    spacing above the top particle row): L2 < 1.5 % at H/36 (measured 0.017 % at 2 s; 3.3 %
    while the PPE put P = 0 on the top row itself). docs/validation.md."""
    assert tank_at_rest[3]["pressure L2 rel. error"]["mean"] < validation.HYDRO_PRESSURE_L2_TARGET


@pytest.mark.slow
@pytest.mark.ci
def test_hydrostatic_tank_bed_pressure(tank_at_rest):
    """The bed row within 2 % of rho0 g (H - y) (measured 0.014 %; 2.4 % low with P = 0 on
    the top row)."""
    assert tank_at_rest[3]["bottom-row pressure rel. error"]["mean"] < validation.HYDRO_BOTTOM_TARGET


@pytest.mark.slow
def test_tank_pressure_converges_to_the_physical_surface():
    """The tank at rest at H/18 and H/36 to 1 s (benchmarks/validation_report.py's
    tank-convergence): against the physical surface the pressure L2 is below 0.1 % at both
    and falls with dx (measured 0.024 % -> 0.016 %; 5.7 % -> 3.3 % with P = 0 on the top
    row), and the bulk pressure slope is rho g to 2e-3 at both (measured 0.9999; the gradient
    is normalised by the lattice moment M of the kernel, without which the water settled at
    rho g / M = 0.9896 rho g). The 2e-4 that is left is a bulk-slope error of 1e-4 that
    float64 with cg_tol 1e-10 reproduces to two digits: the scheme's, not round-off's."""
    runs = load_benchmark("validation_report").tank_convergence(depths=(18, 36))["runs"]
    coarse, fine = runs
    assert coarse["fault"] is None and fine["fault"] is None
    assert fine["l2"] < coarse["l2"] < 1e-3
    for run in runs:
        assert abs(run["slope"] - 1.0) < 2e-3


def test_first_step_of_the_tank_is_hydrostatic_to_the_physical_surface():
    """One step of the tank at rest (H/18) from the lattice: the PPE alone, before any particle
    moves, gives rho0 g (H - y) with H half a spacing above the top row (L2 < 0.2 %,
    measured 0.008 %; 4 % when the PPE weights used the predicted densities, whose truncation
    made the one-row-in neighbours read 0.4 rho g dx low; docs/method.md, "The physical free
    surface"; 2 % while the normal of the corner particles took in the side wall above the
    water), and the top row itself rho0 g dx / 2 within 2 %."""
    cfg = config.load(ROOT / "configs" / "hydrostatic.toml", [])
    scene = scenes.build(config.at_spacing(cfg, 1.0 / 18))
    final, traj = rollout.simulate(scene, t_end=1e-3, progress=False)
    assert traj.steps == 1
    m, dx = scene.static.n_moving, scene.geometry.dx
    pos = np.asarray(scene.particles.position[:m], float)
    exact = validation.hydrostatic_pressure_exact(
        pos, np.asarray(scene.particles.rest_density[:m], float), dx, 9.81)
    p = np.asarray(final.pressure[:m], float)
    assert np.linalg.norm(p - exact) / np.linalg.norm(exact) < 0.002
    top = pos[:, 1] > pos[:, 1].max() - 0.1 * dx
    np.testing.assert_allclose(p[top], 1000.0 * 9.81 * dx / 2, rtol=0.02)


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
    "closest came to 0.498 dx (largest displacement 0.016 dx, within the 0.1 dx target). "
    "docs/validation.md."))
def test_hydrostatic_tank_wall_distance(tank_at_rest):
    """T2: no fluid particle closer than 0.5 dx to a wall plane."""
    scene, _, traj, _ = tank_at_rest
    assert wall_gap(scene, traj) >= 0.5 * scene.geometry.dx


def test_ritter_moves_the_released_water_downstream_and_meets_its_front():
    """Ritter's dry-bed solution: the water found downstream of the dam is the water gone
    from behind it; at the dam h = 4/9 of the depth and u = 2/3 sqrt(g depth) at any t; the
    depth falls to zero and u rises to 2 sqrt(g depth) at the front x = 2 t sqrt(g depth)."""
    depth, g = 0.6, 9.81
    c0 = np.sqrt(g * depth)
    x = np.linspace(-3.0, 4.0, 700001)
    for t in (0.1, 0.4):
        h, u = validation.ritter(x, t, depth, 0.0, g)
        step = x[1] - x[0]  # uniform grid: sums are the integrals
        gained = np.sum(np.where(x > 0, h, 0.0)) * step
        lost = np.sum(np.where(x <= 0, depth - h, 0.0)) * step
        assert gained == pytest.approx(lost, rel=1e-4)
        h0, u0 = validation.ritter(0.0, t, depth, 0.0, g)
        assert h0 == pytest.approx(4 * depth / 9) and u0 == pytest.approx(2 * c0 / 3)
        hf, uf = validation.ritter(2 * t * c0 * (1 - 1e-6), t, depth, 0.0, g)
        assert hf < 1e-9 and uf == pytest.approx(2 * c0, rel=1e-5)
        assert validation.ritter(2 * t * c0 * 1.001, t, depth, 0.0, g)[0] == 0.0


def test_exact_hydrostatic_pressure_is_layered():
    """Two layers on a lattice column: slope rho_f g above the interface, rho_s g below,
    and zero at the water's physical surface, half a spacing above the top particle."""
    dx, g = 0.1, 9.81
    y = (np.arange(10)[::-1] + 0.5) * dx
    pos = np.stack([np.full(10, 0.05), y], axis=1)
    rho = np.where(y < 0.5, 2650.0, 1000.0)
    p = validation.hydrostatic_pressure_exact(pos, rho, dx, g)
    slope = -np.diff(p) / np.diff(y)
    np.testing.assert_allclose(slope[:4], 1000 * g)
    np.testing.assert_allclose(slope[-4:], 2650 * g)
    assert p[0] == pytest.approx(1000 * g * 0.5 * dx)


def test_aligning_at_the_experiments_origin_removes_a_lag_but_not_a_slower_front():
    """Table 2's front delayed by 0.2 in T is off raw, and aligned where it crosses Z = 1.44
    at T = 1.19 it is Table 2 again (to interpolation) with the same speed as the front on
    time; a front 5 % slower stays off after the alignment, and its speed is 5 % lower."""
    T_exp, Z_exp = validation.load("martin_moyce_table2")
    a, g = 0.144, 9.81
    T = np.linspace(0.0, 3.5, 701)
    t = T / np.sqrt(2 * g / a)
    late = np.interp(T - 0.2, T_exp, Z_exp, left=1.0)
    raw = validation.front_error(t, late * a, a)
    aligned = validation.aligned_front_error(t, late * a, a)
    assert raw["mean"] > 0.05 and aligned["mean"] < 0.005
    assert aligned["shift"] == pytest.approx(-0.2, abs=0.01)
    on_time = validation.front_speed(*validation.dimensionless_front(
        t, np.interp(T, T_exp, Z_exp, left=1.0) * a, a, g))
    assert validation.front_speed_error(t, late * a, a)["simulated"] == pytest.approx(
        on_time, rel=1e-3)
    slow = np.interp(0.95 * (T - 1.19) + 1.19, T_exp, Z_exp, left=1.0)
    assert validation.aligned_front_error(t, slow * a, a)["max"] > 0.02
    assert validation.front_speed_error(t, slow * a, a)["simulated"] == pytest.approx(
        0.95 * on_time, rel=0.01)


def test_front_speed_benchmark_measures_the_energy_lost_and_restores_the_walls():
    """benchmarks/front_speed.py: the energy lost by T = 2.5 as a share of the potential
    energy released by then (0 when kinetic energy gains what potential energy loses, 1/2 when
    half of it is gained), and a patched wall model that is the replacement inside the block
    and the solver's own after it."""
    import jax.numpy as jnp
    from jsph.physics import walls
    front_speed = load_benchmark("front_speed")
    a, g = 0.144, 9.81
    t = np.linspace(0.0, 0.3, 301)
    released = 5.0 * t**2
    series = dict(time=t, potential_energy=10.0 - released, kinetic_energy=released)
    assert front_speed.dissipated(series, a, gravity=g) == pytest.approx(0.0, abs=1e-12)
    series["kinetic_energy"] = 0.5 * released
    assert front_speed.dissipated(series, a, gravity=g) == pytest.approx(0.5, rel=1e-9)
    jump, guard = walls.bed_lid_jump, walls.guard
    velocity = jnp.array([[0.0, -1.0]])
    with front_speed.patched("guard"):
        assert walls.guard(jnp.array([[0.1, 0.0001]]), velocity, (0.0, 1.0, 0.0, 1.0), 0.01) \
            is velocity
    with front_speed.patched("jump"):
        assert walls.bed_lid_jump is not jump
    assert (walls.bed_lid_jump, walls.guard) == (jump, guard)


def test_dam_break_report_scores_the_front_only_at_the_resolution_its_targets_are_for():
    """Coarser than FRONT_TARGET_DX the front rows are reported (passed None), the column
    height is scored at every dx; no row carries a fitted time shift."""
    T_exp, Z_exp = validation.load("martin_moyce_table2")
    a, g = 0.144, 9.81
    T = np.linspace(0.0, 3.5, 701)
    t = T / np.sqrt(2 * g / a)
    x = np.interp(T, T_exp, Z_exp, left=1.0) * a
    h = np.full_like(t, 2 * a)
    scored = validation.dam_break_report(t, x, h, a, gravity=g)
    reported = validation.dam_break_report(t, x, h, a, gravity=g, targets=False)
    fronts = [r for r in reported if r["quantity"].startswith("front")]
    assert fronts and all(r["passed"] is None for r in fronts)
    aligned = [r for r in scored if r["quantity"].startswith("front Z (aligned")]
    assert len(aligned) == 2 and all(r["passed"] for r in aligned)
    speed = next(r for r in scored if r["quantity"].startswith("front speed"))
    assert speed["passed"] and speed["simulated"] > 0
    height = [r for r in reported if r["quantity"] == "column height H"]
    assert height and all(r["passed"] is not None for r in height)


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
    against the potential-flow solution of the physical column, whose face and top lie half
    a spacing outside the face column and the top row, mean horizontal acceleration / g of
    the upper half of the face column, and the exact value at the face)."""
    scene = scenes.build(config.at_spacing(config.load(ROOT / "configs" / "dam_break.toml",
                                                       list(overrides)), dx))
    final, traj = rollout.simulate(scene, t_end=1e-3, progress=False)
    assert traj.steps == 1
    m = scene.static.n_moving
    x, y = np.asarray(scene.particles.position[:m], float).T
    width, height = x.max() + 0.5 * dx, y.max() + 0.5 * dx
    exact = validation.dam_break_initial_pressure(x, y, width, height)
    p = np.asarray(final.pressure[:m], float)
    upper_face = (x > x.max() - 0.1 * dx) & (y > 0.5 * height)
    accel = np.asarray(final.velocity[:m, 0], float)[upper_face] / float(final.time) / 9.81
    accel_exact = validation.dam_break_face_acceleration(y[upper_face], width, height) / 9.81
    return np.linalg.norm(p - exact) / np.linalg.norm(exact), accel.mean(), accel_exact.mean()


def test_first_step_pressure_matches_the_potential_flow_and_converges():
    """The PPE of the first step is the t = 0+ pressure of the released column: L2 error
    3.6 % at dx = 0.016, 1.9 % at 0.008 (1.0 % at 0.004, first order), and the upper face
    accelerates outward at the exact rate within 10 % (0.108 g; exact 0.106 g; 0.075 g
    while the PPE put P = 0 on the face column itself). docs/method.md, "The physical free
    surface"."""
    err_coarse, _, _ = _first_step(0.016)
    err, accel, accel_exact = _first_step(0.008)
    assert err < 0.025
    assert err < 0.6 * err_coarse
    assert abs(accel / accel_exact - 1.0) < 0.1


@pytest.fixture(scope="module")
def dam_break_run(dam_break_one_second):
    scene, final, traj = dam_break_one_second
    assert traj.fault == 0, traj.fault_message
    return scene, traj, run_mod.validation_rows(scene, traj.stacked_frames(), traj.series)


@pytest.mark.slow
@pytest.mark.ci
def test_dam_break_column_height_energy_and_volume_at_dx_0008(dam_break_run):
    """dx = 0.008 to 1 s: column height within |dH| <= 0.03 of Table 6, energy never above
    E0 (1 + 1e-3), volume within a 2 % guard (the 1 % target: next test); the front rows are
    reported, not scored, at a dx coarser than the front targets are set for."""
    scene, traj, rows = dam_break_run
    height = next(r for r in rows if r["dataset"] == "martin_moyce_table6")
    assert height["points"] >= 5 and height["mean"] <= validation.HEIGHT_MEAN_TARGET
    fronts = [r for r in rows if r["quantity"].startswith("front")]
    assert len(fronts) >= 4 and all(r["passed"] is None for r in fronts)
    s = traj.series
    energy = s["kinetic_energy"] + s["potential_energy"]
    assert energy.max() <= energy[0] * (1 + 1e-3)
    assert np.max(np.abs(s["volume"] / s["volume"][0] - 1)) < 0.02


@pytest.mark.slow
@pytest.mark.ci
def test_dam_break_volume_within_one_percent(dam_break_run):
    """Volume within 1 % to 1 s at dx = 0.008 (measured 0.73 % at t = 0.71 s since the default
    cg_tol is 1e-4, 17f3ef9; at 1e-6 it was 1.40 % at 0.99 s, the air the plunging wave traps;
    -0.998 % at 0.49 s before the density term relaxed in tau, 18531ab). The volume is the
    mean number density of the particles with a complete kernel support."""
    s = dam_break_run[1].series
    assert np.max(np.abs(s["volume"] / s["volume"][0] - 1)) < 0.01


def test_validate_command_on_a_run_folder(tmp_path, capsys):
    """``jsph validate CONFIG`` runs, prints the table, writes validation.json/png; the
    exit code says whether every target passed; a folder is re-validated without a run."""
    out = tmp_path / "db"
    args = ["validate", str(ROOT / "configs" / "dam_break.toml"), "--out", str(out), "--no-progress",
            "--set", "scene.dx=0.016", "--set", "scene.tank_width=0.576", "--set", "time.t_end=0.3", "--set", "output.vtk=false"]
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
                      ["scene.dx=0.016", "scene.tank_width=0.576", "time.t_end=0.1", "time.frame_interval=0.05", "output.vtk=false"])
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


@pytest.fixture(scope="module")
def ladder_rungs():
    """dx = 0.008 and 0.004 on the resolution ladder's one geometry to 0.4 s:
    {dx: (a, series)}."""
    ladder = load_benchmark("resolution_ladder")
    out = {}
    for dx in (0.008, 0.004):
        scene = scenes.build(config.load(ROOT / "configs" / "dam_break.toml",
                                         ladder.overrides(dx, 0.4)))
        _, traj = rollout.simulate(scene, progress=False, raise_on_fault=False)
        assert traj.fault == 0, traj.fault_message
        out[dx] = scene.geometry.column_width, traj.series
    return out


def _front_row(rungs, dx, prefix, key="mean"):
    """The row of :func:`jsph.validation.dam_break_report` at ``dx`` whose quantity starts
    with ``prefix`` and whose target is on ``key`` (the Table 2 and Table 6 rows)."""
    a, s = rungs[dx]
    rows = validation.dam_break_report(s["time"], s["front"], s["column_height"], a)
    return next(r for r in rows if r["quantity"].startswith(prefix)
                and r["target"].startswith(key))


@pytest.mark.slow
def test_dam_break_dx_0004_column_height(ladder_rungs):
    row = _front_row(ladder_rungs, 0.004, "column height H")
    assert row["points"] >= 5 and row["passed"]


def _missed(prefix, key, reason):
    return pytest.param(prefix, key, marks=pytest.mark.xfail(strict=True, reason=reason),
                        id=f"{prefix.split(' (')[0]}-{key}")


@pytest.mark.slow
@pytest.mark.parametrize("prefix, key", [
    _missed("front Z (aligned", "mean",
            "dx = 0.004, aligned at Z = 1.44: mean 2.7 % (target 2 %; 2.4 % at 0.008, 2.2 % at "
            "0.016). The front is slower than the experiment's; docs/validation.md."),
    _missed("front Z (aligned", "max",
            "dx = 0.004, aligned at Z = 1.44: max 4.6 % (target 4 %; 4.1 % at 0.008). "
            "docs/validation.md."),
    _missed("front speed", "mean",
            "dx = 0.004: front speed dZ/dT 1.208 against Table 2's 1.281, -5.7 % (target 3 %; "
            "-6.0 % at 0.008, -6.3 % at 0.016). docs/validation.md, 'Why the front is slow'."),
])
def test_dam_break_dx_0004_front_targets(ladder_rungs, prefix, key):
    """One assertion per front target at dx = 0.004 on the ladder's geometry."""
    assert _front_row(ladder_rungs, 0.004, prefix, key)["passed"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "from dx = 0.008 to 0.004 the aligned error rises, 2.4 -> 2.7 % (2.2 % at 0.016), while "
    "the speed error falls, -6.0 -> -5.7 % (-6.3 % at 0.016): the aligned error does not "
    "shrink with dx. docs/validation.md, 'Why the front is slow'."))
def test_dam_break_front_errors_fall_under_refinement(ladder_rungs):
    """From dx = 0.008 to 0.004 on one geometry the aligned error and the speed error both
    fall."""
    for prefix in ("front Z (aligned", "front speed"):
        coarse = abs(_front_row(ladder_rungs, 0.008, prefix)["mean"])
        fine = abs(_front_row(ladder_rungs, 0.004, prefix)["mean"])
        assert fine < coarse, prefix


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "the fronts at dx = 0.008 and 0.004 differ by 3.6 % (max |dZ|/Z over T in [0, 3], target "
    "3 %; 5.1 % between 0.016 and 0.008, so the difference shrinks). Most of it is built before "
    "T = 0.6 at the toe, where the exact acceleration diverges like ln(1/y). docs/validation.md."))
def test_dam_break_fronts_converge_under_refinement(ladder_rungs):
    (a, coarse), (_, fine) = ladder_rungs[0.008], ladder_rungs[0.004]
    assert validation.front_difference(coarse["time"], coarse["front"], fine["time"],
                                       fine["front"], a) <= 0.03


@pytest.fixture(scope="module")
def buchner_h80():
    """The Buchner (2002) set-up at H/dx = 80 (12,800 particles) to t = 1.3 s, T = 5.3, past
    every scored window (the noise's running mean reaches T = 5.1): the rows of
    :func:`jsph.validation.buchner_report` by quantity. About 25 min on 2 cores."""
    run = load_benchmark("impact_pressure").run(80, 1.3)
    assert run["completed"] and run["fault"] is None, run["fault"]
    return _rows_by_quantity(run["rows"])


def _buchner(quantity, reason=None):
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(quantity, marks=marks, id=quantity.split(",")[0].replace(" ", "-"))


@pytest.mark.slow
@pytest.mark.parametrize("quantity", [
    _buchner("P1 first arrival T (P > 0.3)",
             "H/dx = 80: P1 crosses 0.3 rho g H at T = 3.278, the experiment at 2.573 (+0.70, "
             "target 0.05; 2.962 at H/dx = 40): the signal starts on time and rises slowly "
             "(2.646 before 1561511, when the wall-lattice pulses crossed the level first). "
             "docs/validation.md, 'Why the lower sensor reads low in the run-up'."),
    _buchner("P1 plateau mean, T in [3.5, 5]",
             "H/dx = 80: plateau 0.376 rho g H against the experiment's 0.543 (-31 %, target "
             "10 %; 0.362 at H/dx = 40). docs/validation.md, 'Why the lower sensor reads low'."),
    _buchner("P1 peak after T = 3"),
    _buchner("P1 noise, T in [3, 5]"),
])
def test_buchner_lower_sensor_targets_at_h_over_dx_80(buchner_h80, quantity):
    """One assertion per target of the impact pressure at P1 (the validation issue's):
    arrival within 0.05 in T, plateau within 10 %, no sample after T = 3 above twice the
    experiment's peak, noise <= 0.05 rho g H."""
    row = buchner_h80[quantity]
    assert row["passed"] is True, row


def test_impact_noise_spectrum_finds_an_oscillation_and_not_a_ramp():
    """The frequency of the Buchner noise (docs/validation.md): an oscillation riding on the
    run-up's rise is found at its frequency with most of the residual's power; white noise
    on the same rise has no peak holding much of it (a flat spectrum puts at most a third of
    its power within 20 % of any frequency); a run too short for the window is NaN."""
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 1.3, 4.1e-4)
    rise = 0.5 * (1.0 - np.exp(-t / 0.3))
    tone = validation.impact_noise_spectrum(t, rise + 0.05 * np.sin(2 * np.pi * 213.0 * t)
                                            + 0.005 * rng.standard_normal(t.size))
    assert abs(tone["frequency"] - 213.0) < 3.0, tone
    assert tone["share"] > 0.8 and tone["dt"] == pytest.approx(4.1e-4), tone
    assert tone["std"] == pytest.approx(0.05 / np.sqrt(2), rel=0.1), tone
    white = validation.impact_noise_spectrum(t, rise + 0.05 * rng.standard_normal(t.size))
    assert white["share"] < 0.4, white
    short = validation.impact_noise_spectrum(t[t < 0.9], rise[t < 0.9])
    assert np.isnan(short["frequency"]) and np.isnan(short["std"])
