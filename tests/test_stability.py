"""Stability where methods fail: the default configuration and its neighbourhood to 2 s, the
stability map's plan, and the long run (benchmarks/stability.py, benchmarks/long_run.py,
docs/stability.md). The fault detectors' own cases are in tests/test_reliability.py."""
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import load_benchmark, simulate_config
from jsph import batch, config

ROOT = Path(__file__).resolve().parents[1]
#: the neighbourhood of the default a user would choose (the stability issue), one factor at a
#: time: every end of every range, plus the default
NEIGHBOURHOOD = [{}, {"courant": 0.05}, {"courant": 0.2}, {"beta": 0.9}, {"beta": 0.97},
                 {"c": 1.0}, {"kappa": 1.2}, {"kappa": 1.5}]


def _neighbourhood(dx):
    """Every member of NEIGHBOURHOOD on the sediment dam break (c = 2.65 by default) to 2 s,
    one batch per Courant number (their step counts differ by 4x): ``[(label, traj)]``."""
    cfg = config.at_spacing(config.load(ROOT / "configs" / "dam_break_sediment.toml",
                                        ["time.t_end=2.0", "time.frame_interval=0.1",
                                         "solver.kappa_max=1.5", "output.snapshot_times=[]"]),
                            dx)
    default = {"c": cfg.physics.c, "courant": cfg.time.courant, "beta": cfg.physics.beta,
               "kappa": cfg.physics.kappa}
    points = [{**default, **change} for change in NEIGHBOURHOOD]
    out = []
    for courant in sorted({p["courant"] for p in points}):
        labels = [p for p in points if p["courant"] == courant]
        scene, params, particles, labels = batch.members(cfg, labels)
        result = batch.sweep(scene, params, particles=particles, labels=labels, progress=False)
        out += list(zip(labels, result.members))
    return out


def _assert_stable(members):
    """Stable: no fault, t = 2 s reached, every state finite, and the total energy at 2 s
    below its start (the map's runs end at 0.27-0.32 E0: docs/stability_map.json). The volume
    is an accuracy number, not a stability one: after the first second the sediment dam break
    is 0.9-1.7 % off at dx = 0.008 m and 3-6 % at 0.016 m (the map's ``volume_error_after_1s``)."""
    for label, traj in members:
        assert traj.fault == 0 and traj.completed, (label, traj.fault_message)
        s = traj.series
        assert float(traj.final.time) == pytest.approx(2.0, abs=1e-5), label
        assert np.isfinite(np.asarray(traj.final.position)).all(), label
        energy = s["kinetic_energy"] + s["potential_energy"]
        assert energy[-1] < energy[0], label


@pytest.mark.slow
def test_default_neighbourhood_is_stable_to_2_s_at_dx_0016():
    """Courant 0.05-0.2, beta 0.9-0.97, c 1-2.65, kappa 1.2-1.5 (one factor at a time through
    the default), the sediment dam break at dx = 0.016 m to 2 s."""
    _assert_stable(_neighbourhood(0.016))


@pytest.mark.slow
def test_default_neighbourhood_is_stable_to_2_s():
    """The same at the default dx = 0.008 m."""
    _assert_stable(_neighbourhood(0.008))


def test_courant_0_2_gets_the_skin_its_steps_need():
    """The stability map's one failure inside the user region: the water dam break at Courant
    0.2 tripped the skin check in the first impact (t = 0.28 s) with the fixed 0.5 dx skin --
    advection 0.2 dx plus the 0.1 dx shifting cap leave no margin under half the skin. The
    skin now follows the Courant number (jsph.scenes.skin_in_dx: 0.75 dx here) and the run goes
    through the impact (the map: every Courant 0.2 and 0.4 run at dx = 0.008 m completes 2 s),
    its largest step under half the new skin. (Whether one step of this run also passes half
    the old skin depends on single spray particles in the impact: it did (at 0.275 s) before
    the compile options of jsph.jit reordered float32 sums, and does not (largest 0.22 dx)
    after; so it is not asserted.)"""
    run = ["time.courant=0.2", "time.frame_interval=0.05"]
    scene, _, traj = simulate_config("dam_break.toml", run, t_end=0.35)
    dx = scene.static.dx
    assert scene.static.skin == pytest.approx(0.75 * dx)
    assert traj.fault == 0 and traj.completed, traj.fault_message
    largest = float(np.max(traj.series["max_displacement"]))
    assert largest < 0.5 * scene.static.skin


