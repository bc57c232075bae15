"""Probes and gauges ([[probes]]): placement errors, values on a tank at rest, probes.csv."""
import numpy as np
import pytest

from jsph import config, probes, rollout, scenes

TANK = """
[scene]
kind = "hydrostatic"
dx = 0.02
column_width = 0.4
column_height = 0.4
tank_width = 0.4
wall_height = 0.6
lid = false

[time]
t_end = 0.1
frame_interval = 0.05
"""


def _probe(name, kind, x, y, size=None):
    text = f'\n[[probes]]\nname = "{name}"\nkind = "{kind}"\nposition = [{x!r}, {y!r}]\n'
    return text + (f"size = {size!r}\n" if size is not None else "")


@pytest.mark.parametrize("entry, message", [
    (_probe("P", "pressure", 0.5, 0.1), "outside the tank"),
    (_probe("P", "pressure", -0.01, 0.1), "outside the tank"),
    (_probe("P", "pressure", 0.4, 0.01, size=0.04), "reaches outside the tank"),
    (_probe("P", "pressure", 0.2, 0.1, size=0.0), r"probes\[0\].size = 0.0: must be in \(0"),
    (_probe("P", "flow", 0.2, 0.1), "allowed values are pressure, level"),
    (_probe("t", "level", 0.2, 0.0), "not 't'"),
    (_probe("P", "level", 0.2, 0.0) + _probe("P", "level", 0.3, 0.0), "another probe has this name"),
    ('\n[[probes]]\nname = "P"\nkind = "level"\n', r"probes\[0\].position: a value is required"),
    ('\n[[probes]]\nname = "P"\nkind = "level"\nposition = [0.1]\n', r"must be \[x, y\]"),
    ('\n[[probes]]\nname = "P"\nkind = "level"\nposition = [0.1, 0]\nheight = 2\n',
     r"probes\[0\].height: unknown key"),
    ('\n[probes]\nname = "P"\n', "must be an array of tables"),
])
def test_a_misplaced_or_malformed_probe_is_a_config_error(entry, message):
    with pytest.raises(config.ConfigError, match=message):
        config.loads(TANK + entry)


def test_probes_cannot_be_set_from_the_command_line():
    with pytest.raises(config.ConfigError, match=r"\[\[probes\]\] tables"):
        config.loads(TANK, ["probes.name=x"])


def test_probe_table_round_trips_through_the_resolved_config():
    cfg = config.loads(TANK + _probe("bed", "pressure", 0.2, 0.0, size=0.04)
                       + _probe("depth", "level", 0.1, 0.0))
    assert config.loads(cfg.to_toml()) == cfg


def test_probes_on_a_tank_at_rest_read_its_depth_and_its_hydrostatic_pressure():
    """A level gauge reads the water depth H (the weights are a partition of unity on the
    lattice); pressure sensors on the bed and on a side wall read the hydrostatic pressure
    of the water's physical surface (dx/2 above the top particle row, where scheme "jsph"
    puts P = 0) within 2 %, every step after the start transient."""
    cfg = config.loads(TANK + _probe("bed", "pressure", 0.2, 0.0, size=0.04)
                       + _probe("wall", "pressure", 0.4, 0.1, size=0.04)
                       + _probe("depth", "level", 0.13, 0.0) + _probe("upper", "level", 0.2, 0.1))
    scene = scenes.build(cfg)
    assert scene.probe_names == ("bed", "wall", "depth", "upper")
    assert not scene.static.probes[0].vertical and scene.static.probes[1].vertical
    _, traj = rollout.simulate(scene, progress=False)
    table = probes.table(scene.probe_names, traj.series)
    assert table["t"].shape == table["bed"].shape == (traj.steps,)
    rho_g, h_rows = 1000.0 * 9.81, 0.4
    np.testing.assert_allclose(table["depth"], 0.4, rtol=0, atol=2e-4)
    np.testing.assert_allclose(table["upper"], 0.3, rtol=0, atol=2e-4)
    settled = table["t"] >= 0.01  # the first PPE solve is 2 % low next to the side walls
    np.testing.assert_allclose(table["bed"][settled], rho_g * h_rows, rtol=0.02)
    np.testing.assert_allclose(table["wall"][settled], rho_g * (h_rows - 0.1), rtol=0.02)


def test_a_dry_sensor_reads_zero_and_the_run_writes_probes_csv(tmp_path, jsph_run):
    text = (TANK.replace('kind = "hydrostatic"', 'kind = "dam_break"')
            .replace("column_width = 0.4", "column_width = 0.2")
            + _probe("far_wall", "pressure", 0.4, 0.3, size=0.04) + _probe("toe", "level", 0.25, 0.0))
    path = tmp_path / "probes.toml"
    path.write_text(text)
    out = tmp_path / "run"
    assert jsph_run(str(path), "--out", str(out), "--no-progress")[0] == 0
    lines = (out / "probes.csv").read_text().splitlines()
    assert lines[0] == "t,far_wall,toe"
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    series = np.load(out / "series.npz")
    assert len(rows) == len(series["time"]) and (out / "probes.png").stat().st_size > 0
    np.testing.assert_allclose(rows[:, 0], series["time"], rtol=1e-6)
    assert np.all(rows[:, 1] == 0.0)  # no water near the far wall yet
    # the gauge 0.05 m ahead of the column: dry at the start (no water within its 2 dx
    # window), wet once the surge has passed (front near x = 0.26 m at t = 0.1 s)
    assert rows[0, 2] == 0.0 and rows[-1, 2] > 0.01
