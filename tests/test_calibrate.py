"""Rollouts to a physical time and calibration by gradient (jsph.calibrate)."""
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import load_benchmark
from jsph import calibrate, config, rollout, scenes

ROOT = Path(__file__).resolve().parents[1]
SEDIMENT = ["scene.dx=0.016", "scene.tank_width=0.576", "solver.neighbor_capacity=64"]


@pytest.fixture(scope="module")
def scene():
    s = scenes.build(config.load(ROOT / "configs" / "dam_break_sediment.toml", SEDIMENT))
    st = s.static.replace(side_capacity=2 * s.static.side_capacity, image_capacity=12)
    return s, st


def test_unroll_to_stops_at_the_time_and_freezes_the_rest(scene):
    s, st = scene
    final, records, faults = jax.jit(
        lambda p: calibrate.unroll_to(st, s.particles, p, 0.05, 120))(s.params)
    active = np.asarray(records["active"])
    n = int(active.sum())
    assert 0 < n < 120 and active[:n].all() and not active[n:].any()
    assert float(final.time) == pytest.approx(0.05, abs=1e-6)
    assert int(np.bitwise_or.reduce(np.asarray(faults))) == 0
    t = np.asarray(records["time"])
    assert np.all(t[n - 1:] == t[n - 1])  # frozen steps repeat the last real record
    x = np.asarray(records["sediment_centroid_x"])
    assert np.all(x[n:] == x[n - 1])
    # the same steps as the production run to the same time
    _, traj = rollout.simulate(s, t_end=0.05, frame_interval=0.05, progress=False)
    assert traj.steps == n
    np.testing.assert_allclose(t[:n], traj.series["time"], rtol=0, atol=1e-6)


def test_a_horizon_too_short_for_the_time_is_a_fault(scene):
    s, st = scene
    final, _, faults = calibrate.unroll_to(st, s.particles, s.params, 0.05, 20)
    assert int(faults[-1]) & calibrate.FAULT_HORIZON and float(final.time) < 0.05


def test_rollout_checkpointed_in_chunks_matches_the_per_step_one():
    """Nested checkpointing (chunks of 5 steps, the horizon rounded up from 24 to 25 steps)
    is the same rollout: the same records step by step, the same final state, the same
    gradient in c and kappa of an observation at t_end (float64, cg_tol 1e-11: agreement to
    round-off of the solves)."""
    t_end = 0.012
    with jax.enable_x64(True):
        s = scenes.build(config.load(ROOT / "configs" / "dam_break_sediment.toml", SEDIMENT + [
            'solver.dtype="float64"', "solver.cg_tol=1e-11"]))
        st = s.static.replace(side_capacity=2 * s.static.side_capacity, image_capacity=12)

        def run(chunk):
            def loss(c, kappa):
                p = s.params.replace(c=c, kappa=kappa)
                final, records, faults = calibrate.unroll_to(st, s.particles, p, t_end, 24,
                                                             chunk=chunk)
                obs = calibrate.observe(records, "sediment_centroid_x", jnp.array([t_end]))[0]
                return obs + records["front"][-1], (final, records, faults)
            return jax.jit(jax.value_and_grad(loss, argnums=(0, 1), has_aux=True))(
                jnp.float64(2.65), jnp.float64(1.3))

        (v0, (f0, r0, e0)), g0 = run(0)
        (v1, (f1, r1, e1)), g1 = run(5)
    assert calibrate.horizon(24, 5) == 25 and r1["time"].shape == (25,) and e1.shape == (25,)
    n = int(np.sum(r0["active"]))
    assert 10 < n < 24 and int(np.sum(r1["active"])) == n
    assert int(np.bitwise_or.reduce(np.asarray(e1))) == 0
    for name in ("time", "front", "sediment_centroid_x", "kinetic_energy"):
        np.testing.assert_allclose(r1[name][:24], r0[name], rtol=1e-9, err_msg=name)
        assert np.all(np.asarray(r1[name][n:]) == np.asarray(r1[name][n - 1])), name  # frozen
    np.testing.assert_allclose(f1.position, f0.position, rtol=0, atol=1e-12)
    assert float(v1) == pytest.approx(float(v0), rel=1e-12)
    for a, b in zip(g1, g0):
        assert abs(float(b)) > 1e-6  # a real dependence, not a zero gradient
        assert float(a) == pytest.approx(float(b), rel=1e-7)
    with pytest.raises(ValueError, match="chunk = -1 must be >= 0"):
        calibrate.unroll_to(st, s.particles, s.params, t_end, 24, chunk=-1)


