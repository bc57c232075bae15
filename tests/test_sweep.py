"""Batch sweeps (jsph.sweep, jsph sweep): each member equals its own run, a fault or an
overflow in one member leaves the others valid, sharded equals unsharded."""
import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jsph import batch, cli, config, rollout, scenes

ROOT = Path(__file__).resolve().parents[1]
SEDIMENT = ROOT / "configs" / "dam_break_sediment.toml"
SMALL = ["scene.dx=0.016", "scene.tank_width=0.576", "time.frame_interval=0.01"]
#: a member with this Courant number and dt_max is thrown out of its skin at t = 0.065 s
FAULTY = dict(courant=5.0, dt_max=1e-2)


def _max_frame_gap(a, b):
    return max(float(np.max(np.abs(x - y))) for x, y in zip(a.frames["position"],
                                                            b.frames["position"]))


def test_members_equal_their_own_runs_when_one_faults_and_the_lists_grow():
    """Three values of c, the second member made to fault, side-wall lists too small for any
    member: the batch grows its one allocation, the faulty member stops where its own run
    stops, and every member equals its own ``simulate`` run (with room from the start)."""
    cfg = config.load(SEDIMENT, SMALL)
    scene, params, particles, labels = batch.members(cfg, {"c": [1.0, 2.65, 4.0]})
    params = params.replace(courant=params.courant.at[1].set(FAULTY["courant"]),
                            dt_max=params.dt_max.at[1].set(FAULTY["dt_max"]))
    tight = dataclasses.replace(scene, static=scene.static.replace(side_capacity=144))
    result = batch.sweep(tight, params, t_end=0.1, particles=particles, labels=labels,
                         progress=False)
    assert result.reallocations and result.static.side_capacity > 144
    assert result.static.capacity == scene.static.capacity  # only the overflowed lists grew
    for i, label in enumerate(labels):
        own = scenes.build(config.loads(cfg.to_toml(), [f"physics.c={label['c']!r}"]))
        own_params = batch.member(params, i)
        _, alone = rollout.simulate(own, own_params, t_end=0.1, progress=False,
                                    raise_on_fault=False)
        got = result[i]
        assert got.fault == alone.fault and got.completed == alone.completed, (i, got.fault_message)
        assert got.steps == alone.steps and len(got.frames["t"]) == len(alone.frames["t"])
        assert _max_frame_gap(got, alone) < 1e-3 * cfg.scene.dx  # float32 round-off, m
        np.testing.assert_allclose(got.series["front"], alone.series["front"], rtol=0, atol=1e-6)
    assert result.faults[1] & rollout.FAULT_SKIN and "member 1" in result[1].fault_message
    assert float(result[1].final.time) == pytest.approx(0.070, abs=1e-6)  # its own run: 0.070 s
    assert result.completed.tolist() == [True, False, True]


def test_members_from_a_list_of_points():
    """Members as any set of points (a stability map's lines and planes), each as its own
    ``--set``; a name that is not a Params field, an empty list and several kappas without
    kappa_max are refused by name."""
    cfg = config.load(SEDIMENT, SMALL + ["solver.kappa_max=1.5"])
    points = [{"c": 1.0}, {"c": 4.0, "beta": 0.9}, {"kappa": 1.5, "courant": 0.2}]
    with pytest.raises(config.ConfigError, match=r"solver.skin >= 0.75"):
        batch.members(cfg, points)  # Courant 0.2 needs a wider skin than 0.1 (scenes.skin_in_dx)
    cfg = config.load(SEDIMENT, SMALL + ["solver.kappa_max=1.5", "solver.skin=0.75"])
    scene, params, particles, labels = batch.members(cfg, points)
    assert labels == points
    np.testing.assert_allclose(np.asarray(params.c), [1.0, 4.0, cfg.physics.c])
    np.testing.assert_allclose(np.asarray(params.beta), [cfg.physics.beta, 0.9, cfg.physics.beta])
    np.testing.assert_allclose(np.asarray(params.kappa), [1.3, 1.3, 1.5], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(params.courant), [0.1, 0.1, 0.2], rtol=1e-6)
    with pytest.raises(config.ConfigError, match="'dx' is not a Params field"):
        batch.members(cfg, [{"dx": 0.01}])
    with pytest.raises(config.ConfigError, match="at least one member"):
        batch.members(cfg, [])
    with pytest.raises(config.ConfigError, match="kappa_max >= 1.4"):
        batch.members(config.load(SEDIMENT, SMALL), [{"kappa": 1.2}, {"kappa": 1.4}])


