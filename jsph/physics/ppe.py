"""Pressure Poisson equation (seed eq. 17) with Shao's Laplacian (eq. 18), solved by CG.

Shao & Lo (2003) discretise ``div(grad P / rho)_a`` as

    L_a(P) = sum_b m_b 8 / (rho_a + rho_b)^2 (P_a - P_b) F_ab,
    F_ab = r_ab . grad_a W_ab / (r_ab^2 + eta^2) <= 0,   eta = 0.1 h.

The solver uses its multi-phase volume form (docs/method.md, "Multi-phase operators"), Shao's for equal masses
and densities, ``L_a(P) = sum_b V_b 4/(rho_a + rho_b) (P_a - P_b) F_ab`` with ``V_b = m_b/rho_b``;
multiplying row a by ``-V_a`` gives the symmetric weighted graph Laplacian

    sum_b w_ab (P_a - P_b) = -V_a s_a,   w_ab = -4 V_a V_b F_ab / (rho_a + rho_b) = w_ba >= 0,

which is SPD once the Dirichlet (free-surface) rows are eliminated -- the property CG
needs, also when masses differ between phases. Free-surface rows are eliminated
symmetrically, in a form that also admits a soft indicator s in [0, 1]
(docs/method.md, "Differentiability"): solve ``[(I-S) A (I-S) + S] q = (I-S) b`` and set ``P = (I-S) q``.

Wall neighbours are either hydrostatic mirrors of particle a (mass m_a, density rho_a,
``P_w = P_a + J_aw``: a known jump, moved to the right-hand side) or symmetry images
(side walls: ``P_w`` is the fluid pressure at the wall particle's mirror image, an
implicit coupling in symmetric least-squares form); see :mod:`jsph.physics.walls` and
:func:`solve`. Either way the matrix stays symmetric.

Source terms ``s_a`` (right-hand side of ``L(P) = s``), all relative to each particle's
own rest state (phase-blind number density):

* ``density_invariant`` (Shao & Lo 2003): ``(sigma0 - sigma*_a) / (sigma0 dt^2)``.
* ``divergence_free`` (M-I-SPH continuity form; Cummins & Rudman 1999):
  ``div u*_a / dt`` with ``div u*_a = -sum_b V_b u*_ab . grad_a W_ab``, ``V_b = 1/sigma_b``.
* ``mixed`` (Asai et al. 2012, with a fixed relaxation time tau for their weight,
  ``alpha = dt / tau``): ``div u*_a / dt + (sigma0 - sigma*_a) / (sigma0 tau dt)``. The
  projection leaves ``div u^{n+1} = -(sigma0 - sigma*)/(sigma0 tau)``, so a density error
  decays as ``exp(-t / tau)`` whatever the time step (docs/method.md, "Pressure Poisson
  equation").

Near the free surface (the P = 0 rows and their neighbours, whose kernel support the
surface cuts) ``sigma*`` is low by truncation -- about 2 % one row in on the lattice --
not by expansion, so scheme ``"jsph"`` takes the density error there as compression only,
``min(sigma0 - sigma*, 0)``, and elsewhere counts a deficit only up to ``1 - beta``, the one
the free-surface detector allows a particle it calls interior (jsph's own bound, no paper's;
:func:`density_error_near_surface`; docs/method.md, "Pressure at the free surface"). Read as
expansion, the truncation deficit is a sink ``0.02 / (tau dt)`` under every free surface:
with tau proportional to dx it offsets the pressure under the dam-break column at every dx,
pulls the upper face inward at the start, and grows relative to the near-surface pressures
(proportional to dx) as dx shrinks.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from jax import lax

from .. import neighbors
from ..pairs import Pairs


def shao_laplacian(pairs: Pairs, pressure, density, mass):
    """``L_a(P)`` over moving neighbours only (Shao & Lo eq. 18), [M] in Pa/(kg/m^3)/m^2.

    Walls are left out: this is the operator as written, used by the unit tests
    (tests/test_operators.py: Laplacian of y^2 is 1.961 in the interior, half at a flat surface).
    """
    p_ab = pressure[:, None] - pairs.gather(pressure)
    rho_sum = density[:, None] + pairs.gather(density)
    return pairs.sum_moving(pairs.gather(mass) * 8.0 / rho_sum**2 * p_ab * pairs.f_ab)


def pair_weights(pairs: Pairs, density, mass, wall_volume=None, wall_density=None):
    """SPD pair weights: moving ``w_ab`` and wall-mirror ``w_aw`` [M, K] (>= 0), m^4/(kg/m^3)/m^2.

    Volume form ``w_ab = -4 V_a V_b F_ab / (rho_a + rho_b)`` with ``V = m / rho = 1/sigma``
    (docs/method.md): row a of ``L_a(P) = sum_b V_b 4/(rho_a + rho_b) (P_a - P_b) F_ab``
    times ``-V_a``. For equal masses and densities it is Shao's ``m_b 8/(rho_a + rho_b)^2``
    (up to the row scale; in general they agree to first order in the density variation); at a
    sediment/water interface Shao's ``m_b / rho_bar`` volume factor is off by
    ``2c/(1+c)`` (45 % at c = 2.65), this one uses each neighbour's true volume and the
    flux-continuous harmonic mean ``2/(rho_a + rho_b)`` of ``1/rho``. Wall mirrors have
    ``V_a, rho_a`` unless ``wall_volume``, ``wall_density`` [M, K] give the wall's own
    (symmetry-image walls: the state of the fluid at the image)."""
    volume = mass / density
    rho_sum = density[:, None] + pairs.gather(density)
    w_moving = jnp.where(
        pairs.moving, -4.0 * volume[:, None] * pairs.gather(volume) * pairs.f_ab / rho_sum, 0.0)
    if wall_volume is None:
        w_wall = jnp.where(pairs.wall, -2.0 * (volume**2 / density)[:, None] * pairs.f_ab, 0.0)
    else:
        w_wall = jnp.where(pairs.wall, -4.0 * volume[:, None] * wall_volume * pairs.f_ab
                           / (density[:, None] + wall_density), 0.0)
    return w_moving, w_wall


def predicted_state_weights(state, predicted):
    """Scheme ``"seed"``: the PPE's densities and volumes are the predicted ones (Shao & Lo):
    ``(rho* [M], wall volume [M, K] or None, wall density [M, K] or None)``."""
    return state.density, state.walls.wall_volume, state.walls.wall_density


def rest_state_weights(state, predicted):
    """Scheme ``"jsph"``: the PPE's densities and volumes are each phase's rest values,
    ``rho0_a = m_a sigma0``, ``V = 1/sigma0`` (the walls' too: an image wall has the rest
    density of the fluid at its image). Near the free surface ``sigma*`` is low by
    truncation, which inflates ``V = 1/sigma*`` and deflates ``rho*``: with the predicted
    values the surface rows' weights grow towards the surface (at h = 1.3 dx the row weight
    is 24 % above the bulk's on the top row) and the Laplacian of a linear field is not
    zero one row in; with the rest values the weights are geometric (Shao's ``F_ab``
    times constants), which the physical-surface condition needs
    (:func:`jsph.physics.surface.physical_surface_diagonal`). Returns as
    :func:`predicted_state_weights`."""
    sigma0 = predicted.sigma0
    walls = state.walls
    wall_volume = wall_density = None
    if walls.wall_volume is not None:
        wall_volume = jnp.full_like(walls.wall_volume, 1.0 / sigma0)
        wall_density = walls.wall_density * sigma0 / walls.wall_sigma
    return predicted.mass * sigma0, wall_volume, wall_density


def velocity_divergence(pairs: Pairs, velocity, sigma, wall_velocity, wall_normal=None):
    """``div u_a = -sum_b V_b (u_a - u_b) . grad_a W_ab``, ``V_b = 1/sigma_b``; walls are
    mirror images with ``V = 1/sigma_a`` moving at ``wall_velocity`` [2]. Returns [M] 1/s.

    ``wall_normal`` [M, K, 2] (the unit normal of each pair's wall, or None): only the
    wall-normal part of ``u_a - u_w`` enters, the wall is free-slip in the continuity
    equation (:class:`jsph.physics.walls.MirrorWalls`). Along a flat wall the tangential
    part sums to zero in the continuum but not over the wall's particle lattice: a particle
    sliding along it at speed v reads a divergence that oscillates with period dx, a
    pressure pulse at v / dx (docs/method.md, "Walls")."""
    u_ab = velocity[:, None, :] - pairs.gather(velocity)
    moving = jnp.sum(u_ab * pairs.grad_w, axis=-1) / pairs.gather(sigma)
    u_aw = velocity[:, None, :] - wall_velocity
    if wall_normal is not None:
        u_aw = jnp.sum(u_aw * wall_normal, axis=-1, keepdims=True) * wall_normal
    wall = jnp.sum(u_aw * pairs.grad_w, axis=-1) / sigma[:, None]
    return -(pairs.sum_moving(moving) + pairs.sum_wall(wall))


def density_error(sigma_star, sigma0, surface=None, beta=None):
    """Relative density error ``(sigma0 - sigma*_a) / sigma0`` [M] (scheme ``"seed"``)."""
    return (sigma0 - sigma_star) / sigma0


def density_error_near_surface(sigma_star, sigma0, surface, beta):
    """Scheme ``"jsph"``: :func:`density_error`, but compression only
    (``min(sigma0 - sigma*, 0) / sigma0``) on the rows whose support the free surface cuts
    (``surface.cut_support``, :class:`~jsph.physics.surface.FreeSurface`): there ``sigma*``
    is low by truncation, not by expansion (module docstring); on the other rows a deficit
    counts up to ``1 - beta``: beyond it the particle is sparse enough to be a surface, and is
    interior only because its support is closed (an aerated patch), where relaxing the full
    deficit in ``tau`` is a suction that injects energy (docs/method.md, "Pressure at the
    free surface")."""
    error = density_error(sigma_star, sigma0)
    return jnp.where(surface.cut_support, jnp.minimum(error, 0.0), jnp.minimum(error, 1.0 - beta))


def source_term(kind: str, *, div_u_star, density_error, dt, relaxation_time):
    """PPE right-hand side s_a [M] in 1/s^2 (see module docstring).

    Args: kind one of ``SOURCE_TERMS``; div_u_star [M] 1/s; density_error [M] the relative
    error ``(sigma0 - sigma*)/sigma0`` of the scheme (:func:`density_error`,
    :func:`density_error_near_surface`); dt [] s; relaxation_time [] s (mixed source)."""
    if kind == "density_invariant":
        return density_error / dt**2
    if kind == "divergence_free":
        return div_u_star / dt
    if kind == "mixed":
        return div_u_star / dt + density_error / (relaxation_time * dt)
    raise ValueError(f"unknown source term {kind!r}")


@dataclass(frozen=True)
class SolveInfo:
    """CG diagnostics: iterations [], relative residual [] (true residual, recomputed), and
    ``overflow`` [] bool: a row had more moving neighbours inside the kernel support than
    the matrix's row capacity (reported as a neighbour-list overflow, which re-allocates)."""
    iterations: jax.Array
    residual: jax.Array
    overflow: jax.Array


jax.tree_util.register_dataclass(SolveInfo, data_fields=["iterations", "residual", "overflow"],
                                 meta_fields=[])


def support_rows(pairs: Pairs, w_moving, capacity: int | None):
    """The matrix's off-diagonal entries packed per row: the moving pairs inside the kernel
    support (``pairs.moving``), ``capacity`` slots per row (None: all K).

    The neighbour list's K slots include the skin and the wall pairs: about 20 of the 48
    slots of a dam-break row hold a moving neighbour inside 2h. Packing them once per step
    makes each CG iteration gather ``capacity`` values per row instead of K; the
    arithmetic is the same (docs/performance.md). Returns ``(columns, weights, overflow)``:
    [M, C] int32 moving indices (pad 0, weight 0), [M, C] weights taken from ``w_moving``
    [M, K] (a gather: differentiable in the weights), [] bool a row had more than C."""
    if capacity is None or capacity >= w_moving.shape[1]:
        return pairs.b, w_moving, jnp.asarray(False)
    safe, used, count = neighbors.packed_slots(pairs.moving, capacity)
    columns = jnp.where(used, jnp.take_along_axis(pairs.b, safe, axis=1), 0)
    weights = jnp.where(used, jnp.take_along_axis(w_moving, safe, axis=1), 0.0)
    return columns, weights, jnp.max(count, initial=0) > capacity


def _pcg(matvec, b, inv_diag, threshold_norm, maxiter):
    """Jacobi-preconditioned CG from x = 0; stops at ``|r| <= threshold_norm`` or ``maxiter``."""
    threshold = threshold_norm * threshold_norm
    x = jnp.zeros_like(b)
    r = b
    z = inv_diag * r
    p = z
    rz = jnp.vdot(r, z)

    def cond(state):
        _, r, _, _, k = state
        return (jnp.vdot(r, r) > threshold) & (k < maxiter)

    def body(state):
        x, r, p, rz, k = state
        ap = matvec(p)
        alpha = rz / jnp.where(jnp.vdot(p, ap) == 0.0, 1.0, jnp.vdot(p, ap))
        x = x + alpha * p
        r = r - alpha * ap
        z = inv_diag * r
        rz_new = jnp.vdot(r, z)
        p = z + (rz_new / jnp.where(rz == 0.0, 1.0, rz)) * p
        return x, r, p, rz_new, k + 1

    x, r, _, _, k = lax.while_loop(cond, body, (x, r, p, rz, jnp.array(0, jnp.int32)))
    return x, k


def operator(pairs: Pairs, *, density, mass, dirichlet, image=None, wall_volume=None,
             wall_density=None, support_capacity: int | None = None, surface_diagonal=None,
             wall_scale=None):
    """The PPE matrix ``A = (I-S) (L + D) (I-S) + S`` as a matvec (module docstring; arguments
    as :func:`solve`). Returns ``(matvec, diag, w_wall, overflow)``: ``matvec(q)`` [M] -> [M],
    the diagonal [M] (Jacobi preconditioner), the wall-pair weights [M, K] of the known
    (bed/lid) jumps on the right-hand side (zero on the image pairs) and the row-capacity
    overflow flag of :func:`support_rows`."""
    w_moving, w_wall = pair_weights(pairs, density, mass, wall_volume, wall_density)
    if wall_scale is not None:
        w_wall = w_wall * wall_scale
    m = density.shape[0]
    keep = 1.0 - dirichlet
    row_weight = jnp.sum(w_moving, axis=1)
    if surface_diagonal is not None:
        row_weight = row_weight + surface_diagonal
    columns, weights, overflow = support_rows(pairs, w_moving, support_capacity)
    if image is None:
        image_term = None
        image_diag = 0.0
    else:
        # an image without fluid (air, P_w = 0) has no reciprocal pair: count it twice so its
        # row term is w_aw (P_a - 0), as for a found image on the lattice
        air = jnp.sum(image.weights, axis=1) == 0.0
        w_edge = image.compact(w_wall) * jnp.where(air[image.image_row], 2.0, 1.0)  # [E]
        w_wall = jnp.where(image.pair, 0.0, w_wall)

        def image_term(p):
            mismatch = w_edge * (p[image.row] - image.edge_image_pressure(p))
            return 0.5 * (image.to_rows(mismatch, m) - image.to_images(mismatch, m))

        image_diag = 0.5 * (image.to_rows(w_edge, m) + image.to_images(w_edge, m, power=2))

    def laplacian(p):
        # row-sum form sum_b w_ab P_a - sum_b w_ab P_b: one gather-reduce per iteration
        lap = row_weight * p - jnp.sum(weights * p[columns], axis=1)
        return lap if image_term is None else lap + image_term(p)

    def matvec(q):
        return keep * laplacian(keep * q) + dirichlet * q

    diag = keep**2 * (row_weight + image_diag) + dirichlet
    return matvec, diag, w_wall, overflow


def solve(pairs: Pairs, *, density, mass, source, wall_jump, dirichlet, pressure_guess,
          tol: float, maxiter: int, image=None, wall_volume=None, wall_density=None,
          support_capacity: int | None = None, surface_diagonal=None, wall_scale=None):
    """Solve the PPE for the moving particles' pressure [M] Pa.

    Args:
      density: [M] rho*_a; mass: [M] m_a; source: [M] s_a;
      wall_jump: [M, K] ``P_w - P_a`` on wall pairs (0 for plain Neumann);
      image: optional :class:`~jsph.physics.walls.ImageCoupling`, the side-wall pairs
        whose wall pressure is the image ``P_w = sum_f s_wf P_f`` of the unknown pressure
        (symmetry-plane walls). The coupling enters as the gradient of
        ``1/4 sum_(a,w) w_aw (P_a - P_w)^2``, a sum of squares, so the matrix stays
        symmetric positive (semi-)definite; on the lattice (``P_w`` = the pressure of the
        fluid particle at the image) it is exactly ``sum_w w_aw (P_a - P_w)`` in every row;
      wall_volume, wall_density: optional [M, K] wall volume and density (see
        :func:`pair_weights`);
      dirichlet: [M] indicator S in [0, 1] (1: P = 0);
      surface_diagonal: optional [M] >= 0, a diagonal added to the Laplacian's rows (the
        physical-surface condition, :func:`jsph.physics.surface.physical_surface_diagonal`);
      wall_scale: optional [M, K] factor on the wall pairs' weights (the physical surface
        replaces the side-wall pairs whose image is in the air by its ghost points);
      support_capacity: row capacity of the packed matrix (:func:`support_rows`; None: K);
      pressure_guess: [M] warm start (previous pressure), used as a correction from
        zero so the implicit adjoint solve is not corrupted (a warm start passed into the
        differentiated solve would enter its adjoint).
    Returns: pressure [M], :class:`SolveInfo`.
    """
    matvec, diag, w_wall, overflow = operator(
        pairs, density=density, mass=mass, dirichlet=dirichlet, image=image,
        wall_volume=wall_volume, wall_density=wall_density, support_capacity=support_capacity,
        surface_diagonal=surface_diagonal, wall_scale=wall_scale)
    keep = 1.0 - dirichlet
    rhs = keep * (-(mass / density) * source + jnp.sum(w_wall * wall_jump, axis=1))
    inv_diag = lax.stop_gradient(jnp.where(diag > 0.0, 1.0 / jnp.where(diag > 0, diag, 1.0), 1.0))

    q0 = lax.stop_gradient(keep * pressure_guess)
    residual0 = rhs - matvec(q0)

    rhs_norm = lax.stop_gradient(jnp.sqrt(jnp.vdot(rhs, rhs)))

    # The warm-started correction must reach |rhs - A q| <= tol |rhs| (not tol |residual0|,
    # which would over-solve a good guess); the adjoint solve is relative to its own rhs.
    def forward_solve(mv, b):
        return _pcg(mv, b, inv_diag, tol * rhs_norm, maxiter)

    def adjoint_solve(mv, b):
        return _pcg(mv, b, inv_diag, tol * jnp.sqrt(jnp.vdot(b, b)), maxiter)

    dq, iterations = lax.custom_linear_solve(
        matvec, residual0, solve=forward_solve, transpose_solve=adjoint_solve,
        symmetric=True, has_aux=True)
    q = q0 + dq
    true_res = lax.stop_gradient(rhs - matvec(q))
    rel = jnp.sqrt(jnp.vdot(true_res, true_res)) / jnp.where(rhs_norm > 0, rhs_norm, 1.0)
    return keep * q, SolveInfo(iterations=iterations, residual=rel, overflow=overflow)