def test_observation_gradient_in_c_matches_finite_differences(scene):
    """d/dc of the sediment centroid at five times in 0.08 s (the slumping sediment layer,
    before any impact): jax.grad through unroll_to, the time axis included, against a
    central difference (float32: eps = 0.05 in c, agreement within 5 %)."""
    s, st = scene
    times = jnp.linspace(0.016, 0.08, 5)

    def observed(c):
        _, records, _ = calibrate.unroll_to(st, s.particles, s.params.replace(c=c), 0.08, 140)
        return jnp.sum(calibrate.observe(records, "sediment_centroid_x", times))

    value = jax.jit(observed)
    ad = float(jax.jit(jax.grad(observed))(jnp.float32(2.0)))
    fd = (float(value(jnp.float32(2.05))) - float(value(jnp.float32(1.95)))) / 0.1
    assert ad == pytest.approx(fd, rel=0.05), (ad, fd)
    assert abs(ad) > 1e-4  # a real dependence, not a zero gradient


def test_fit_refuses_a_start_outside_its_bounds(scene):
    s, st = scene
    with pytest.raises(ValueError, match="c = 2.65 must lie inside its bounds"):
        calibrate.fit(st, s.particles, s.params, lambda r: 0.0, bounds={"c": (3.0, 5.0)},
                      t_end=0.01, max_steps=10)


@pytest.mark.slow
def test_synthetic_recovery_of_c_from_the_sediment_centroid_and_front():
    """configs/calibrate_c.toml as shipped: observe a c = 2.65 sediment dam break (the
    sediment centroid's x and the sediment front at 10 times in 0.4 s, through the impact on
    the far wall), start from c = 1.5: Adam recovers c within 0.03 in 50 iterations (about
    6 min on 2 CPU cores)."""
    cfg = config.load(ROOT / "configs" / "calibrate_c.toml")
    assert cfg.calibrate.iterations == 50 and float(cfg.physics.c) == 1.5
    assert max(cfg.calibrate.times) == 0.4 and len(cfg.calibrate.times) == 10
    result = calibrate.from_config(cfg, progress=False).fit
    assert set(result.faults) == {0}
    assert result.loss_history[-1] < 1e-2 * result.loss_history[0]
    assert result.fitted["c"] == pytest.approx(2.65, abs=0.03)


@pytest.mark.slow  # 30-40 s; the main list's regrowth stays in the default tier
def test_fit_regrows_short_lists_and_horizon_and_redoes_the_iteration(scene):
    """A fit started with a neighbour list too small (24 slots; the rollout needs 32) and a
    horizon too short (40 steps; 0.05 s takes 51) grows both at once (one re-allocation:
    40 slots, 60 steps) and redoes the iteration: its loss is that of a rollout with ample
    lists."""
    s, st = scene
    times = jnp.linspace(0.01, 0.05, 5)

    def loss(records):
        return jnp.mean(calibrate.observe(records, "sediment_centroid_x", times))

    result = calibrate.fit(st.replace(capacity=24), s.particles, s.params, loss,
                           bounds={"c": (1.0, 5.0)}, t_end=0.05, max_steps=40, iterations=1)
    assert result.fault_message == "" and result.faults == [0]
    assert [r[0] for r in result.reallocations] == [0]
    assert result.static.capacity == 40 and result.max_steps == 60
    _, records, faults = jax.jit(lambda p: calibrate.unroll_to(st, s.particles, p, 0.05, 60))(
        s.params)
    assert int(np.bitwise_or.reduce(np.asarray(faults))) == 0
    assert result.loss_history[0] == pytest.approx(float(loss(records)), rel=1e-5)


