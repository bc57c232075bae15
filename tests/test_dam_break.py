"""Dam break (seed paper scene): short run in the default tier, the full runs as slow tests."""
import numpy as np
import pytest

import jsph
from jsph import validation


def _run(t_end, **overrides):
    text = "\n".join(f"[{sec}]\n" + "\n".join(f"{k} = {v}" for k, v in kv.items())
                     for sec, kv in overrides.items())
    scene = jsph.build_scene(jsph.loads_config(text))
    final, traj = jsph.simulate(scene, t_end=t_end, progress=False, raise_on_fault=False)
    return scene, final, traj


def _assert_healthy(scene, final, traj, *, interior_flags_until):
    s = traj.series
    assert traj.fault == 0, traj.fault_message
    assert traj.completed
    pos = np.asarray(final.position[: scene.static.n_moving])
    assert np.all(np.isfinite(pos))
    # inside the tank, never inside a wall
    assert pos[:, 0].min() > 0.0 and pos[:, 0].max() < scene.geometry.tank_width
    assert pos[:, 1].min() > 0.0
    assert np.all(s["cg_iterations"] < scene.static.cg_maxiter)
    # With the default detector this holds by construction (a flag needs an open support);
    # test_interior_flags_without_geometry_check shows what it guards against.
    early = s["time"] <= interior_flags_until
    assert s["n_interior_flagged"][early].max() == 0
    assert s["spray_fraction"].max() <= 0.05


def test_short_dam_break_is_stable_and_moves_like_the_experiment():
    scene, final, traj = _run(0.1)
    _assert_healthy(scene, final, traj, interior_flags_until=0.1)
    s = traj.series
    # the front advances monotonically and stays below Ritter's bound x = a + 2 t sqrt(g H)
    a, H = scene.geometry.column_width, scene.geometry.column_height
    ritter = a + 2 * s["time"] * np.sqrt(9.81 * H)
    assert np.all(s["front"] <= ritter + scene.geometry.dx)
    assert np.all(np.diff(s["front"]) >= -1e-6)
    # At T = t sqrt(2g/a) = 1.1 the experiment lags every 2D simulation because of the gate
    # removal (data README; method.md §5): the front must lead Martin & Moyce, by less than 15 %.
    T, Z = validation.dimensionless_front(s["time"], s["front"], a)
    z_exp = np.interp(1.1, *validation.load("martin_moyce_table2"))
    z_sim = np.interp(1.1, T, Z)
    assert z_exp < z_sim < 1.15 * z_exp, (z_sim, z_exp)
    # energy never rises
    energy = s["kinetic_energy"] + s["potential_energy"]
    assert energy.max() <= energy[0] * (1 + 1e-3)


@pytest.mark.slow
@pytest.mark.ci
def test_dam_break_one_second_dx_0008():
    scene, final, traj = _run(1.0)
    _assert_healthy(scene, final, traj, interior_flags_until=0.25)


@pytest.mark.slow
def test_dam_break_two_seconds_dx_0008():
    scene, final, traj = _run(2.0)
    _assert_healthy(scene, final, traj, interior_flags_until=0.25)


@pytest.mark.slow
def test_dam_break_one_second_dx_0004():
    scene, final, traj = _run(1.0, scene=dict(dx=0.004))
    _assert_healthy(scene, final, traj, interior_flags_until=0.25)


def test_neighbour_overflow_reallocates_and_redoes_the_chunk():
    """A too-small neighbour capacity is detected, grown, and the chunk redone: the result
    equals a run that had enough capacity from the start (nothing silently dropped)."""
    small, final_small, traj_small = _run(0.02, solver=dict(neighbor_capacity=16))
    big, final_big, traj_big = _run(0.02, solver=dict(neighbor_capacity=48))
    assert traj_small.fault == 0 and traj_small.reallocations
    assert traj_small.static.capacity > 16 and not traj_big.reallocations
    np.testing.assert_allclose(np.asarray(final_small.position), np.asarray(final_big.position),
                               rtol=0, atol=1e-6)


def test_interior_flags_without_geometry_check():
    """The literal density threshold (seed eq. 8) alone flags geometrically interior
    particles of the stretching front before the impact; the default detector does not."""
    scene, final, traj = _run(0.25, solver=dict(surface_geometry_check="false"))
    assert traj.series["n_interior_flagged"].max() > 0
    assert traj.series["n_interior_low_density"].max() > 0
