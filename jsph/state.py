"""Particle state, fittable parameters and static solver configuration.

Three kinds of objects flow through a simulation:

* :class:`Particles` -- arrays only, a pytree; changes every step.
* :class:`Params` -- every float a user may fit, differentiate or sweep; a pytree
  of scalar leaves, so ``jax.grad`` and ``jax.vmap`` work over it.
* :class:`Static` -- everything that fixes array shapes or which code runs; frozen
  and hashable, passed to ``jit`` as a static argument, never changed inside a run.

Units are SI throughout: m, s, kg, Pa.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

#: particle kinds stored in ``Particles.kind`` (int8)
FLUID = 0
SEDIMENT = 1
WALL = 2
KIND_NAMES = {FLUID: "fluid", SEDIMENT: "sediment", WALL: "wall"}

SOURCE_TERMS = ("density_invariant", "divergence_free", "mixed")
FREE_SURFACE_MODES = ("hard", "soft")
DTYPES = ("float32", "float64")
#: named choices of the step's stages (:mod:`jsph.schemes`): ``"jsph"`` the validated default,
#: ``"seed"`` the seed paper's method as written
SCHEMES = ("jsph", "seed")


def _register(cls, data_fields, meta_fields=()):
    return jax.tree_util.register_dataclass(
        cls, data_fields=list(data_fields), meta_fields=list(meta_fields))


@dataclass(frozen=True)
class Particles:
    """State of all N particles (fluid, sediment and wall).

    Attributes:
      position: [N, 2] m.
      velocity: [N, 2] m/s.
      pressure: [N] Pa (last solved pressure; the PPE warm start).
      density: [N] kg/m^3, ``rho_a = m_a sigma_a`` from the last step.
      mass: [N] kg per unit depth. A scene stores the sediment particles' mass for its own
        ``c``; every step recomputes it from ``Params.c`` (``m_s = c rho0 dx^2``,
        :func:`jsph.step.phase_properties`), so ``c`` stays a differentiable parameter.
      rest_density: [N] kg/m^3, the reference density (``c rho0`` for sediment, recomputed
        from ``Params.c`` with the mass).
      kind: [N] int8, FLUID / SEDIMENT / WALL.
      acceleration: [N, 2] m/s^2, total acceleration of the last step (force criterion).
      time: [] s.
      step: [] int32, steps taken.
    """
    position: jax.Array
    velocity: jax.Array
    pressure: jax.Array
    density: jax.Array
    mass: jax.Array
    rest_density: jax.Array
    kind: jax.Array
    acceleration: jax.Array
    time: jax.Array
    step: jax.Array

    @property
    def n(self) -> int:
        return self.position.shape[-2]

    def replace(self, **changes) -> "Particles":
        return dataclasses.replace(self, **changes)


_register(Particles, [f.name for f in dataclasses.fields(Particles)])


@dataclass(frozen=True)
class Params:
    """Fittable / sweepable scalars (float leaves only).

    Attributes:
      c: sediment-to-fluid mass and density ratio (seed eqs. 21-22), > 0.
      beta: free-surface threshold, ``sigma* < beta sigma0`` (seed eq. 8).
      kappa: smoothing-length ratio, ``h = kappa dx`` (seed eq. 7); must not
        exceed ``Static.kappa_max``.
      nu: kinematic viscosity of the fluid, m^2/s.
      gravity: magnitude of gravity acting in -y, m/s^2.
      courant: Courant number on the particle spacing, ``dt <= courant dx / |u|max``.
      dt_max: upper bound on the time step, s.
      relaxation_time: density-error relaxation time of the mixed source, s
        (``(sigma0 - sigma*) / (sigma0 tau dt)``: a density error decays as
        ``exp(-t / tau)``); see :mod:`jsph.physics.ppe`. A scene sets ``1.5 dx / sqrt(2 g H)``.
      art_visc: Monaghan artificial-viscosity coefficient alpha between approaching
        fluid pairs (0 switches it off).
      sound_speed: reference speed in the artificial viscosity, m/s. A scene sets
        ``10 sqrt(2 g H)``.
      shifting: Fickian shifting coefficient A (Lind et al. 2012), 0 = off.

    The defaults are those :func:`jsph.scenes.build` computes for the default dam break
    (``configs/dam_break.toml``: dx = 0.008 m, H = 0.288 m).
    """
    c: jax.Array = 1.0
    beta: jax.Array = 0.95
    kappa: jax.Array = 1.3
    nu: jax.Array = 1.0e-6
    gravity: jax.Array = 9.81
    courant: jax.Array = 0.1
    dt_max: jax.Array = 1.0e-3
    relaxation_time: jax.Array = 1.5 * 0.008 / math.sqrt(2.0 * 9.81 * 0.288)
    art_visc: jax.Array = 0.1
    sound_speed: jax.Array = 10.0 * math.sqrt(2.0 * 9.81 * 0.288)
    shifting: jax.Array = 1.0

    def replace(self, **changes) -> "Params":
        return dataclasses.replace(self, **changes)

    def astype(self, dtype) -> "Params":
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)


_register(Params, [f.name for f in dataclasses.fields(Params)])


@dataclass(frozen=True)
class Static:
    """Shape- and code-path-fixing configuration (hashable; a jit static argument).

    Attributes:
      n: total particle count N.
      n_moving: number of moving (fluid + sediment) particles M; they are stored first,
        walls last.
      dx: initial particle spacing, m.
      kappa_max: largest kappa the neighbour list supports (sets the cutoff).
      capacity: neighbour slots per particle K.
      support_capacity: slots per row of the PPE matrix (Ks <= K): the moving neighbours
        inside the kernel support 2h, packed once per step so that every CG iteration
        gathers Ks values instead of K (the list's cutoff adds the skin).
      cell_capacity: particle slots per binning cell.
      skin: Verlet skin added to the cutoff, m.
      image_capacity: fluid particles inside each side-wall image's interpolant support (Ki).
      side_capacity: (fluid, side-wall) pairs listed per step, all rows together (E).
      n_side_walls: wall particles of the side walls (the rows of the side-wall image
        search; the scene counts them, :func:`jsph.scenes.count_side_walls`).
      domain_lo, domain_hi: (x, y) corners of the binning grid, m; particles outside
        are reported (never silently dropped).
      tank: (x_left, x_right, y_bottom, y_lid) wall planes of the tank, m (y_lid = inf: open).
      cg_tol: relative residual tolerance of the PPE solve.
      cg_maxiter: CG iteration cap.
      scheme: the named choice of stages, one of ``SCHEMES`` (:mod:`jsph.schemes`).
      source: PPE source term, one of ``SOURCE_TERMS``.
      free_surface: ``"hard"`` threshold or ``"soft"`` sigmoid indicator.
      soft_width: width k of the soft indicator in units of sigma0.
      dtype: ``"float32"`` or ``"float64"``.
      fluid_mass: mass of a fluid particle, kg per unit depth (``rho0 dx^2``).
      fluid_rest_density: rho0 of the fluid, kg/m^3.
      probes: the probes sampled every step, a tuple of :class:`jsph.probes.Probe`.
    """
    n: int
    n_moving: int
    dx: float
    kappa_max: float = 1.3
    capacity: int = 40
    support_capacity: int = 32
    cell_capacity: int = 16
    skin: float = 0.0
    image_capacity: int = 6
    side_capacity: int = 512
    n_side_walls: int = 0
    domain_lo: tuple = (0.0, 0.0)
    domain_hi: tuple = (1.0, 1.0)
    tank: tuple = (0.0, 1.0, 0.0, float("inf"))
    cg_tol: float = 1.0e-4
    cg_maxiter: int = 1000
    scheme: str = "jsph"
    source: str = "mixed"
    free_surface: str = "hard"
    soft_width: float = 0.01
    dtype: str = "float32"
    fluid_mass: float = 0.064
    fluid_rest_density: float = 1000.0
    probes: tuple = ()

    def __post_init__(self):
        if self.source not in SOURCE_TERMS:
            raise ValueError(f"Static.source = {self.source!r}; allowed: {SOURCE_TERMS}")
        if self.free_surface not in FREE_SURFACE_MODES:
            raise ValueError(
                f"Static.free_surface = {self.free_surface!r}; allowed: {FREE_SURFACE_MODES}")
        if self.scheme not in SCHEMES:
            raise ValueError(f"Static.scheme = {self.scheme!r}; allowed: {SCHEMES}")
        if self.dtype not in DTYPES:
            raise ValueError(f"Static.dtype = {self.dtype!r}; allowed: {DTYPES}")

    @property
    def cutoff(self) -> float:
        """Neighbour-search radius: kernel support ``2 kappa_max dx`` plus skin, m."""
        return 2.0 * self.kappa_max * self.dx + self.skin

    @property
    def float_dtype(self):
        return jnp.float64 if self.dtype == "float64" else jnp.float32

    def replace(self, **changes) -> "Static":
        return dataclasses.replace(self, **changes)
