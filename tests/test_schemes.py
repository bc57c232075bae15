"""Schemes and the solver options a user chooses: every value of every option runs, and the
two schemes differ where they should (the seed's method fails on the dam break)."""
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jsph
from conftest import ROOT, simulate_config
from jsph import config, rollout, scenes, schemes, state, validation

SMALL = ("scene.dx=0.016", "scene.tank_width=0.576", "time.frame_interval=0.01")


def test_every_scheme_name_has_stages():
    assert set(schemes.SCHEMES) == set(state.SCHEMES)
    for name in state.SCHEMES:
        scheme = schemes.get(name)
        assert scheme.name == name and callable(scheme.free_surface)
    with pytest.raises(ValueError, match="allowed: jsph, seed"):
        schemes.get("momentum")


@pytest.mark.parametrize("option", [
    'solver.scheme="jsph"', 'solver.scheme="seed"',
    'solver.source="mixed"', 'solver.source="divergence_free"',
    'solver.source="density_invariant"',
    'solver.free_surface="hard"', 'solver.free_surface="soft"',
])
def test_each_option_value_runs_the_released_column(option):
    """0.05 s of the dam break at dx = 0.016 with each value: no fault, the front advances
    but stays behind Ritter's bound ``a + 2 t sqrt(g H)``, the peak pressure stays of the
    order of ``rho g a`` (a tall column's pressure is set by its width), and with the
    default scheme the first step's peak pressure is the potential-flow one within 5 %."""
    scene, final, traj = simulate_config("dam_break.toml", (*SMALL, option), t_end=0.05)
    assert traj.fault == 0, traj.fault_message
    a, height = scene.geometry.column_width, scene.geometry.column_height
    s = traj.series
    assert s["front"][-1] > a + scene.geometry.dx
    assert np.all(s["front"] <= a + 2 * s["time"] * np.sqrt(9.81 * height) + scene.geometry.dx)
    assert 0.5 < s["max_pressure"][-1] / (1000.0 * 9.81 * a) < 1.5
    if scene.static.scheme == "jsph":
        assert abs(s["max_pressure"][0] / _released_peak(scene) - 1.0) < 0.05


def _released_peak(scene):
    """Peak of the exact t = 0+ pressure of the released column on its particles, Pa (the
    column's physical face and top half a spacing outside its outer particles)."""
    x, y = np.asarray(scene.particles.position[:scene.static.n_moving], float).T
    half = 0.5 * scene.geometry.dx
    return float(validation.dam_break_initial_pressure(x, y, x.max() + half, y.max() + half).max())


def test_seed_scheme_fails_on_the_dam_break_where_jsph_holds():
    """The seed paper's method as written (configs/dam_break_seed.toml) faults before 0.3 s
    on its own scene, and its first-step pressure is far below the released column's (its
    ``P_w = P_a`` walls carry no hydrostatic load); the default scheme runs the same 0.3 s
    cleanly."""
    scene, _, seed = simulate_config("dam_break_seed.toml", t_end=0.3)
    assert seed.fault != 0 and float(seed.final.time) < 0.3
    assert seed.series["max_pressure"][0] < 0.7 * _released_peak(scene)
    _, _, default = simulate_config("dam_break.toml", t_end=0.3)
    assert default.fault == 0 and default.completed


def test_params_defaults_are_the_default_scene():
    """``Params()`` is what ``scenes.build`` computes for the default config."""
    built = scenes.build(config.loads("")).params
    for name, value in vars(jsph.Params()).items():
        assert float(getattr(built, name)) == pytest.approx(value, rel=1e-6), name


def test_kappa_above_kappa_max_is_an_error_and_a_traced_one_a_fault():
    scene = scenes.build(config.loads("", list(SMALL)))
    wide = scene.params.replace(kappa=jnp.float32(1.5))
    with pytest.raises(ValueError, match="params.kappa = 1.5: must not exceed static.kappa_max"):
        jsph.simulate(scene, wide, t_end=0.01, progress=False)
    with pytest.raises(ValueError, match="kappa_max"):
        jsph.unroll(scene.static, scene.particles, wide, 2)

    def faults(kappa):  # traced: the check runs inside the step
        return jsph.unroll(scene.static, scene.particles, scene.params.replace(kappa=kappa), 2,
                           checkpoint=False)[2]
    words = np.asarray(jax.jit(jax.vmap(faults))(jnp.asarray([1.3, 1.5], jnp.float32)))
    assert np.all(words[0] & rollout.FAULT_KAPPA == 0)
    assert np.all(words[1] & rollout.FAULT_KAPPA)
    assert "kappa_max" in rollout.describe_fault(int(words[1, 0]))


