"""Viscous accelerations: laminar (Shao & Lo 2003 / Morris 1997) and Monaghan artificial.

Wall neighbours act as no-slip mirror images of particle a (mass m_a, density rho_a,
velocity 0), so the same formula serves every phase next to a wall.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..pairs import Pairs


def laminar(pairs: Pairs, velocity, density, mass, nu):
    """``(nu lap u)_a = sum_b m_b 4 nu (r_ab . grad_a W_ab) / ((rho_a + rho_b)(r_ab^2 + eta^2)) u_ab``
    (Shao & Lo 2003; Morris, Fox & Zhu 1997). Returns [M, 2] m/s^2.

    Args: velocity [M, 2] m/s, density [M] kg/m^3, mass [M] kg, nu [] m^2/s.
    """
    u_ab = velocity[:, None, :] - pairs.gather(velocity)
    rho_sum = density[:, None] + pairs.gather(density)
    coef_moving = jnp.where(pairs.moving, pairs.gather(mass) * 4.0 * nu * pairs.f_ab / rho_sum, 0.0)
    coef_wall = jnp.where(pairs.wall, mass[:, None] * 2.0 * nu * pairs.f_ab / density[:, None], 0.0)
    u_aw = jnp.broadcast_to(velocity[:, None, :], u_ab.shape)
    return (jnp.sum(coef_moving[..., None] * u_ab, axis=1)
            + jnp.sum(coef_wall[..., None] * u_aw, axis=1))


def artificial(pairs: Pairs, velocity, density, mass, alpha, sound_speed):
    """Monaghan (1992) artificial viscosity between *approaching* moving pairs:

    ``Pi_ab = -alpha c h (u_ab . r_ab) / (rho_bar (r_ab^2 + eta^2))`` if ``u_ab . r_ab < 0``,
    ``a_a = -sum_b m_b Pi_ab grad_a W_ab``; wall pairs excluded
    (docs/method.md, "Changes to the seed method").
    Returns [M, 2] m/s^2.
    """
    u_ab = velocity[:, None, :] - pairs.gather(velocity)
    u_dot_r = jnp.sum(u_ab * pairs.r_ab, axis=-1)
    rho_bar = 0.5 * (density[:, None] + pairs.gather(density))
    eta2 = (0.1 * pairs.h) ** 2
    pi_ab = -alpha * sound_speed * pairs.h * u_dot_r / (rho_bar * (pairs.r**2 + eta2))
    pi_ab = jnp.where(pairs.moving & (u_dot_r < 0.0), pi_ab, 0.0)
    return -jnp.sum((pairs.gather(mass) * pi_ab)[..., None] * pairs.grad_w, axis=1)
