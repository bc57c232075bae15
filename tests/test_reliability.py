"""Reliability: a numerical fault stops a run with its last good state, never a bad one,
and nothing is dropped silently.

The runs are the dam break at dx = 0.016 m (162 water particles).
"""
import dataclasses
import math

import numpy as np
import pytest

import jsph
from jsph import rollout


def _scene(extra=""):
    return jsph.build_scene(jsph.loads_config(
        "[scene]\ndx = 0.016\n[time]\nframe_interval = 0.002\n" + extra))


def test_particle_leaving_the_domain_is_a_fault_not_dropped():
    """A water particle put between the right wall and the edge of the binning grid, moving
    out at 4 m/s (the kinematic wall guard, which would stop it, off)."""
    scene = _scene("[solver]\nwall_guard = false\n")
    st, p = scene.static, scene.particles
    i = st.n_moving - 1
    x = 0.5 * (scene.geometry.tank_width + 3 * st.dx + st.domain_hi[0])
    p = p.replace(position=p.position.at[i].set([x, 0.4]), velocity=p.velocity.at[i].set([4.0, 0.0]))
    with pytest.raises(jsph.SimulationError) as err:
        jsph.simulate(dataclasses.replace(scene, particles=p), t_end=0.05, progress=False)
    assert err.value.fault & rollout.FAULT_DOMAIN and "left the domain" in str(err.value)
    traj = err.value.trajectory
    positions = np.stack(traj.frames["position"])
    assert positions.shape[1] == st.n and len(positions) >= 3 and np.isfinite(positions).all()
    last_good = np.asarray(traj.final.position)
    assert (last_good[:st.n_moving] < st.domain_hi).all() and last_good[i, 0] > x
    assert traj.stopped_by == "fault" and not traj.completed


@pytest.mark.parametrize("field, value", [("velocity", math.nan), ("pressure", math.inf),
                                          ("position", 50.0)])
def test_bad_start_state_is_refused(field, value):
    scene = _scene()
    p = scene.particles
    bad = p.replace(**{field: getattr(p, field).at[3].set(value)})
    with pytest.raises(ValueError, match="start state: .*particle 3"):
        jsph.simulate(scene, particles=bad, t_end=0.01, progress=False)


def test_collapsing_time_step_is_a_fault_not_a_hang():
    """An absurd artificial-viscosity speed makes the viscous time step ~1e-31 s: without
    the check the run crawls for ever at t = 0."""
    scene = _scene("[solver]\nsound_speed = 1e30\n")
    _, traj = jsph.simulate(scene, t_end=0.01, progress=False, raise_on_fault=False)
    assert traj.fault & rollout.FAULT_DT and "time step collapsed" in traj.fault_message
    assert traj.steps == 0 and float(traj.final.time) == 0.0
