"""Scenes -> initial (Particles, Params, Static).

* dam break (Koshizuka & Oka 1996 / Martin & Moyce 1952 geometry; seed Table 1): a water
  column ``column_width x column_height`` at the left of a tank ``tank_width`` wide;
* hydrostatic tank: the column fills the tank (the tank at rest, docs/validation.md).

Particles sit on the lattice ``((i + 1/2) dx, (j + 1/2) dx)``; walls are ``wall_layers``
layers of fixed particles on the same lattice below ``y = 0`` and outside ``x = 0`` and
``x = tank_width``, ``wall_height`` high. Moving particles come first, walls last.
Each water particle's mass is ``rho0 dx^2`` (per unit depth); particles marked sediment by
the ``[sediment]`` section (boxes, a bottom layer, a random fraction) get ``c`` times the
mass and rest density. The scaling by c is re-applied inside the jitted step
(:func:`jsph.step.phase_properties`) so that c is a differentiable parameter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import kernels, probes, validation
from .physics import shifting
from .physics.walls import side_wall_images
from .config import Config, ConfigError
from .neighbors import estimate_capacity, pair_counts
from .state import FLUID, SEDIMENT, WALL, Params, Particles, Static


@dataclass(frozen=True)
class Geometry:
    """Scene geometry in metres (for diagnostics and plots)."""
    column_width: float
    column_height: float
    tank_width: float
    wall_height: float
    dx: float


@dataclass(frozen=True)
class Scene:
    """Everything a run needs: initial particles, parameters, static config, geometry."""
    name: str
    particles: Particles
    params: Params
    static: Static
    geometry: Geometry
    fluid_mass: float
    fluid_rest_density: float
    config: Config

    @property
    def n_fluid(self) -> int:
        return int(np.sum(np.asarray(self.particles.kind) == FLUID))

    @property
    def n_wall(self) -> int:
        return int(np.sum(np.asarray(self.particles.kind) == WALL))

    @property
    def probe_names(self) -> tuple:
        """The names of ``static.probes`` (the columns of ``series["probes"]``)."""
        return tuple(p.name for p in self.config.probes)

    @property
    def n_sediment(self) -> int:
        return self.static.n_moving - self.n_fluid


def _cells(length, dx):
    return int(round(length / dx))


def _lattice(nx, ny, dx, x0=0.0, y0=0.0):
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return np.stack([x0 + (i.ravel() + 0.5) * dx, y0 + (j.ravel() + 0.5) * dx], axis=1)


def wall_particles(tank_width, wall_height, dx, layers, lid=False):
    """Bottom, left and right wall layers on the fluid lattice (and a lid at
    ``y = wall_height`` if ``lid``), [Nw, 2] m."""
    n_tank = _cells(tank_width, dx)
    n_high = _cells(wall_height, dx)
    bottom = _lattice(n_tank + 2 * layers, layers, dx, x0=-layers * dx, y0=-layers * dx)
    left = _lattice(layers, n_high, dx, x0=-layers * dx)
    right = _lattice(layers, n_high, dx, x0=n_tank * dx)
    parts = [bottom, left, right]
    if lid:
        parts.append(_lattice(n_tank + 2 * layers, layers, dx, x0=-layers * dx, y0=n_high * dx))
    return np.concatenate(parts)


def side_capacity(fluid, walls, tank, support, multiple: int = 8) -> int:
    """Slots for the (fluid, side-wall) pairs of a step (``Static.side_capacity``): 2.5
    times the pairs within ``support`` of the start state plus 128, rounded up (the
    default dam break's run-up on the far wall needs about 2x); the rollout grows it if a
    step has more (an overflow, never a drop). Every CG iteration pays for every slot."""
    x, y = walls[:, 0], walls[:, 1]
    side = walls[(y > tank[2]) & (y < tank[3]) & ((x < tank[0]) | (x > tank[1]))]
    count = int(np.sum(pair_counts(fluid, side, support)))
    return int(math.ceil((2.5 * count + 128) / multiple) * multiple)


def count_side_walls(walls, tank) -> int:
    """The side-wall particles among ``walls`` [Nw, 2] (``Static.n_side_walls``): those the
    wall model mirrors in a side-wall plane (:func:`jsph.physics.walls.side_wall_images`)."""
    return int(np.sum(np.asarray(side_wall_images(jnp.asarray(walls), tank)[1])))


def sediment_mask(position, config: Config):
    """Which water particles are sediment (``[sediment]`` section), [n] bool: centres
    inside a box, below ``bottom_layer``, or drawn with probability ``random_fraction``."""
    sed = config.sediment
    x, y = position[:, 0], position[:, 1]
    mask = y < sed.bottom_layer
    for x0, x1, y0, y1 in sed.boxes:
        mask |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    if sed.random_fraction > 0:
        mask |= np.random.default_rng(sed.seed).random(len(position)) < sed.random_fraction
    return mask


def skin_in_dx(config: Config) -> float:
    """The neighbour list's Verlet skin in dx: ``solver.skin``, or by default twice the largest
    displacement of a step -- advection ``courant dx`` plus the shifting cap -- with a 25 %
    margin, and at least 0.5: the list is built at r^n and read at r* and r^{n+1}, so the
    rollout faults (``FAULT_SKIN``) when a particle moves more than half the skin in a step.
    Courant 0.1 gives 0.5 dx; with a fixed 0.5 dx, Courant 0.2 tripped that check in the
    first impact (docs/stability.md)."""
    if config.solver.skin is not None:
        return float(config.solver.skin)
    return max(0.5, 2.5 * (config.time.courant + shifting.CAP))


def build(config: Config) -> Scene:
    """Build the scene described by ``config`` (see :mod:`jsph.config`)."""
    s, ph, tm, sv = config.scene, config.physics, config.time, config.solver
    dx = s.dx
    width = s.tank_width if s.kind == "hydrostatic" else s.column_width
    fluid = _lattice(_cells(width, dx), _cells(s.column_height, dx), dx)
    if s.jitter > 0:
        rng = np.random.default_rng(s.seed)
        fluid = fluid + rng.uniform(-s.jitter, s.jitter, fluid.shape) * dx
    walls = wall_particles(s.tank_width, s.wall_height, dx, s.wall_layers, lid=s.lid)
    position = np.concatenate([fluid, walls])
    n_moving, n = len(fluid), len(position)
    water_kind = np.where(sediment_mask(fluid, config), SEDIMENT, FLUID)
    kind = np.concatenate([water_kind, np.full(len(walls), WALL)]).astype(np.int8)
    # moving particles carry their own mass and rest density (seed eqs. 21-22)
    phase = np.where(kind == SEDIMENT, ph.c, 1.0)

    if sv.dtype == "float64" and not jax.config.jax_enable_x64:
        # without x64 JAX silently makes every float64 array float32
        raise ConfigError("solver.dtype = 'float64' needs 64-bit JAX: call "
                          "jax.config.update('jax_enable_x64', True) before building the scene "
                          "(the jsph command does this itself)")
    dtype = jnp.float64 if sv.dtype == "float64" else jnp.float32
    kappa_max = sv.kappa_max if sv.kappa_max is not None else ph.kappa
    skin = skin_in_dx(config) * dx
    cutoff = 2.0 * kappa_max * dx + skin
    capacity = sv.neighbor_capacity or max(16, estimate_capacity(
        position, n_rows=n_moving, cutoff=cutoff, margin=1.5))
    support_capacity = max(8, estimate_capacity(fluid, n_rows=n_moving,
                                                cutoff=2.0 * kappa_max * dx, margin=1.5))
    tank = (0.0, s.tank_width, 0.0, _cells(s.wall_height, dx) * dx if s.lid else math.inf)
    layers = s.wall_layers
    margin = 2.0 * cutoff
    height_scale = math.sqrt(2.0 * max(ph.gravity, 1e-12) * s.column_height)
    static = Static(
        n=n, n_moving=n_moving, dx=dx, kappa_max=kappa_max, capacity=capacity,
        support_capacity=min(support_capacity, capacity),
        cell_capacity=int(max(8, math.ceil(1.6 * (cutoff / dx) ** 2))),
        skin=skin, side_capacity=side_capacity(fluid, walls, tank, 2.0 * kappa_max * dx),
        n_side_walls=count_side_walls(walls, tank),
        domain_lo=(-layers * dx - margin, -layers * dx - margin),
        domain_hi=(s.tank_width + layers * dx + margin,
                   s.wall_height + (layers * dx if s.lid else 0.0) + margin),
        tank=tank,
        cg_tol=sv.cg_tol, cg_maxiter=sv.cg_maxiter, scheme=sv.scheme, source=sv.source,
        free_surface=sv.free_surface, soft_width=sv.soft_width, dtype=sv.dtype, fluid_mass=ph.rho0 * dx * dx,
        fluid_rest_density=ph.rho0, probes=probes.from_config(config))
    params = Params(
        c=ph.c, beta=ph.beta, kappa=ph.kappa, nu=ph.nu, gravity=ph.gravity,
        courant=tm.courant, dt_max=tm.dt_max,
        relaxation_time=(sv.relaxation_time if sv.relaxation_time is not None
                         else 1.5 * dx / max(height_scale, 1e-12)),
        art_visc=sv.artificial_viscosity,
        sound_speed=sv.sound_speed if sv.sound_speed is not None else 10.0 * height_scale,
        shifting=sv.shifting).astype(dtype)

    fluid_mass = ph.rho0 * dx * dx
    h = ph.kappa * dx
    sigma0 = float(kernels.lattice_number_density(h, dx, layers=int(2 * kappa_max) + 2))
    mass = fluid_mass * phase
    rest_density = ph.rho0 * phase
    p0 = np.zeros(n)
    # layered hydrostatic pressure as the first warm start (the PPE re-solves it at step 1)
    p0[:n_moving] = validation.hydrostatic_pressure_exact(fluid, rest_density[:n_moving], dx,
                                                          ph.gravity)
    particles = Particles(
        position=jnp.asarray(position, dtype), velocity=jnp.zeros((n, 2), dtype),
        pressure=jnp.asarray(p0, dtype), density=jnp.asarray(mass * sigma0, dtype),
        mass=jnp.asarray(mass, dtype), rest_density=jnp.asarray(rest_density, dtype),
        kind=jnp.asarray(kind), acceleration=jnp.zeros((n, 2), dtype),
        time=jnp.zeros((), dtype), step=jnp.zeros((), jnp.int32))
    geometry = Geometry(column_width=_cells(width, dx) * dx,
                        column_height=_cells(s.column_height, dx) * dx,
                        tank_width=s.tank_width, wall_height=s.wall_height, dx=dx)
    return Scene(name=s.kind, particles=particles, params=params, static=static,
                 geometry=geometry, fluid_mass=fluid_mass, fluid_rest_density=ph.rho0,
                 config=config)