def test_calibrate_cli_moves_c_towards_the_truth_and_writes_its_report(tmp_path):
    """configs/calibrate_c.toml, observed to 0.1 s, for 4 iterations, its rollout checkpointed
    in chunks of 32 steps (the notebook 03 smoke run covers the default, per step): the loss
    falls at every iteration and c rises from 1.5 towards the true 2.65; calibration.json and
    calibration.png are written."""
    from jsph import cli
    import json
    out = tmp_path / "cal"
    code = cli.main(["calibrate", str(ROOT / "configs" / "calibrate_c.toml"), "--out", str(out),
                     "--set", "calibrate.iterations=4", "--set", "time.t_end=0.1", "--set",
                     "calibrate.times=[0.01,0.02,0.03,0.04,0.05,0.06,0.07,0.08,0.09,0.1]",
                     "--set", "calibrate.checkpoint_chunk=32", "--no-progress"])
    assert code == 0
    report = json.loads((out / "calibration.json").read_text())
    assert (out / "calibration.png").stat().st_size > 1000
    assert report["initial"] == {"c": 1.5} and report["true"] == {"c": 2.65}
    assert report["status"] == "completed" and report["iterations"] == 4
    loss, c = report["loss_history"], report["param_history"]["c"]
    assert all(b < a for a, b in zip(loss, loss[1:])), loss
    assert all(1.5 <= a < b < 2.65 for a, b in zip(c, c[1:])), c
    assert report["fitted"]["c"] == c[-1]
    assert report["error"]["c"] == pytest.approx(c[-1] - 2.65)
    assert set(report["target"]) == {"sediment_centroid_x", "sediment_front"}
    assert len(report["target"]["sediment_centroid_x"]) == len(report["times"]) == 10
    assert len(report["grad_norm_history"]) == 4 and report["wall_time_s"] > 0


@pytest.mark.parametrize("overrides, message", [
    (["calibrate.bounds={}"], "calibrate.bounds: empty"),
    (["calibrate.true={}"], "calibrate.true: a synthetic target needs"),
    (["calibrate.bounds={c=[2.0,5.0]}"], "the start value physics.c = 1.5 must lie strictly"),
    (["calibrate.bounds={kappa=[1.2,1.6]}"], "exceeds solver.kappa_max"),
    (["calibrate.observables=['probe:P9']"], "'probe:P9' names no [[probes]] entry"),
    (["calibrate.times=[0.1,0.5]"], "0.5 s is after time.t_end = 0.4 s"),
    (["sediment.bottom_layer=0.0"], "'sediment_centroid_x' needs sediment"),
])
def test_calibrate_cli_refuses_bad_input_and_writes_nothing(tmp_path, capsys, overrides, message):
    from jsph import cli
    out = tmp_path / "cal"
    code = cli.main(["calibrate", str(ROOT / "configs" / "calibrate_c.toml"), "--out", str(out),
                     "--no-progress", *[f"--set={o}" for o in overrides]])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("overrides, message", [
    (['solver.free_surface="hard"'], "beta has no gradient with the hard free-surface"),
    (["calibrate.observables=['front','column_height']"], "observes the front only"),
    (["scene.column_height=0.192"], "a column twice as high as wide"),
    (["time.t_end=0.2"], "the Martin & Moyce points need the run to t ="),
    (["solver.kappa_max=1.4"], "exceeds solver.kappa_max = 1.4"),
])
def test_martin_moyce_fit_refuses_what_it_cannot_score(tmp_path, capsys, overrides, message):
    from jsph import cli
    out = tmp_path / "fit"
    code = cli.main(["calibrate", str(ROOT / "configs" / "fit_beta_kappa.toml"), "--out",
                     str(out), "--no-progress", *[f"--set={o}" for o in overrides]])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_aligned_front_crosses_the_origin_at_the_experiments_time():
    """A front Z(t) = 1 + 2 t (in T units) reaches Z = 1.44 at T = 0.22; aligned, it is read
    at T - 1.19 + 0.22, and its derivative in the values is that of the interpolation."""
    a, g = 0.146, 9.81
    rate = np.sqrt(2 * g / a)
    t = jnp.linspace(0.0, 0.3, 301)
    records = {"time": t, "front": a * (1.0 + 2.0 * t * rate)}
    T = jnp.array([1.19, 2.0, 2.5])
    Z = calibrate.aligned_front(records, a, T)
    np.testing.assert_allclose(np.asarray(Z), 1.0 + 2.0 * (np.asarray(T) - 1.19 + 0.22),
                               rtol=1e-5)
    # a uniform speed-up of the front (front * s) moves the crossing and the readings
    dZ = jax.grad(lambda s: calibrate.aligned_front(
        {"time": t, "front": records["front"] * s}, a, T)[1])(1.0)
    # Z_s(T) = s (1 + 2 tau), crossing at tau* = (1.44/s - 1)/2, read at tau* + 0.81
    expected = jax.grad(lambda s: s * (1.0 + 2.0 * ((1.44 / s - 1.0) / 2.0 + 0.81)))(1.0)
    assert float(dZ) == pytest.approx(float(expected), rel=1e-4)


