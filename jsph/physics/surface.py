"""The free surface, in one place: detection (seed eq. 8), free-floating clusters, where the
water's physical surface is (:func:`physical_surface`, half a spacing outside the surface
particles) and its condition in the PPE (:func:`physical_surface_diagonal`), and the
:class:`FreeSurface` record every later stage reads.

A moving particle is on the free surface when its predicted number density is below
``beta`` times the rest value, ``sigma*_a < beta sigma0`` (phase-blind, so a
sediment/water interface is never flagged). Wall particles are never flagged.

``soft`` mode replaces the step by ``s_a = sigmoid((beta sigma0 - sigma*_a) / (k sigma0))``
so that derivatives with respect to beta exist (docs/method.md, "Differentiability"); the
boolean marks derived from it (``> 0.5``) are frozen-mask derivatives.

Two detectors, one per scheme:

* :func:`density_threshold` (``"seed"``): eq. 8 as written.
* :func:`open_support` (``"jsph"``): eq. 8 **and** a geometrically open kernel support
  (:func:`interior`): interior particles of a stretching front reach ``sigma*/sigma0 =
  0.91-0.95`` before the impact, and a P = 0 hole inside the water is unphysical. Clusters
  with no free-surface node (:func:`unanchored`) get P = 0: their pure-Neumann PPE block is
  singular.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from .. import kernels
from ..pairs import Pairs


def indicator(sigma, sigma0, beta, *, mode: str = "hard", width: float = 0.01):
    """Free-surface indicator s_a in [0, 1], [M]. ``hard``: 1.0 where sigma < beta sigma0."""
    if mode == "hard":
        return (sigma < beta * sigma0).astype(sigma.dtype)
    return jax.nn.sigmoid((beta * sigma0 - sigma) / (width * sigma0))


def unanchored(pairs: Pairs, dirichlet):
    """Moving particles in clusters that contain no Dirichlet (free-surface) node, [M] bool.

    Walls are pure Neumann, so such a cluster has a singular PPE block (constant null
    space: CG on it does not converge (docs/method.md, "Free surface").
    The flag ``anchored`` is propagated over the moving-neighbour graph to a fixed point.
    Integer/boolean only: carries no gradient.
    """
    dirichlet = lax.stop_gradient(dirichlet)

    def spread(state):
        anchored, _, it = state
        reached = anchored | jnp.any(pairs.moving & anchored[pairs.b], axis=1)
        return reached, jnp.any(reached != anchored), it + 1

    anchored, _, _ = lax.while_loop(
        lambda s: s[1] & (s[2] < dirichlet.shape[0]), spread,
        (dirichlet, jnp.array(True), jnp.array(0)))
    return ~anchored


def position_divergence(pairs: Pairs, sigma):
    """``div r_a = -sum_b V_b r_ab . grad_a W_ab`` (V_b = 1/sigma_b; walls 1/sigma_a), [M].

    About 2 (the dimension) for a full support and about 1 on a flat free surface; a
    geometric measure of missing neighbours, independent of compression. Used to tell
    *interior* particles (div r >= 1.5, the SPHinXsys threshold 0.75 x dim) when counting
    false free-surface flags.
    """
    r_dot = jnp.sum(pairs.r_ab * pairs.grad_w, axis=-1)
    return -(pairs.sum_moving(r_dot / pairs.gather(sigma)) + pairs.sum_wall(r_dot / sigma[:, None]))


INTERIOR_DIVERGENCE = 1.5
INTERIOR_GRADIENT = 0.3


def kernel_gradient_sum(pairs: Pairs, sigma, wall=None):
    """``g_a = sum_b V_b grad_a W_ab`` [M, 2] 1/m (walls: mirror volume 1/sigma_a; ``wall``
    [M, K] the wall pairs to count, default all).

    Zero for a full, symmetric support; about ``0.5/h``-``0.9/h`` on a free surface (it points
    into the fluid)."""
    wall = pairs.wall if wall is None else wall
    volume = jnp.where(pairs.moving, 1.0 / pairs.gather(sigma), 0.0) + jnp.where(
        wall, 1.0 / sigma[:, None], 0.0)
    return jnp.sum(volume[..., None] * pairs.grad_w, axis=1)


def interior(pairs: Pairs, sigma):
    """Geometrically interior particles, [M] bool: ``div r >= 1.5`` and ``|g| h < 0.3``.

    Independent of the density threshold, so it can audit it: a particle flagged free
    surface while interior is a *false* flag. On the initial lattice every
    particle of the top row and side has ``|g| h >= 0.53`` and every particle two rows in
    ``<= 0.07`` (h = 1.3 dx)."""
    g = kernel_gradient_sum(pairs, sigma)
    g_norm = kernels.safe_norm(g)
    return (position_divergence(pairs, sigma) >= INTERIOR_DIVERGENCE) & (
        g_norm * pairs.h < INTERIOR_GRADIENT)


class FreeSurface(NamedTuple):
    """What the free-surface stage marks in the predicted configuration, [M] each.

    Attributes:
      indicator: float in [0, 1], the free-surface particles ``s_a`` (1: on the surface).
      dirichlet: float in [0, 1], the P = 0 rows ``S_a`` of the PPE (scheme ``"seed"``: the
        free surface; ``"jsph"``: the free-floating clusters only, its surface particles
        carry the physical-surface condition, :func:`physical_surface_diagonal`).
      free_surface: bool, ``indicator > 0.5``.
      below_threshold: bool, the literal eq. 8 ``sigma* < beta sigma0`` (also where the
        support is geometrically closed: stretched, sparse interior patches).
      interior: bool, geometrically interior (:func:`interior`), independent of beta.
      cluster: bool, in a cluster with no free-surface particle (:func:`unanchored`).
      cut_support: bool, a free-surface or P = 0 row or a moving neighbour of one: the
        kernel support is cut by the surface, so ``sigma*`` is low by truncation (about 2 %
        one row in).
      normal, distance, ghost: the physical surface seen from each row (scheme ``"jsph"``,
        set by :func:`physical_surface` once the walls are known; the detectors leave them
        zero): [M, 2] its unit outward normal, [M] m the distance to it along that normal,
        [M] in [0, 1] the weight of the row's ghost points (0: the surface is out of reach).
    """
    indicator: jax.Array
    dirichlet: jax.Array
    free_surface: jax.Array
    below_threshold: jax.Array
    interior: jax.Array
    cluster: jax.Array
    cut_support: jax.Array
    normal: jax.Array
    distance: jax.Array
    ghost: jax.Array


def _marks(pairs: Pairs, indicator_value, dirichlet, below, inner, cluster) -> FreeSurface:
    free = indicator_value > 0.5
    cut_rows = (dirichlet > 0.5) | free
    cut = cut_rows | jnp.any(pairs.moving & cut_rows[pairs.b], axis=1)
    m, dtype = indicator_value.shape[0], indicator_value.dtype
    normal, distance, ghost = jnp.zeros((m, 2), dtype), jnp.ones(m, dtype), jnp.zeros(m, dtype)
    return FreeSurface(indicator=indicator_value, dirichlet=dirichlet, free_surface=free,
                       below_threshold=below, interior=inner, cluster=cluster, cut_support=cut,
                       normal=normal, distance=distance, ghost=ghost)


PHYSICAL_SURFACE_OFFSET = 0.5
"""Distance of the water's surface outside the centres of its surface particles, in units
of dx: each particle stands for its dx x dx cell (36 rows fill a 1 m tank at dx = 1/36 m)."""


def physical_surface(pairs: Pairs, sigma, marks: FreeSurface, dx, air_pair=None) -> FreeSurface:
    """``marks`` with where the water's physical surface is, seen from each row (``normal``
    [M, 2], ``distance`` [M] m, ``ghost`` [M]; docs/method.md, "The physical free surface").

    The surface lies ``d = PHYSICAL_SURFACE_OFFSET dx`` outside each free-surface particle
    b, along its outward normal ``n_b = -g_b / |g_b|`` (``g`` as :func:`kernel_gradient_sum`,
    with the side-wall pairs whose image is in the air, ``air_pair`` [M, K], left out: a
    wall that stands above the water would tilt the normal of the particle in its corner).
    A surface particle sees it at ``d`` along its own normal; a row within the support of surface particles (the
    second row of a flat surface, whose support the surface also cuts) sees it through the
    nearest surface particle b that it lies inside of, at ``d + n_b . (x_b - x_a)`` along
    ``n_b`` (1.5 dx on the lattice). ``ghost`` weighs the row's ghost points:
    ``max(s_a, max_b s_b)`` over its moving neighbours, the indicator of the row or of its
    surface (1 or 0 in hard mode; the choice of the neighbour is a frozen-mask derivative, the
    distance along its normal is differentiated).
    """
    offset = PHYSICAL_SURFACE_OFFSET * dx
    g = kernel_gradient_sum(pairs, sigma, None if air_pair is None else pairs.wall & ~air_pair)
    g_norm = kernels.safe_norm(g)
    own = -g * jnp.where(g_norm > 0.0, 1.0 / jnp.where(g_norm > 0.0, g_norm, 1.0), 0.0)[:, None]
    indicator_value = marks.indicator
    free = lax.stop_gradient(indicator_value) > 0.5
    normal_b = pairs.gather(own)
    through = offset - jnp.sum(normal_b * pairs.r_ab, axis=-1)  # r_ab = x_a - x_b
    # the surface particles that a lies inside of (a row outside a surface particle's
    # plane, in a splash, does not see its surface); the nearest of them
    reach = pairs.moving & free[pairs.b] & (through > offset)
    nearest = jnp.argmin(jnp.where(reach, pairs.r, jnp.inf), axis=1)
    through = jnp.take_along_axis(through, nearest[:, None], axis=1)[:, 0]
    normal = jnp.take_along_axis(normal_b, nearest[:, None, None], axis=1)[:, 0]
    reached = jnp.any(reach, axis=1)
    distance = jnp.where(free, offset, jnp.where(reached, through, 1.0))
    normal = jnp.where(free[:, None], own, jnp.where(reached[:, None], normal, 0.0))
    neighbour = jnp.max(jnp.where(pairs.moving, pairs.gather(indicator_value), 0.0), axis=1)
    ghost = jnp.where(free | reached, jnp.maximum(indicator_value, neighbour), 0.0)
    return marks._replace(normal=normal, distance=distance, ghost=ghost)


def physical_surface_diagonal(marks: FreeSurface, *, density, mass, sigma0, shao):
    """Scheme ``"jsph"``: the PPE's free-surface condition at the water's physical surface
    (:func:`physical_surface`: distance ``d_a``, weight ``g_a``) as a diagonal term ``D_a``
    [M] of each row (docs/method.md, "The physical free surface").

    The pairs that the surface cuts off are ghost-fluid points (Gibou et al. 2002): the
    lattice points j of a rest-state half plane beyond the surface (rows at ``zeta_j = d_a +
    dx/2 + k dx`` along the normal), whose pressure continues the line through ``P_a`` that
    is zero at the surface, ``P_j = P_a (1 - zeta_j / d_a)``. Their row terms ``w_aj (P_a -
    P_j) = w_aj P_a zeta_j / d_a`` are diagonal, so the matrix stays symmetric positive
    definite: ``D_a = g_a 4 V_a V_0 / (rho_a + m_a sigma0) shao_a / d_a`` with the ghosts'
    volume ``V_0 = 1/sigma0`` and density ``m_a sigma0`` (the rest state of a's phase) and
    ``shao_a = sum_j -F_aj zeta_j`` (:func:`jsph.kernels.half_lattice_sums` at ``d_a``). With
    the rest-state PPE weights (:func:`jsph.physics.ppe.rest_state_weights`) the linear
    hydrostatic field that is zero at the physical surface solves every row of a lattice.

    Args: marks the free surface; density [M] the PPE's rho_a; mass [M]; sigma0 [];
    shao [M] 1/m^3.
    """
    volume = mass / density
    weight = 4.0 * volume / (sigma0 * (density + mass * sigma0))
    return marks.ghost * weight * shao / marks.distance


def density_threshold(pairs: Pairs, sigma, sigma0, beta, *, mode: str, width: float) -> FreeSurface:
    """Scheme ``"seed"``: P = 0 where ``sigma* < beta sigma0`` (eq. 8), nothing else.

    Args: pairs at r*; sigma [M] 1/m^2 the predicted number density; sigma0 [] its rest
    value; beta []; mode ``"hard"``/``"soft"``, width k of the soft indicator."""
    s = indicator(sigma, sigma0, beta, mode=mode, width=width)
    below = s > 0.5
    return _marks(pairs, s, s, below, interior(pairs, sigma), jnp.zeros_like(below))


def open_support(pairs: Pairs, sigma, sigma0, beta, *, mode: str, width: float) -> FreeSurface:
    """Scheme ``"jsph"``: eq. 8 where the support is geometrically open; the surface
    particles carry the physical-surface condition (:func:`physical_surface_diagonal`), and
    free-floating clusters, which have none, get P = 0 (arguments as
    :func:`density_threshold`)."""
    s = indicator(sigma, sigma0, beta, mode=mode, width=width)
    inner = interior(pairs, sigma)
    below = s > 0.5
    s = jnp.where(inner, 0.0, s)
    cluster = unanchored(pairs, s > 0.5)
    return _marks(pairs, s, cluster.astype(s.dtype), below, inner, cluster)
