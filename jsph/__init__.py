"""jsph: differentiable, vectorised incompressible SPH (MPM-I-SPH) in JAX.

Public API (everything else is internal)::

    import jsph
    scene = jsph.build_scene(jsph.load_config("configs/dam_break.toml"))
    final, traj = jsph.simulate(scene, t_end=1.0)
    final, records, faults = jsph.jit(
        lambda p, q: jsph.unroll(scene.static, p, q, 200))(scene.particles, scene.params)
    scene, params, particles, labels = jsph.sweep_members(config, {"c": [1.0, 2.65, 4.0]})
    result = jsph.sweep(scene, params, particles=particles, labels=labels, t_end=0.5)
    fit = jsph.calibrate.from_config(jsph.load_config("configs/calibrate_c.toml")).fit
"""
from . import calibrate
from .batch import SweepResult, members as sweep_members, sweep
from .config import Config, ConfigError, load as load_config, loads as loads_config
from .neighbors import NeighborList
from .rollout import SimulationError, Trajectory, make_advance, simulate, unroll
from .scenes import Scene, build as build_scene
from .state import FLUID, SEDIMENT, WALL, Params, Particles, Static
from .step import StepInfo, make_step
from .xla import jit

__all__ = [
    "Config", "ConfigError", "load_config", "loads_config", "NeighborList", "SimulationError",
    "Trajectory", "make_advance", "simulate", "unroll", "Scene", "build_scene", "FLUID",
    "SEDIMENT", "WALL", "Params", "Particles", "Static", "StepInfo", "make_step", "sweep",
    "sweep_members", "SweepResult", "calibrate", "jit",
]
__version__ = "0.1.0"