def test_stability_map_plan_holds_every_line_and_plane():
    """The map's plan (benchmarks/stability.py): at least 200 runs, both schemes, every
    one-factor line through the default, the user planes at the default dx, and every run's
    batch shares its shape."""
    stability = load_benchmark("stability")
    runs = stability.plan()
    assert len(runs) >= 200
    keys = {(r["scheme"], r["dx"], *(r[k] for k in stability.PARAMS)) for r in runs}
    assert len(keys) == len(runs)  # no repeats
    default = stability.DEFAULT
    for scheme in stability.SCHEMES:
        for axis, values in stability.AXES.items():
            for v in values:  # the one-factor lines
                point = {**default, axis: v}
                assert (scheme, point["dx"], *(point[k] for k in stability.PARAMS)) in keys
        for x, y in stability.USER_PLANES:
            for vx in stability.AXES[x]:
                for vy in stability.AXES[y]:
                    point = {**default, x: vx, y: vy}
                    assert (scheme, point["dx"], *(point[k] for k in stability.PARAMS)) in keys
    for (scheme, dx, courant), members in stability.batches(runs):
        assert {(r["scheme"], r["dx"]) for r in members} == {(scheme, dx)}
        assert courant is None or {r["courant"] for r in members} == {courant}


def test_stability_summary_counts_each_status():
    """The README's summary is computed from the runs, not written: two failures in the user
    region are counted and named."""
    stability = load_benchmark("stability")
    base = dict(scheme="jsph", dx=0.008, fault=0, completed=True, status="completed",
                t_reached=2.0)
    runs = [dict(base, params={"c": 2.65, "courant": 0.1, "beta": 0.95, "kappa": 1.3}),
            dict(base, params={"c": 1.0, "courant": 0.1, "beta": 0.95, "kappa": 1.3}),
            dict(base, params={"c": 1.0, "courant": 0.2, "beta": 0.9, "kappa": 1.2},
                 completed=False, fault=16, status="skin", t_reached=0.3),
            dict(base, params={"c": 20.0, "courant": 0.1, "beta": 0.95, "kappa": 1.3},
                 completed=False, fault=32, status="dt", t_reached=0.01),
            dict(base, scheme="seed", params={"c": 2.65, "courant": 0.1, "beta": 0.95,
                                               "kappa": 1.3},
                 completed=False, fault=4, status="nan", t_reached=0.2)]
    data = dict(runs=runs, t_end=2.0)
    s = stability.summary(data)
    j = s["schemes"]["jsph"]
    assert (j["n"], j["completed"], j["region_runs"], len(j["region_failures"])) == (4, 2, 3, 1)
    assert j["by_axis"]["c"][20.0] == (0, 1) and j["by_axis"]["courant"][0.1] == (2, 3)
    assert s["schemes"]["seed"]["t_fail_median"] == 0.2
    # the box grows only onto runs that exist and completed: not over c = 20, not vacuously
    # over a Courant number of dx = 0.008 m the runs do not hold
    assert j["safe_box"] == {"c": (1.0, 2.65), "courant": (0.1, 0.1), "beta": (0.95, 0.95),
                             "kappa": (1.3, 1.3), "dx": (0.008, 0.008)}
    text = stability.readme_block(data)
    assert "2 of 4 completed" in text and "2 of 3 completed" in text and "skin" not in text
    assert "1 x skin" in stability.readme_block(data, detail=True)
    assert "Every run of the map inside c 1-2.65, courant 0.1," in text


