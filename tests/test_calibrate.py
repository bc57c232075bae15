"""Rollouts to a physical time and calibration by gradient (jsph.calibrate)."""
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jsph import calibrate, config, rollout, scenes

ROOT = Path(__file__).resolve().parents[1]
SEDIMENT = ["scene.dx=0.016", "solver.neighbor_capacity=64"]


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
def test_synthetic_recovery_of_c_from_the_sediment_centroid(scene):
    """Observe a c = 2.65 sediment dam break (the sediment centroid at 10 times in 0.2 s),
    start from c = 1.5: Adam (a halving step every 20 iterations) recovers c within 0.03
    in 50 iterations (about 3 min on 2 CPU cores)."""
    s, st = scene
    times = jnp.linspace(0.02, 0.2, 10)
    names = ("sediment_centroid_x", "sediment_centroid_y")
    run = jax.jit(lambda p: calibrate.unroll_to(st, s.particles, p, 0.2, 300))
    _, truth, _ = run(s.params.replace(c=jnp.float32(2.65)))
    target = {n: calibrate.observe(truth, n, times) for n in names}
    scale = {n: float(jnp.std(target[n])) for n in names}

    def loss(records):
        return sum(jnp.mean(((calibrate.observe(records, n, times) - target[n]) / scale[n]) ** 2)
                   for n in names)

    schedule = optax.exponential_decay(0.15, transition_steps=20, decay_rate=0.5)
    result = calibrate.fit(st, s.particles, s.params.replace(c=jnp.float32(1.5)), loss,
                           bounds={"c": (1.0, 5.0)}, t_end=0.2, max_steps=300,
                           optimizer=optax.adam(schedule, b1=0.7), iterations=50)
    assert set(result.faults) == {0}
    assert result.loss_history[-1] < 1e-2 * result.loss_history[0]
    assert result.fitted["c"] == pytest.approx(2.65, abs=0.03)
