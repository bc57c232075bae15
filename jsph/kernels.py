"""Cubic-spline smoothing kernel in 2D (Monaghan 1992; seed paper eq. 7).

``W(r, h) = sigma_2d * f(q)``, ``q = r / h``, ``sigma_2d = 10 / (7 pi h^2)`` [1/m^2]:

    f(q) = 1 - 3/2 q^2 + 3/4 q^3     0 <= q < 1
           1/4 (2 - q)^3             1 <= q < 2
           0                         q >= 2

All functions are pure, elementwise in ``r`` and safe at ``r = 0`` (no NaN in
values or gradients), so they can be used under ``jit``, ``vmap`` and ``grad``.
"""
from __future__ import annotations

import jax.numpy as jnp

SUPPORT = 2.0  #: kernel support radius in units of h


def normalisation(h):
    """2D cubic-spline normalisation ``10 / (7 pi h^2)`` [1/m^2]."""
    return 10.0 / (7.0 * jnp.pi * h * h)


def w(r, h):
    """Kernel value W(r, h) [1/m^2] for distances r >= 0 [m]."""
    q = r / h
    inner = 1.0 - 1.5 * q**2 + 0.75 * q**3
    outer = 0.25 * jnp.clip(2.0 - q, 0.0, None) ** 3
    return normalisation(h) * jnp.where(q < 1.0, inner, outer)


def dw_dr(r, h):
    """Radial derivative dW/dr [1/m^3] (<= 0)."""
    q = r / h
    inner = -3.0 * q + 2.25 * q**2
    outer = -0.75 * jnp.clip(2.0 - q, 0.0, None) ** 2
    return normalisation(h) / h * jnp.where(q < 1.0, inner, outer)


def safe_norm(r_ab, axis=-1):
    """Euclidean norm with a zero (not NaN) gradient at r_ab = 0 (double-where)."""
    r2 = jnp.sum(r_ab * r_ab, axis=axis)
    positive = r2 > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, r2, 1.0)), 0.0)


def grad_w(r_ab, h):
    """Gradient with respect to r_a of W(|r_a - r_b|, h), ``r_ab = r_a - r_b`` [.., 2].

    ``grad_a W_ab = W'(r) r_ab / r``; zero at r = 0. Returns [.., 2] in 1/m^3.
    """
    r = safe_norm(r_ab)
    inv_r = jnp.where(r > 0.0, 1.0 / jnp.where(r > 0.0, r, 1.0), 0.0)
    return (dw_dr(r, h) * inv_r)[..., None] * r_ab


def lattice_number_density(h, dx, layers: int = 4):
    """Full-support number density ``sigma0 = sum_b W(r_ab)`` on a square lattice [1/m^2].

    Used as the reference number density of an undisturbed particle: rest density is
    ``rho0_a = m_a sigma0``, so the density-invariant source vanishes on the initial
    lattice exactly. Differentiable in h (hence in kappa).
    ``layers`` must cover the support: ``layers * dx >= 2 h``.
    """
    idx = jnp.arange(-layers, layers + 1, dtype=jnp.result_type(h, float))
    gx, gy = jnp.meshgrid(idx, idx)
    r = jnp.sqrt(gx**2 + gy**2) * dx
    return jnp.sum(w(r, h))


def lattice_gradient_moment(h, dx, layers: int = 4):
    """``M = sum_b V_b (x_b - x_a) dW/dx_a`` on a full square lattice (``V_b = dx^2``): the
    factor by which the difference-form gradient ``sum_b V_b (P_b - P_a) grad_a W_ab`` of a
    linear field is off on the lattice (1 for the exact kernel integral; 1.0105 at
    h = 1.3 dx, so a tank at rest settles to a pressure slope of rho g / M).
    ``layers`` must cover the support: ``layers * dx >= 2 h``."""
    idx = jnp.arange(-layers, layers + 1, dtype=jnp.result_type(h, float))
    gx, gy = jnp.meshgrid(idx, idx)
    r_ab = -jnp.stack([gx.ravel(), gy.ravel()], axis=-1) * dx  # r_a - r_b, a at the origin
    return jnp.sum(-r_ab[:, 0] * grad_w(r_ab, h)[:, 0]) * dx * dx


def half_lattice_sums(depth, h, dx, eta, layers: int = 4):
    """Sums over the lattice points beyond a flat surface at ``depth`` [M] m above a particle
    (the rows at ``zeta = depth + dx/2 + k dx``, k >= 0, every column; a at the origin, the
    surface's normal along +y): the ghost points of the physical surface
    (:func:`jsph.physics.surface.physical_surface`). Returns ``(shao, gradient, moment)`` [M]:
    ``sum -F_aj zeta_j`` [1/m^3] (Shao's factor ``F``, :mod:`jsph.pairs`), the normal
    component of ``sum grad_a W_aj`` [1/m^3] (>= 0, towards the air) and the normal-normal
    component of ``sum (x_j - x_a) grad_a W_aj^T`` [1/m^2] (>= 0); multiply by the ghosts'
    volume. ``layers`` must cover the support: ``layers * dx >= 2 h``."""
    dtype = jnp.result_type(depth, h, float)
    cols = jnp.arange(-layers, layers + 1, dtype=dtype) * dx
    rows = jnp.arange(0, layers + 1, dtype=dtype) * dx
    zeta = depth[..., None, None] + 0.5 * dx + rows[:, None]          # [M, rows, 1]
    xi = jnp.broadcast_to(cols[None, :], zeta.shape[:-1] + cols.shape)  # [M, rows, cols]
    zeta = jnp.broadcast_to(zeta, xi.shape)
    r = jnp.sqrt(xi * xi + zeta * zeta)
    dw = dw_dr(r, h)  # r > 0: zeta >= dx / 2
    shao = jnp.sum(-dw * r / (r * r + eta * eta) * zeta, axis=(-2, -1))
    gradient = jnp.sum(-dw * zeta / r, axis=(-2, -1))
    moment = jnp.sum(-dw * zeta * zeta / r, axis=(-2, -1))
    return shao, gradient, moment
