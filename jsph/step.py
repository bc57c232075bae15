"""One ISPH step: the seed paper's predictor-corrector (eqs. 12-20) as a composition of stages.

    dt = time_step(particles, params)                  Courant, force and viscous limits
    predicted = predict(...)                           (12)-(14)  u*, r*
    state = predicted_state(predicted, ...)            density by summation, free surface (8),
                                                       clusters, the walls at r*
    pressure, solve = pressure_solve(state, ...)       (17)-(18)  source, PPE, CG
    velocity = correct(state, pressure, ...)           (16), (19), the surface's gradient
    moved = move_and_shift(predicted, velocity, ...)   (20), Fickian shifting
    info = step_info(...)                              diagnostics

Each stage is a pure function of named inputs; the physics lives in :mod:`jsph.physics`
(one module per concept). The scheme (:mod:`jsph.schemes`, ``Static.scheme``) chooses the
wall model, the free-surface detector, the density error of the source and the pressure-
gradient form once, when the step is built; no stage branches on it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import kernels, schemes
from .neighbors import NeighborList, max_displacement
from .pairs import ETA_FACTOR, Pairs, pair_geometry
from .physics import density, ppe, shifting, surface, viscosity
from .physics.surface import FreeSurface
from .physics.walls import WallTerms
from .state import SEDIMENT, Params, Particles, Static


@dataclass(frozen=True)
class StepInfo:
    """Per-step diagnostics (scalars) and ``end_pairs``, the pair geometry at r^{n+1} before
    the shifting correction (<= 0.1 dx)
    (reused by the rollout's diagnostics instead of a second distance pass).

    ``n_interior_flagged`` counts free-surface flags on particles :func:`surface.interior`
    calls interior (the audit of the literal threshold of scheme ``"seed"``; scheme
    ``"jsph"`` never flags them); ``n_interior_low_density`` counts interior particles
    below ``beta sigma0`` in either scheme (stretched, sparse regions).
    ``image_overflow`` is set when a side-wall image list overflowed (fault
    ``FAULT_WALL_OVERFLOW``, re-allocated by the rollout); ``support_overflow`` when a row
    of the PPE matrix had more entries than ``Static.support_capacity`` (fault
    ``FAULT_OVERFLOW``, re-allocated).
    ``interior_number_density`` is the mean of ``sigma^{n+1}`` over the particles with a
    complete kernel support (geometrically interior at r* and not a free-surface neighbour at
    r^{n+1}, whose sigma is low by truncation: about 2 % one row under a flat surface), 1/m^2 (the volume
    diagnostic); ``density_error`` is taken over the same kind of particles at r*."""
    dt: jax.Array
    cg_iterations: jax.Array
    cg_residual: jax.Array
    n_free_surface: jax.Array
    n_unanchored: jax.Array
    n_interior_flagged: jax.Array
    n_interior_low_density: jax.Array
    density_error: jax.Array
    interior_number_density: jax.Array
    max_displacement: jax.Array
    image_overflow: jax.Array
    support_overflow: jax.Array
    max_speed: jax.Array
    max_pressure: jax.Array
    min_pressure: jax.Array
    end_pairs: object


jax.tree_util.register_dataclass(
    StepInfo, data_fields=list(StepInfo.__dataclass_fields__), meta_fields=[])


def phase_properties(particles: Particles, params: Params, fluid_mass, fluid_rest_density):
    """Per-particle mass and rest density from c (seed eqs. 21-22): sediment
    ``m_s = c m_f``, ``rho_s = c rho_f``; computed inside jit so c is differentiable."""
    sediment = particles.kind == SEDIMENT
    mass = jnp.where(sediment, params.c * fluid_mass, particles.mass)
    rest = jnp.where(sediment, params.c * fluid_rest_density, particles.rest_density)
    # density = m sigma: keep the number density, change the mass
    density = particles.density * (mass / particles.mass)
    dtype = particles.mass.dtype
    return particles.replace(mass=mass.astype(dtype), rest_density=rest.astype(dtype),
                             density=density.astype(dtype))


def _lattice_layers(static: Static) -> int:
    return int(2 * static.kappa_max) + 2


def reference_number_density(params: Params, static: Static):
    """``sigma0(h)`` of the full-support lattice, 1/m^2 (differentiable in kappa)."""
    h = params.kappa * static.dx
    return kernels.lattice_number_density(h, static.dx, layers=_lattice_layers(static))


def time_step(particles: Particles, params: Params, static: Static, t_stop=jnp.inf):
    """``dt = min(courant dx/|u|max, dt_max, 0.25 sqrt(h/|a|max), 0.125 h^2/nu_eff)``, shortened
    so that ``t_stop`` is reached in equal steps.

    Courant on the particle spacing (seed Table 1), the force criterion on the last
    step's acceleration, and the viscous limit including the artificial viscosity
    ``nu_av = alpha c h / 8``. Returns [] s.
    """
    m = static.n_moving
    h = params.kappa * static.dx
    u_max = jnp.max(kernels.safe_norm(particles.velocity[:m]))
    a_max = jnp.max(kernels.safe_norm(particles.acceleration[:m]))
    big = jnp.asarray(jnp.inf, particles.position.dtype)
    dt_courant = jnp.where(u_max > 0, params.courant * static.dx / jnp.where(u_max > 0, u_max, 1.0), big)
    dt_force = jnp.where(a_max > 0, 0.25 * jnp.sqrt(h / jnp.where(a_max > 0, a_max, 1.0)), big)
    nu_eff = params.nu + params.art_visc * params.sound_speed * h / 8.0
    dt_visc = 0.125 * h * h / nu_eff
    dt = jnp.minimum(jnp.minimum(dt_courant, dt_force), jnp.minimum(dt_visc, params.dt_max))
    # reach t_stop in equal steps: the remaining time is split into ceil(rest/dt) steps, so
    # no sliver step is left before an output time (a step of 1e-6 s would make the
    # div(u*)/dt source, and with it the frame's pressure, meaningless)
    rest = t_stop - particles.time
    finite = jnp.isfinite(rest) & (rest > 0)
    safe_rest = jnp.where(finite, rest, 1.0)
    # (the 1e-6 slack lets a remainder up to 1e-6 dt above the limit go in one step of
    # rest / n_left: taking min(dt, rest / n_left) there would leave a sliver of ~1e-6 dt,
    # which in float64 is above the frame-time tolerance and is stepped)
    n_left = jnp.maximum(jnp.ceil(safe_rest / dt * (1.0 - 1e-6)), 1.0)
    return jnp.where(finite, safe_rest / n_left, jnp.minimum(dt, rest))


class Predicted(NamedTuple):
    """The predictor's output (eqs. 12-14): ``r_n, u_n, u_star, r_star`` [M, 2] (m, m/s),
    ``mass`` [M] kg, ``dt`` [] s, ``sigma0`` [] 1/m^2 the rest number density at h."""
    r_n: jax.Array
    u_n: jax.Array
    mass: jax.Array
    u_star: jax.Array
    r_star: jax.Array
    dt: jax.Array
    sigma0: jax.Array


class PredictedState(NamedTuple):
    """The predicted configuration: ``pairs`` at r* (walls where the wall model puts
    them), ``sigma`` [M] 1/m^2 and ``density`` [M] kg/m^3 by summation, the marks of the
    free surface (:class:`~jsph.physics.surface.FreeSurface`), the walls' terms
    (:class:`~jsph.physics.walls.WallTerms`), ``wall_velocity`` [2] m/s and, for a scheme
    with the physical-surface condition, the sums over each row's ghost points
    (:func:`jsph.kernels.half_lattice_sums`; else None)."""
    pairs: Pairs
    sigma: jax.Array
    density: jax.Array
    surface: FreeSurface
    walls: WallTerms
    wall_velocity: jax.Array
    ghost_sums: tuple | None


class Moved(NamedTuple):
    """The end of the step: ``position``, ``velocity`` [M, 2] at n+1; ``pairs`` and
    ``sigma`` [M] at r^{n+1} before the shifting correction (<= 0.1 dx); ``near_surface``
    [M] bool, free-surface particles and their neighbours there."""
    position: jax.Array
    velocity: jax.Array
    pairs: Pairs
    sigma: jax.Array
    near_surface: jax.Array


def _pairs(r_moving, wall_position, neighbors: NeighborList, h) -> Pairs:
    return pair_geometry(r_moving, jnp.concatenate([r_moving, wall_position]), neighbors.idx, h)


def predict(particles: Particles, neighbors: NeighborList, params: Params, static: Static,
            dt) -> Predicted:
    """Eqs. 12-14: ``u* = u^n + dt (g + nu lap u + artificial viscosity)`` at r^n,
    ``r* = r^n + dt u*`` (walls are fixed, no-slip mirrors for the viscous terms)."""
    m, dtype = static.n_moving, particles.position.dtype
    r_n, u_n = particles.position[:m], particles.velocity[:m]
    mass, rho_n = particles.mass[:m], particles.density[:m]
    pairs_n = _pairs(r_n, particles.position[m:], neighbors, params.kappa * static.dx)
    gravity = jnp.stack([jnp.zeros_like(params.gravity), -params.gravity]).astype(dtype)
    accel = gravity + viscosity.laminar(pairs_n, u_n, rho_n, mass, params.nu)
    accel = accel + viscosity.artificial(pairs_n, u_n, rho_n, mass, params.art_visc,
                                         params.sound_speed)
    u_star = u_n + dt * accel
    return Predicted(r_n=r_n, u_n=u_n, mass=mass, u_star=u_star, r_star=r_n + dt * u_star,
                     dt=dt, sigma0=reference_number_density(params, static))


def predicted_state(predicted: Predicted, particles: Particles, neighbors: NeighborList,
                    params: Params, static: Static, scheme, wall_model) -> PredictedState:
    """Density by summation at r*, ``rho*_a = m_a sum_b W(r*_ab)``; the free surface
    (eq. 8, :attr:`Scheme.free_surface`); the walls' PPE and gradient terms (wall model)."""
    m = static.n_moving
    wall_position, wall_velocity = wall_model.predicted(particles.position[m:], params.gravity,
                                                        predicted.dt)
    pairs = _pairs(predicted.r_star, wall_position, neighbors, params.kappa * static.dx)
    sigma = density.number_density(pairs)
    rho = predicted.mass * sigma
    marks = scheme.free_surface(pairs, sigma, predicted.sigma0, params.beta,
                                mode=static.free_surface, width=static.soft_width)
    wall_terms = wall_model.terms(pairs=pairs, wall_position=particles.position[m:],
                                  r_n=predicted.r_n, r_star=predicted.r_star, idx=neighbors.idx,
                                  sigma=sigma, density=rho, pressure_prev=particles.pressure[:m],
                                  gravity=params.gravity)
    ghost_sums = None
    if scheme.surface_diagonal is not None:
        marks = surface.physical_surface(pairs, sigma, marks, static.dx, wall_terms.air_pair)
        h = params.kappa * static.dx
        ghost_sums = kernels.half_lattice_sums(marks.distance, h, static.dx, ETA_FACTOR * h,
                                               layers=_lattice_layers(static))
    return PredictedState(pairs=pairs, sigma=sigma, density=rho, surface=marks,
                          walls=wall_terms, wall_velocity=wall_velocity, ghost_sums=ghost_sums)


def _surface_condition(state: PredictedState, predicted: Predicted, density, scheme):
    """The scheme's free-surface condition in the PPE: ``(diagonal [M], wall_scale [M, K])``,
    or ``(None, None)`` (P = 0 rows, eliminated). The ghost points of the physical surface
    take the place of the side-wall pairs whose image is in the air."""
    if scheme.surface_diagonal is None:
        return None, None
    diagonal = scheme.surface_diagonal(state.surface, density=density, mass=predicted.mass,
                                       sigma0=predicted.sigma0, shao=state.ghost_sums[0])
    air = state.walls.air_pair
    scale = None if air is None else 1.0 - state.surface.ghost[:, None] * air
    return diagonal, scale


def pressure_solve(state: PredictedState, predicted: Predicted, pressure_guess, params: Params,
                   static: Static, scheme):
    """Eqs. 17-18: the source ``s_a`` (``Static.source``) and the PPE
    ``div(grad P / rho) = s`` with Shao's Laplacian, solved by CG; the free-surface condition
    is the scheme's (``"seed"``: P = 0 on the free-surface particles; ``"jsph"``: P = 0 at
    the physical surface, half a spacing outside them, with rest-state weights). Returns
    pressure [M] Pa and :class:`~jsph.physics.ppe.SolveInfo`."""
    pairs, walls = state.pairs, state.walls
    div_u = ppe.velocity_divergence(pairs, predicted.u_star, state.sigma, state.wall_velocity,
                                     walls.normal)
    source = ppe.source_term(
        static.source, div_u_star=div_u, dt=predicted.dt, relaxation_time=params.relaxation_time,
        density_error=scheme.density_error(state.sigma, predicted.sigma0, state.surface,
                                           params.beta))
    density, wall_volume, wall_density = scheme.ppe_state(state, predicted)
    diagonal, wall_scale = _surface_condition(state, predicted, density, scheme)
    return ppe.solve(pairs, density=density, mass=predicted.mass, source=source,
                     wall_jump=walls.jump, dirichlet=state.surface.dirichlet,
                     pressure_guess=pressure_guess, tol=static.cg_tol, maxiter=static.cg_maxiter,
                     image=walls.image, wall_volume=wall_volume,
                     wall_density=wall_density, support_capacity=static.support_capacity,
                     surface_diagonal=diagonal, wall_scale=wall_scale)


def correct(state: PredictedState, predicted: Predicted, p_new, params: Params, static: Static,
            scheme, wall_model):
    """Eqs. 16, 19: ``u^{n+1} = u* - dt (grad P / rho*)`` (:attr:`Scheme.pressure_gradient`:
    at the free surface ``"seed"`` doubles it by the mirrored virtual particle, eqs. 10-11,
    ``"jsph"`` completes the support with the physical surface's ghost points). Returns
    [M, 2] m/s."""
    moment = kernels.lattice_gradient_moment(params.kappa * static.dx, static.dx,
                                             layers=_lattice_layers(static))
    grad_p = scheme.pressure_gradient(
        state.pairs, state.surface, pressure=p_new, density=state.density, mass=predicted.mass,
        wall_jump=wall_model.gradient_jump(state.walls, p_new), wall_sigma=state.walls.wall_sigma,
        sigma0=predicted.sigma0, ghost_sums=state.ghost_sums, moment=moment,
        air_pair=state.walls.air_pair)
    return predicted.u_star - predicted.dt * grad_p


def move_and_shift(predicted: Predicted, state: PredictedState, velocity, particles: Particles,
                   neighbors: NeighborList, params: Params, static: Static, wall_model) -> Moved:
    """Eq. 20, ``r^{n+1} = r^n + dt (u^n + u^{n+1}) / 2`` (both velocities through the wall
    guard), then Fickian shifting at r^{n+1} (tangential on the free surface, none on the rows
    next to it; A = 0: off)."""
    r_n, dt, dx = predicted.r_n, predicted.dt, static.dx
    velocity = wall_model.guard(r_n, velocity)
    r_new = r_n + 0.5 * dt * (wall_model.guard(r_n, predicted.u_n) + velocity)
    pairs = _pairs(r_new, particles.position[static.n_moving:], neighbors, params.kappa * dx)
    sigma = density.number_density(pairs)
    flagged = state.surface.free_surface
    near_surface = flagged | jnp.any(pairs.moving & flagged[pairs.b], axis=1)
    delta = shifting.shift(pairs, sigma=sigma, velocity=velocity, free_surface=flagged,
                           near_surface=near_surface, coefficient=params.shifting, dt=dt, dx=dx)
    r_new = r_new + wall_model.guard(r_new, delta)
    return Moved(position=r_new, velocity=velocity, pairs=pairs, sigma=sigma,
                 near_surface=near_surface)


def advance_particles(particles: Particles, predicted: Predicted, moved: Moved, p_new,
                      static: Static) -> Particles:
    """The state at n+1 (walls unchanged); density ``m sigma^{n+1}`` before the shift and the
    step's acceleration ``(u^{n+1} - u^n)/dt`` (the force criterion of the next dt)."""
    m, dtype, dt = static.n_moving, particles.position.dtype, predicted.dt

    def moving(field, value):
        return field.at[:m].set(value.astype(dtype))

    return particles.replace(
        position=moving(particles.position, moved.position),
        velocity=moving(particles.velocity, moved.velocity),
        pressure=moving(particles.pressure, p_new),
        density=moving(particles.density, predicted.mass * moved.sigma),
        acceleration=moving(particles.acceleration, (moved.velocity - predicted.u_n) / dt),
        time=particles.time + dt, step=particles.step + 1)


def complete_support(marks, moved: Moved):
    """The particles with a complete kernel support, [M] bool (the volume diagnostic's set):
    geometrically interior at r* (the step moves a particle by <= 0.1 dx; a second interior
    pass at r^{n+1} cost 5 % of the step) and no free-surface neighbour at r^{n+1}."""
    return marks.interior & ~moved.near_surface


def step_info(predicted: Predicted, state: PredictedState, solve: ppe.SolveInfo, moved: Moved,
              p_new, new: Particles, neighbors: NeighborList) -> StepInfo:
    """Per-step diagnostics (:class:`StepInfo`)."""
    marks = state.surface
    count = lambda mask: jnp.sum(mask).astype(jnp.int32)  # noqa: E731
    full_support = complete_support(marks, moved)
    return StepInfo(
        dt=predicted.dt, cg_iterations=solve.iterations, cg_residual=solve.residual,
        n_free_surface=count(marks.free_surface), n_unanchored=count(marks.cluster),
        n_interior_flagged=count(marks.free_surface & marks.interior),
        n_interior_low_density=count(marks.below_threshold & marks.interior),
        density_error=jnp.max(jnp.where(marks.interior & ~marks.cut_support,
                                        jnp.abs(state.sigma / predicted.sigma0 - 1.0), 0.0)),
        interior_number_density=(jnp.sum(jnp.where(full_support, moved.sigma, 0.0))
                                 / jnp.maximum(jnp.sum(full_support), 1)),
        max_displacement=max_displacement(new.position, neighbors),
        image_overflow=state.walls.overflow, support_overflow=solve.overflow,
        max_speed=jnp.max(kernels.safe_norm(moved.velocity)),
        max_pressure=jnp.max(p_new), min_pressure=jnp.min(p_new), end_pairs=moved.pairs)


def make_step(static: Static):
    """Return ``step_fn(particles, neighbors, params, t_stop=inf) -> (particles, StepInfo)``.

    Pure and jit/vmap/grad-safe. ``neighbors`` must be built at ``particles.position``
    with ``static.cutoff`` (see :mod:`jsph.neighbors`); ``t_stop`` [s] clips the time step
    so that output times are hit exactly. The scheme's stages (``static.scheme``) are
    chosen here, once.
    """
    scheme = schemes.get(static.scheme)
    wall_model = scheme.walls(static)
    m = static.n_moving

    def step_fn(particles: Particles, neighbors: NeighborList, params: Params, t_stop=jnp.inf):
        dt = time_step(particles, params, static, t_stop)
        predicted = predict(particles, neighbors, params, static, dt)
        state = predicted_state(predicted, particles, neighbors, params, static, scheme,
                                wall_model)
        p_new, solve = pressure_solve(state, predicted, particles.pressure[:m], params, static,
                                      scheme)
        velocity = correct(state, predicted, p_new, params, static, scheme, wall_model)
        moved = move_and_shift(predicted, state, velocity, particles, neighbors, params, static,
                               wall_model)
        new = advance_particles(particles, predicted, moved, p_new, static)
        return new, step_info(predicted, state, solve, moved, p_new, new, neighbors)

    return step_fn
