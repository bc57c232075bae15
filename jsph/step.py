"""One ISPH step: the seed paper's predictor-corrector (eqs. 12-20), composed from physics/.

    prediction   u*_a = u^n_a + dt (g + nu lap u + artificial viscosity)    (12)-(13)
                 r*_a = r^n_a + dt u*_a                                       (14)
    density      sigma*_a = sum_b W(r*_ab), rho*_a = m_a sigma*_a             (summation)
    surface      sigma*_a < beta sigma0  ->  P_a = 0                          (8)
    PPE          div(grad P / rho*)_a = s_a  (Shao's Laplacian, CG)           (17)-(18)
    correction   u^{n+1}_a = u*_a - dt (grad P / rho*)_a                      (16), (19)
    position     r^{n+1}_a = r^n_a + dt (u^n_a + u^{n+1}_a) / 2               (20)

plus the stabilising additions the defaults switch on (README, "Changes to the seed
method"): hydrostatic-mirror bed and symmetry-image side walls with a
gravity-consistent predictor and a kinematic guard, the mixed source with a fixed relaxation time, the TIC pressure gradient,
free-floating clusters made Dirichlet, artificial viscosity between approaching fluid
pairs, Fickian shifting. Each is a :class:`~jsph.state.Static` switch or a
:class:`~jsph.state.Params` coefficient (0 = off), so the literal seed scheme remains
selectable.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from . import kernels
from .neighbors import NeighborList, make_grid, max_displacement
from .neighbors import build as build_neighbors
from .pairs import pair_geometry
from .physics import density, ppe, pressure, shifting, surface, viscosity, walls
from .state import SEDIMENT, Params, Particles, Static


@dataclass(frozen=True)
class StepInfo:
    """Per-step diagnostics (scalars) and ``end_pairs``, the pair geometry at r^{n+1} before
    the shifting correction (<= 0.1 dx)
    (reused by the rollout's diagnostics instead of a second distance pass).

    ``n_interior_flagged`` counts flags on particles :func:`surface.interior` calls
    interior: zero by construction while ``surface_geometry_check`` is on (the audit of
    the literal density threshold); ``n_interior_low_density`` counts interior particles
    below ``beta sigma0`` whatever the switch (stretched, sparse regions).
    ``image_overflow`` is set when the side-wall image list (``side_walls = "image"``)
    overflowed (reported as a neighbour-list overflow).
    ``interior_number_density`` is the mean of ``sigma^{n+1}`` over the particles with a
    complete kernel support (geometrically interior and not a free-surface neighbour, whose
    sigma is low by truncation: about 2 % one row under a flat surface), 1/m^2 (the volume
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


def reference_number_density(params: Params, static: Static):
    """``sigma0(h)`` of the full-support lattice, 1/m^2 (differentiable in kappa)."""
    h = params.kappa * static.dx
    return kernels.lattice_number_density(h, static.dx, layers=int(2 * static.kappa_max) + 2)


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


IMAGE_CUTOFF = 1.25  #: side-wall image search radius / dx (interpolant support 0.95 dx; the
#: list is built at r^n and used at r*, so the margin covers the predictor's move)


def make_step(static: Static):
    """Return ``step_fn(particles, neighbors, params, t_stop=inf) -> (particles, StepInfo)``.

    Pure and jit/vmap/grad-safe. ``neighbors`` must be built at ``particles.position``
    with ``static.cutoff`` (see :mod:`jsph.neighbors`); ``t_stop`` [s] clips the time step
    so that output times are hit exactly.
    """
    m = static.n_moving
    dx = static.dx
    image_walls = static.mirror_walls and static.side_walls == "image"
    if image_walls:
        image_grid = make_grid(static.domain_lo, static.domain_hi, IMAGE_CUTOFF * dx)
        image_capacity = max(8, static.capacity // 5)
        image_cell_capacity = max(8, static.cell_capacity // 2)
        # side-wall pairs per fluid particle: 8 on the lattice at h = 1.3 dx
        image_side_capacity = max(16, static.capacity // 3)

    def step_fn(particles: Particles, neighbors: NeighborList, params: Params, t_stop=jnp.inf):
        dtype = particles.position.dtype
        dt = time_step(particles, params, static, t_stop)
        h = params.kappa * dx
        sigma0 = reference_number_density(params, static)
        gravity_vec = jnp.stack([jnp.zeros_like(params.gravity), -params.gravity]).astype(dtype)

        position, velocity = particles.position, particles.velocity
        r_n, u_n = position[:m], velocity[:m]
        mass = particles.mass[:m]
        rho_n = particles.density[:m]

        image_overflow = jnp.asarray(False)
        if image_walls:
            # side-wall images (symmetry planes, walls.image_values) and the fluid near them
            images, side = walls.side_wall_images(position[m:], static.tank)
            image_nbrs = build_neighbors(
                jax.lax.stop_gradient(jnp.concatenate([images, r_n])), n_rows=images.shape[0],
                cutoff=IMAGE_CUTOFF * dx, grid=image_grid, capacity=image_capacity,
                cell_capacity=image_cell_capacity)
            image_idx = image_nbrs.idx - images.shape[0]  # pad and images -> < 0 or >= m
            image_idx = jnp.where(image_idx < 0, m, image_idx)
            image_overflow = image_nbrs.overflow
            wall_index = jnp.clip(neighbors.idx - m, 0, images.shape[0] - 1)

        def geometry(r_moving, wall_position):
            return pair_geometry(r_moving, jnp.concatenate([r_moving, wall_position]),
                                 neighbors.idx, h)

        # -- prediction (eqs. 12-14): gravity, laminar and artificial viscosity at r^n
        pairs_n = geometry(r_n, position[m:])
        accel = gravity_vec + viscosity.laminar(pairs_n, u_n, rho_n, mass, params.nu)
        accel = accel + viscosity.artificial(pairs_n, u_n, rho_n, mass, params.art_visc,
                                             params.sound_speed)
        u_star = u_n + dt * accel
        r_star = r_n + dt * u_star

        # -- predicted configuration: density by summation, free surface (eq. 8)
        wall_position = position[m:]
        wall_velocity = jnp.zeros((2,), dtype)
        if static.gravity_consistent_walls:
            wall_position = walls.gravity_shift(wall_position, params.gravity, dt)
            wall_velocity = dt * gravity_vec
        pairs_s = geometry(r_star, wall_position)
        sigma_star = density.number_density(pairs_s)
        rho_star = mass * sigma_star
        surf = surface.indicator(sigma_star, sigma0, params.beta, mode=static.free_surface,
                                 width=static.soft_width)
        inner = surface.interior(pairs_s, sigma_star)
        low_density = surf > 0.5
        if static.surface_geometry_check:
            surf = jnp.where(inner, 0.0, surf)
        flagged = surf > 0.5
        dirichlet = surf
        loose = jnp.zeros_like(flagged)
        if static.cluster_dirichlet:
            loose = surface.unanchored(pairs_s, flagged)
            dirichlet = jnp.maximum(surf, loose.astype(dtype))

        # the free surface (P = 0 rows) and its neighbours: their kernel support is cut
        surface_row = dirichlet > 0.5
        surface_row = surface_row | jnp.any(pairs_s.moving & surface_row[pairs_s.b], axis=1)

        # -- PPE (eqs. 17-18)
        div_u = ppe.velocity_divergence(pairs_s, u_star, sigma_star, wall_velocity)
        source = ppe.source_term(static.source, div_u_star=div_u, sigma_star=sigma_star,
                                 sigma0=sigma0, dt=dt, relaxation_time=params.relaxation_time,
                                 truncated=surface_row if static.surface_compression_only else None)
        if static.mirror_walls:
            horizontal = jnp.concatenate([jnp.zeros((m,), bool),
                                          walls.is_horizontal(position[m:], static.tank)])
            n_all = position.shape[0]
            horizontal_pair = horizontal[jnp.minimum(neighbors.idx, n_all - 1)]
            support = walls.side_wall_support(particles.acceleration[:m], params.gravity,
                                              static.side_walls)
            jump = walls.mirror_pressure_jump(pairs_s, rho_star, params.gravity, horizontal_pair,
                                              support, particles.pressure[:m])
        else:
            jump = jnp.zeros_like(pairs_s.w)
        coupling = wall_sigma = wall_rho = None
        if image_walls:
            # symmetry-plane side walls: the wall pressure is the image of the unknown
            # pressure (implicit in the PPE), the wall's volume and density those of the
            # fluid at the image (known: they do not depend on P)
            side_pair = pairs_s.wall & ~horizontal_pair
            weights, found = walls.image_weights(images, side, r_star, image_idx, dx)
            coupling, transpose_overflow = walls.image_coupling(
                side_pair, wall_index, image_idx, weights, side_capacity=image_side_capacity)
            image_overflow = image_overflow | transpose_overflow
            state = walls.image_values(weights, found,
                                       jnp.stack([sigma_star, rho_star], axis=-1), image_idx)
            known = side_pair & found[wall_index]
            wall_sigma = jnp.where(known, state[wall_index, 0], sigma_star[:, None])
            wall_rho = jnp.where(known, state[wall_index, 1], rho_star[:, None])
        p_new, info = ppe.solve(pairs_s, density=rho_star, mass=mass, source=source,
                                wall_jump=jump, dirichlet=dirichlet,
                                pressure_guess=particles.pressure[:m],
                                tol=static.cg_tol, maxiter=static.cg_maxiter, image=coupling,
                                wall_volume=None if wall_sigma is None else 1.0 / wall_sigma,
                                wall_density=wall_rho)
        if image_walls:
            jump = jnp.where(side_pair, coupling.wall_pressure(p_new)[wall_index] - p_new[:, None],
                             jump)

        # -- correction (eqs. 16, 19) with free-surface mirror doubling (eqs. 10-11)
        symmetric_rows = None
        if static.interior_difference:
            # symmetric form on the free surface and its neighbours (truncated support, where
            # the difference form underestimates grad P and the surface rows sink), at phase
            # interfaces (where it is the multi-phase-consistent form) and next to walls
            # (a wall whose pressure is the particle's own -- image or hydrostatic mirror --
            # exerts no difference-form force at any distance, so only the PPE source resists
            # the approach; the symmetric form's (P_a + P_w) term is the contact repulsion,
            # without it the bed-corner particle of the tank at rest drifts, method.md T2);
            # difference form in the bulk. With the TIC sign rule on (pressure.gradient) every
            # row at P_a < 0 takes the difference form.
            interface = jnp.any(pairs_s.moving & (pairs_s.gather(mass) != mass[:, None]), axis=1)
            symmetric_rows = surface_row | interface | jnp.any(pairs_s.wall, axis=1)
        grad_p = pressure.gradient(pairs_s, pressure=p_new, density=rho_star, mass=mass,
                                   wall_jump=jump, tic=static.tic_gradient, wall_sigma=wall_sigma,
                                   symmetric=symmetric_rows)
        if static.surface_doubling:
            grad_p = grad_p * pressure.surface_doubling(surf, sigma_star, sigma0)[:, None]
        u_new = u_star - dt * grad_p

        # -- position (eq. 20), with the kinematic wall guard
        u_old = u_n
        if static.wall_guard:
            u_new = walls.guard(r_n, u_new, static.tank, dx)
            u_old = walls.guard(r_n, u_n, static.tank, dx)
        r_new = r_n + 0.5 * dt * (u_old + u_new)

        # -- Fickian shifting at r^{n+1} (optional; A = 0 switches it off)
        pairs_new = geometry(r_new, position[m:])
        sigma_new = density.number_density(pairs_new)
        near_surface = flagged | jnp.any(pairs_new.moving & flagged[pairs_new.b], axis=1)
        delta = shifting.shift(pairs_new, sigma=sigma_new, velocity=u_new,
                               near_surface=near_surface, coefficient=params.shifting,
                               dt=dt, dx=dx)
        if static.wall_guard:
            delta = walls.guard(r_new, delta, static.tank, dx)
        r_new = r_new + delta
        # complete kernel support (volume diagnostic): interior and not cut by the surface
        full_support = surface.interior(pairs_new, sigma_new) & ~near_surface

        new = particles.replace(
            position=position.at[:m].set(r_new.astype(dtype)),
            velocity=velocity.at[:m].set(u_new.astype(dtype)),
            pressure=particles.pressure.at[:m].set(p_new.astype(dtype)),
            density=particles.density.at[:m].set((mass * sigma_new).astype(dtype)),
            acceleration=particles.acceleration.at[:m].set(((u_new - u_n) / dt).astype(dtype)),
            time=particles.time + dt,
            step=particles.step + 1,
        )
        step_info = StepInfo(
            dt=dt, cg_iterations=info.iterations, cg_residual=info.residual,
            n_free_surface=jnp.sum(flagged).astype(jnp.int32),
            n_unanchored=jnp.sum(loose).astype(jnp.int32),
            n_interior_flagged=jnp.sum(flagged & inner).astype(jnp.int32),
            n_interior_low_density=jnp.sum(low_density & inner).astype(jnp.int32),
            density_error=jnp.max(jnp.where(inner & ~surface_row,
                                            jnp.abs(sigma_star / sigma0 - 1.0), 0.0)),
            interior_number_density=(jnp.sum(jnp.where(full_support, sigma_new, 0.0))
                                     / jnp.maximum(jnp.sum(full_support), 1)),
            max_displacement=max_displacement(new.position, neighbors),
            image_overflow=image_overflow,
            max_speed=jnp.max(kernels.safe_norm(u_new)),
            max_pressure=jnp.max(p_new), min_pressure=jnp.min(p_new),
            end_pairs=pairs_new)
        return new, step_info

    return step_fn