def test_stability_redo_replaces_only_the_selected_runs(tmp_path, monkeypatch):
    """``--resume --redo`` (after a change to the step) runs the selected runs again and
    replaces their records and batches; every other run and batch is kept as it was."""
    stability = load_benchmark("stability")
    plan = stability.plan()

    def fake_batch(key, runs, t_end):
        recs = [dict(params={k: r[k] for k in stability.PARAMS}, scheme=r["scheme"], dx=r["dx"],
                     status="completed", new=True) for r in runs]
        return recs, dict(scheme=key[0], dx=key[1], members=len(runs))

    monkeypatch.setattr(stability, "run_batch", fake_batch)
    monkeypatch.setattr(stability, "_revision", lambda: "new")
    path = tmp_path / "map.json"
    old_runs = [dict(params={k: r[k] for k in stability.PARAMS}, scheme=r["scheme"], dx=r["dx"],
                     status="completed") for r in plan]
    old_batches = [dict(scheme=s, dx=dx, courant=c, revision="old")
                   for (s, dx, c), _ in stability.batches(plan)]
    path.write_text(json.dumps(dict(t_end=2.0, runs=old_runs, batches=old_batches)))
    out = stability.measure(path, 2.0, [0.004], True, ["jsph"], None, redo=True)
    selected = [r for r in out["runs"] if r["scheme"] == "jsph" and r["dx"] == 0.004]
    assert len(out["runs"]) == len(plan) and selected and all(r.get("new") for r in selected)
    assert not any(r.get("new") for r in out["runs"] if r not in selected)
    revisions = {(b["scheme"], b["dx"]): b["revision"] for b in out["batches"]}
    assert revisions[("jsph", 0.004)] == "new" and revisions[("seed", 0.004)] == "old"
    assert len(out["batches"]) == len(old_batches)
    # without --redo nothing is run again
    out = stability.measure(path, 2.0, [0.004], True, ["jsph"], None)
    assert len(out["runs"]) == len(plan)


def test_rollout_records_the_closest_pair_every_step():
    """The rollout's per-step ``closest_pair`` (dx), the long run's clustering measure: one
    value per step; the tank at rest keeps its lattice (pairs one spacing apart, to the
    settling's fraction of a per cent), and the last value is the brute-force closest pair
    of the final state."""
    scene, final, traj = simulate_config("hydrostatic.toml", ["time.t_end=0.05"])
    cp = np.asarray(traj.series["closest_pair"], float)
    m, dx = scene.static.n_moving, scene.static.dx
    assert traj.fault == 0 and cp.shape == (traj.steps,)
    assert 0.99 <= cp.min() and cp.max() <= 1.001
    r = np.asarray(final.position[:m], float)
    d = np.linalg.norm(r[:, None] - r[None], axis=-1)[np.triu_indices(m, 1)]
    assert cp[-1] == pytest.approx(d.min() / dx, rel=1e-5)


def test_peer_slice_records_each_stop_and_resumes(tmp_path, monkeypatch):
    """``--peers`` (benchmarks/stability.py): every PySPH run of the dx x Courant slice is run
    with jsph's Courant number and recorded with its stop mapped onto jsph's fault bits; a
    resumed slice runs only what is missing; the figure and the summary lines come from the
    records. PySPH itself is faked (its environment is not part of the test install)."""
    stability = load_benchmark("stability")
    plan = stability.peer_plan()
    assert len(plan) == len(stability.PEER_SCHEMES) * 12
    stops = {0.05: "completed", 0.1: "nan at t = 0.5000 s", 0.2: "left the domain at t = 0.3 s",
             0.4: "ValueError: boom"}
    calls = []

    class FakePeers:
        @staticmethod
        def ensure_env():
            pass

        @staticmethod
        def run_once(scheme, t_end, dx, *, config, courant, cache_dir):
            calls.append((scheme, dx, courant))
            assert config == stability.CONFIG and cache_dir
            status = stops[courant]
            return dict(name=f"PySPH 1.0b2 {scheme.upper()}", status=status, steps=10,
                        t_reached=t_end if status == "completed" else 0.5, n_fluid=100,
                        dt_rule="jsph's", dt_range=[1e-4, 1e-3], wall_s=1.0,
                        pressure_iterations_mean=2.0)

    monkeypatch.setattr(stability, "_run_peers_module", lambda: FakePeers)
    monkeypatch.setattr(stability, "_revision", lambda: "abc1234")
    path = tmp_path / "peers.json"
    out = stability.measure_peers(path, 2.0, True, only_dx=[0.016])
    assert len(calls) == 8 and {c[1] for c in calls} == {0.016}
    faults = {r["courant"]: (r["completed"], r["fault"]) for r in out["runs"]
              if r["scheme"] == "sisph"}
    assert faults == {0.05: (True, 0), 0.1: (False, 4), 0.2: (False, 2), 0.4: (False, 0)}
    assert {r["revision"] for r in out["runs"]} == {"abc1234"}
    calls.clear()
    out = stability.measure_peers(path, 2.0, True)
    assert len(calls) == len(plan) - 8 and len(out["runs"]) == len(plan)
    lines = stability.peer_lines(out)
    assert len(lines) == 2
    assert lines[0].startswith("- PySPH 1.0b2 SISPH") and "3 of 12 completed" in lines[0]
    assert "dx = 0.016, Courant 0.1: nan at t = 0.5000 s" in lines[0]
    data = dict(axes=stability.AXES, default=stability.DEFAULT, t_end=2.0, runs=[dict(
        scheme="jsph", dx=0.008, params=dict(stability.DEFAULT), completed=True, fault=0,
        t_reached=2.0)])
    from jsph import plotting
    png = plotting.stability_slice_figure(data, out, tmp_path / "slice.png")
    assert png.stat().st_size > 10_000


