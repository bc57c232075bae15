"""The free surface, in one place: detection (seed eq. 8), free-floating clusters, and the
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


def kernel_gradient_sum(pairs: Pairs, sigma):
    """``g_a = sum_b V_b grad_a W_ab`` [M, 2] 1/m (walls: mirror volume 1/sigma_a).

    Zero for a full, symmetric support; about ``0.5/h``-``0.9/h`` on a free surface (it points
    into the fluid)."""
    volume = jnp.where(pairs.moving, 1.0 / pairs.gather(sigma), 0.0) + jnp.where(
        pairs.wall, 1.0 / sigma[:, None], 0.0)
    return jnp.sum(volume[..., None] * pairs.grad_w, axis=1)


def interior(pairs: Pairs, sigma):
    """Geometrically interior particles, [M] bool: ``div r >= 1.5`` and ``|g| h < 0.3``.

    Independent of the density threshold, so it can audit it: a particle flagged free
    surface while interior is a *false* flag. On the initial lattice every
    particle of the top row and side has ``|g| h >= 0.53`` and every particle two rows in
    ``<= 0.07`` (h = 1.3 dx)."""
    g = kernel_gradient_sum(pairs, sigma)
    g_norm = jnp.sqrt(jnp.sum(g * g, axis=-1))
    return (position_divergence(pairs, sigma) >= INTERIOR_DIVERGENCE) & (
        g_norm * pairs.h < INTERIOR_GRADIENT)


class FreeSurface(NamedTuple):
    """What the free-surface stage marks in the predicted configuration, [M] each.

    Attributes:
      indicator: float in [0, 1], the free-surface particles ``s_a`` (1: on the surface); the
        factor ``1 + s_a`` of the mirror doubling (eqs. 10-11).
      dirichlet: float in [0, 1], the P = 0 rows ``S_a`` of the PPE: the free surface and
        the free-floating clusters.
      free_surface: bool, ``indicator > 0.5``.
      below_threshold: bool, the literal eq. 8 ``sigma* < beta sigma0`` (also where the
        support is geometrically closed: stretched, sparse interior patches).
      interior: bool, geometrically interior (:func:`interior`), independent of beta.
      cluster: bool, in a cluster with no free-surface particle (:func:`unanchored`).
      cut_support: bool, a P = 0 row or a moving neighbour of one: the kernel support is cut
        by the surface, so ``sigma*`` is low by truncation (about 2 % one row in).
    """
    indicator: jax.Array
    dirichlet: jax.Array
    free_surface: jax.Array
    below_threshold: jax.Array
    interior: jax.Array
    cluster: jax.Array
    cut_support: jax.Array


def _marks(pairs: Pairs, indicator_value, dirichlet, below, inner, cluster) -> FreeSurface:
    p_zero = dirichlet > 0.5
    cut = p_zero | jnp.any(pairs.moving & p_zero[pairs.b], axis=1)
    return FreeSurface(indicator=indicator_value, dirichlet=dirichlet,
                       free_surface=indicator_value > 0.5, below_threshold=below,
                       interior=inner, cluster=cluster, cut_support=cut)


def density_threshold(pairs: Pairs, sigma, sigma0, beta, *, mode: str, width: float) -> FreeSurface:
    """Scheme ``"seed"``: P = 0 where ``sigma* < beta sigma0`` (eq. 8), nothing else.

    Args: pairs at r*; sigma [M] 1/m^2 the predicted number density; sigma0 [] its rest
    value; beta []; mode ``"hard"``/``"soft"``, width k of the soft indicator."""
    s = indicator(sigma, sigma0, beta, mode=mode, width=width)
    below = s > 0.5
    return _marks(pairs, s, s, below, interior(pairs, sigma), jnp.zeros_like(below))


def open_support(pairs: Pairs, sigma, sigma0, beta, *, mode: str, width: float) -> FreeSurface:
    """Scheme ``"jsph"``: eq. 8 where the support is geometrically open, plus P = 0 on
    free-floating clusters (arguments as :func:`density_threshold`)."""
    s = indicator(sigma, sigma0, beta, mode=mode, width=width)
    inner = interior(pairs, sigma)
    below = s > 0.5
    s = jnp.where(inner, 0.0, s)
    cluster = unanchored(pairs, s > 0.5)
    dirichlet = jnp.maximum(s, cluster.astype(s.dtype))
    return _marks(pairs, s, dirichlet, below, inner, cluster)