def test_progress_bar_ends_at_the_end_time_without_warnings(capsys):
    scene = scenes.build(config.loads("", list(SMALL)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jsph.simulate(scene, t_end=0.03, progress=True)
    err = capsys.readouterr().err
    assert "0.030/0.030 s" in err and "clamping" not in err


def _tank_rate_after_one_step(stretch: float, overrides=()):
    """The tank at rest with its depth scaled by ``1 + stretch``, one step from rest: the
    interior's vertical expansion rate ``du_y/dy`` (1/s), ``Params`` and the step's dt."""
    cfg = config.load(ROOT / "configs" / "hydrostatic.toml",
                      [f"scene.dx={1.0 / 18!r}", "scene.wall_height=1.5", *overrides])
    scene = scenes.build(cfg)
    static, params, start = scene.static, scene.params, scene.particles
    m = static.n_moving
    position = start.position.at[:m, 1].multiply(1.0 + stretch)  # the bed is at y = 0
    final, records, faults = jax.jit(rollout.unroll, static_argnums=(0, 3))(
        static, start.replace(position=position), params, 1)
    assert int(faults[0]) == 0
    x, y = np.asarray(position[:m, 0]), np.asarray(position[:m, 1])
    depth = float(np.max(y))
    inner = (np.abs(x - 0.5) < 0.3) & (y > 0.25 * depth) & (y < 0.7 * depth)
    slope = np.polyfit(y[inner], np.asarray(final.velocity[:m, 1])[inner], 1)[0]
    return slope, params, float(records["dt"][0])


@pytest.mark.parametrize("dt_max", [1.0e-4, 4.0e-4])
def test_mixed_source_relaxes_a_density_error_in_tau_at_every_time_step(dt_max):
    """The tank at rest compressed by 1 % in depth: one step from rest leaves its interior
    expanding at ``div u = -(sigma0 - sigma*) / (sigma0 tau)``, the rate that relaxes the
    error in ``tau``, whatever the time step (docs/method.md, "Pressure Poisson equation").
    The density term's earlier weight ``1/tau^2`` gave a rate proportional to dt, about
    ``tau / dt`` times too slow (190 times at dt = 1e-4 s here, 50 times at 4e-4 s)."""
    eps = 0.01
    slope, params, dt = _tank_rate_after_one_step(-eps, [f"time.dt_max={dt_max!r}"])
    assert dt == pytest.approx(dt_max, rel=1e-6)
    expected = (1.0 / (1.0 - eps) - 1.0) / float(params.relaxation_time)
    assert slope == pytest.approx(expected, rel=0.2)


@pytest.mark.parametrize("beta", [0.99, 0.95])
def test_mixed_source_relaxes_an_expansion_at_most_by_one_minus_beta(beta):
    """The tank at rest stretched by 3 % in depth (``sigma*/sigma0 = 1/1.03``, a deficit of
    2.9 %, every interior support still closed): scheme ``"jsph"`` reads at most ``1 - beta``
    of an interior deficit as expansion, so the interior contracts at ``-min(0.029, 1 -
    beta) / tau``: at the 1 % cap for beta = 0.99, the whole deficit for beta = 0.95. The
    uncapped term pulled sparse, aerated patches together by suction as fast as
    ``0.27 / tau``, an energy spike in the long run (docs/method.md, "Pressure at the free
    surface")."""
    stretch = 0.03
    slope, params, _ = _tank_rate_after_one_step(stretch, [f"physics.beta={beta!r}"])
    deficit = 1.0 - 1.0 / (1.0 + stretch)
    expected = -min(deficit, 1.0 - beta) / float(params.relaxation_time)
    assert slope == pytest.approx(expected, rel=0.2)