def _gradient_checks():
    return load_benchmark("gradient_checks")


_CHECKS = {}


def _checked(scene_name, mode):
    """The float64 rows of benchmarks/gradient_checks.py for one scene and mode (cached)."""
    if (scene_name, mode) not in _CHECKS:
        with jax.enable_x64(True):
            _CHECKS[scene_name, mode] = _gradient_checks().check(scene_name, mode, "float64",
                                                                 [1, 5, 20])
    return _CHECKS[scene_name, mode]


@pytest.mark.slow
@pytest.mark.parametrize("scene_name, mode, leaf", [
    pytest.param(s, m, leaf, id=f"{s}-{m}-{leaf}") for s in ("tank at rest", "dam break")
    for m in ("hard", "soft")
    for leaf in ("c", "beta", "kappa", "gravity", "nu", "positions")])
def test_gradient_checks_of_every_leaf(scene_name, mode, leaf):
    """benchmarks/gradient_checks.py in float64: jax.grad of 1-, 5- and 20-step rollouts
    (a sediment layer at the bed) against central differences, within 1e-4 wherever the
    derivative is resolved; in hard mode beta has none (AD and FD both zero); the soft mode
    at the benchmark's width, where beta acts on both scenes (about 40 min for all cases)."""
    rows = [r for r in _checked(scene_name, mode) if r["leaf"] == leaf]
    assert len(rows) == 3 and all(r["fault"] == 0 for r in rows)
    assert all(r["status"] != "miss" for r in rows), [(r["steps"], r["rel_error"]) for r in rows]
    if leaf == "beta" and mode == "hard":
        assert all(r["status"] == "zero (both)" for r in rows)
    if leaf in ("c", "kappa", "gravity") or (leaf == "beta" and mode == "soft"):
        assert all(r["status"] == "ok" for r in rows)  # resolved, not zero


@pytest.mark.slow
def test_soft_and_hard_free_surface_fronts_agree_to_one_second():
    """The calibration issue's condition on soft mode: the dam break's front within 1 % of the
    hard mode's to t = 1 s (benchmarks/soft_surface.py; measured 0.46 % at 0.22 s)."""
    soft_surface = load_benchmark("soft_surface")
    r = soft_surface.compare(1.0)
    assert r["faults"] == {"hard": 0, "soft": 0}
    assert r["max_rel"] <= soft_surface.TARGET, r["max_rel"]