def test_peer_script_takes_a_courant_number_only_for_the_incompressible_schemes(capsys):
    """benchmarks/peers/pysph_dam_break.py: ``--courant`` is jsph's time-step rule, so a
    weakly compressible scheme (its step set by its sound speed) refuses it, and a Courant
    number outside (0, 1] is refused with the allowed range named."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "pysph_dam_break", ROOT / "benchmarks" / "peers" / "pysph_dam_break.py")
    peer = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(peer)
    assert peer.parse_args(["--scheme", "sisph", "--courant", "0.2"]).courant == 0.2
    for argv, words in ((["--scheme", "wcsph", "--courant", "0.1"], "sound speed"),
                        (["--scheme", "iisph", "--courant", "0"], "(0, 1]"),
                        (["--scheme", "iisph", "--courant", "nan"], "(0, 1]")):
        with pytest.raises(SystemExit):
            peer.parse_args(argv)
        assert "--courant" in (err := capsys.readouterr().err) and words in err


@pytest.fixture(scope="module")
def long_run():
    """benchmarks/long_run.py's measurement: the default dam break to 10 s (about 5 min)."""
    return load_benchmark("long_run").measure(10.0, [])


@pytest.mark.slow
def test_long_run_completes_ten_seconds(long_run):
    assert long_run["status"] == "completed" and long_run["t_reached"] == pytest.approx(10.0)


@pytest.mark.slow
def test_long_run_injects_no_energy(long_run):
    assert long_run["energy_rise_max"] <= 1e-3


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the volume error after 1 s is 1.26 % (1.01 % before the "
                   "walls were free-slip in div u*, 1561511), at the transient of the plunging "
                   "wave near t = 1 s: in one step the sparse ring of a closed air pocket, 21-22 "
                   "particles, joins the complete-support set and the volume counts its air, "
                   "whose deficit relaxes at most at (1 - beta)/tau; 1.26 / 1.41 / 1.37 % on "
                   "three runs that differ in round-off only (long_run.py --plunge, "
                   "docs/stability.md)")
def test_long_run_volume_within_one_percent_after_one_second(long_run):
    assert long_run["volume_error_after_1s"] <= 0.01


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="closest pair 0.31 dx at t = 0.86 s, the plunging wave; "
                   "below 0.4 dx in 243 of 13539 steps (0.061 s in all; 0.39 dx at the first "
                   "impact, 53 steps, before the walls were free-slip in div u*, 1561511); "
                   "both rows at P < 0, in the difference form (no mutual repulsion), on three "
                   "runs that differ in round-off only (long_run.py --plunge, docs/stability.md)")
def test_long_run_has_no_clustering(long_run):
    """Every step's closest pair of water particles (the rollout's ``closest_pair`` series),
    not only the frames'."""
    assert long_run["closest_pair_min"] >= 0.4
