"""Pair geometry over a padded neighbour list: the one place where [M, K] pair arrays are built.

Rows are the M moving particles (fluid and sediment, stored first); neighbours may be
moving particles or fixed wall particles. Every physics term is a masked sum over the
K axis of quantities built here, so the cost of a term is one gather plus a
multiply-add over [M, K].
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from . import kernels


@dataclass(frozen=True)
class Pairs:
    """Geometry of all (a, b) pairs, a moving, b in the neighbour list of a.

    Attributes:
      b: [M, K] int32 index of b into *moving* arrays (clipped; use with ``moving``).
      moving: [M, K] bool, b is a moving (fluid/sediment) particle inside the support.
      wall: [M, K] bool, b is a wall particle inside the support.
      r_ab: [M, K, 2] m, ``r_a - r_b``.
      r: [M, K] m.
      w: [M, K] 1/m^2, ``W(r_ab, h)``.
      grad_w: [M, K, 2] 1/m^3, ``grad_a W_ab``.
      f_ab: [M, K] 1/m^4, ``r_ab . grad_a W_ab / (r_ab^2 + eta^2)`` (<= 0), Shao eq. 18 factor.
      h: [] m.
    """
    b: jax.Array
    moving: jax.Array
    wall: jax.Array
    r_ab: jax.Array
    r: jax.Array
    w: jax.Array
    grad_w: jax.Array
    f_ab: jax.Array
    h: jax.Array

    def sum_moving(self, x):
        """sum over moving neighbours of x [M, K] -> [M]."""
        return jnp.sum(jnp.where(self.moving, x, 0.0), axis=1)

    def sum_wall(self, x):
        return jnp.sum(jnp.where(self.wall, x, 0.0), axis=1)

    def gather(self, values):
        """values of moving particles [M, ...] at neighbour b -> [M, K, ...] (masked later)."""
        return values[self.b]


jax.tree_util.register_dataclass(
    Pairs, data_fields=["b", "moving", "wall", "r_ab", "r", "w", "grad_w", "f_ab", "h"],
    meta_fields=[])


ETA_FACTOR = 0.1  #: eta = 0.1 h in 1 / (r^2 + eta^2) (Shao & Lo 2003)


def pair_geometry(position_moving, position_all, idx, h) -> Pairs:
    """Build :class:`Pairs` for moving particles at ``position_moving`` [M, 2] m whose
    neighbours (indices ``idx`` [M, K] into ``position_all`` [N, 2], pad N) are at
    ``position_all``. Pairs outside the kernel support 2h are masked out."""
    m = position_moving.shape[0]
    n = position_all.shape[0]
    valid = idx < n
    safe_idx = jnp.where(valid, idx, 0)
    r_ab = position_moving[:, None, :] - position_all[safe_idx]
    r_ab = jnp.where(valid[..., None], r_ab, 2.0 * kernels.SUPPORT * h)  # far away: W = 0
    r = kernels.safe_norm(r_ab)
    inside = valid & (r < kernels.SUPPORT * h)
    w = jnp.where(inside, kernels.w(r, h), 0.0)
    grad_w = jnp.where(inside[..., None], kernels.grad_w(r_ab, h), 0.0)
    eta2 = (ETA_FACTOR * h) ** 2
    f_ab = jnp.where(inside, jnp.sum(r_ab * grad_w, axis=-1) / (r * r + eta2), 0.0)
    is_moving = idx < m
    return Pairs(b=jnp.where(is_moving, idx, 0), moving=inside & is_moving,
                 wall=inside & ~is_moving, r_ab=r_ab, r=r, w=w, grad_w=grad_w, f_ab=f_ab,
                 h=jnp.asarray(h))