def test_sweep_refuses_what_a_batch_cannot_hold():
    cfg = config.load(SEDIMENT, SMALL)
    with pytest.raises(config.ConfigError, match="kappa_max"):
        batch.members(cfg, {"kappa": [1.2, 1.4]})
    with pytest.raises(config.ConfigError, match="not a Params field.*dx"):
        batch.grid({"dx": [0.01]})
    with pytest.raises(config.ConfigError, match="physics.c"):
        batch.member_configs(cfg, {"c": [1.0, -2.0]})
    scene = scenes.build(cfg)
    too_wide = jnp.array([1.3, 1.6], jnp.float32)
    params = batch._stack([scene.params, scene.params])
    with pytest.raises(ValueError, match="sweep member 1: params.kappa = 1.6"):
        batch.sweep(scene, params.replace(kappa=too_wide), t_end=0.01, progress=False)
    with pytest.raises(ValueError, match="1-D array of the batch size"):
        batch.sweep(scene, scene.params, t_end=0.01, progress=False)


SHARDED = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_num_cpu_devices", 4)
    import numpy as np
    from jsph import batch, config
    cfg = config.load(sys.argv[1], ["scene.dx=0.016", "scene.tank_width=0.576", "time.frame_interval=0.01"])
    scene, params, particles, labels = batch.members(cfg, {"c": [1.0, 2.0, 3.0], "beta": [0.9, 0.95]})
    runs = [batch.sweep(scene, params, t_end=0.05, particles=particles, progress=False,
                        devices=devices) for devices in (jax.devices(), jax.devices()[:1])]
    gap = max(float(np.max(np.abs(a.frames["position"][-1] - b.frames["position"][-1])))
              for a, b in zip(runs[0].members, runs[1].members))
    print(json.dumps(dict(devices=[r.devices for r in runs], gap=gap,
                          steps=[[m.steps for m in r.members] for r in runs],
                          faults=[r.faults.tolist() for r in runs])))
""")


def test_sharded_over_four_cpu_devices_equals_one_device():
    """Six members laid over four forced host devices (padded to eight) give the result of
    the same batch on one device."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SHARDED, str(SEDIMENT)], capture_output=True,
                         text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["devices"] == [4, 1]
    assert got["steps"][0] == got["steps"][1] and got["faults"] == [[0] * 6, [0] * 6]
    assert got["gap"] < 1e-6  # m, float32 round-off of differently grouped reductions


def _cli(*args):
    return cli.main(list(map(str, args)))


def test_sweep_command_writes_every_member(tmp_path):
    out = tmp_path / "sw"
    code = _cli("sweep", SEDIMENT, "--param", "c=1,2.65", "--set", "scene.dx=0.016", "--set", "scene.tank_width=0.576",
                "--set", "time.t_end=0.03", "--out", out, "--no-progress")
    assert code == 0
    report = json.loads((out / "sweep.json").read_text())
    assert report["parameters"] == {"c": [1.0, 2.65]} and len(report["members"]) == 2
    assert (out / "sweep_fronts.png").stat().st_size > 0
    for m, c in zip(report["members"], (1.0, 2.65)):
        assert m["params"] == {"c": c} and m["stable"] and m["status"] == "completed"
        assert m["front"][0][0] == 0.0 and m["front"][-1][0] == pytest.approx(0.03)
        assert len(m["sediment_front"]) == len(m["front"]) and m["wall_time_s"] > 0
    own = scenes.build(config.load(SEDIMENT, ["scene.dx=0.016", "scene.tank_width=0.576", "physics.c=2.65"]))
    _, alone = rollout.simulate(own, t_end=0.03, progress=False)
    np.testing.assert_allclose(np.asarray(report["members"][1]["front"])[-1, 1],
                               alone.series["front"][-1], rtol=0, atol=1e-6)


@pytest.mark.parametrize("args, message", [
    (["--param", "dx=0.01,0.02"], "'dx': not a sweepable parameter"),
    (["--param", "c=1,abc"], "'abc' is not a number"),
    (["--param", "c"], "expected NAME=V1,V2"),
    (["--param", "c=1", "--param", "c=2"], "given twice"),
    ([], "at least one --param"),
    (["--param", "c=1,-1"], "physics.c"),
    (["--param", "kappa=1.2,1.5"], "solver.kappa_max >= 1.5"),
    (["--param", "c=1", "--devices", "0"], "--devices 0"),
])
def test_sweep_command_bad_input_names_the_field_and_writes_nothing(tmp_path, capsys, args,
                                                                     message):
    out = tmp_path / "sw"
    assert _cli("sweep", SEDIMENT, *args, "--out", out) == cli.EXIT_USAGE
    assert message in capsys.readouterr().err
    assert not out.exists()
