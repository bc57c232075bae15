"""Wall treatment: hydrostatic-mirror Neumann pressure, gravity-consistent predictor, guard.

Walls are fixed particles (>= 3 layers on the fluid lattice). Method.md §1.3, option A:
for a moving particle a and a wall neighbour w the wall pressure is the hydrostatic
mirror ``P_w = P_a + (r_w - r_a).grad P`` with the wall-normal derivative
``dP/dn = rho g.n`` and, along the side walls, the tangential derivative from the
momentum equation (:func:`side_wall_support`); the PPE matrix stays symmetric (the wall term is known and moves
to the right-hand side) and the same P_w balances gravity in the pressure gradient.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..pairs import Pairs


def side_wall_support(acceleration, gravity, mode: str):
    """Fraction of the hydrostatic gradient extrapolated along a vertical wall, [M].

    The mirror takes ``P_w - P_a = (r_w - r_a) . grad P`` with the momentum equation
    ``grad P = rho (g - Du/Dt)`` (inviscid). Its wall-normal part at a fixed wall is
    ``rho g.n`` (no normal acceleration); along a vertical wall the tangential part is
    ``rho (g + a_y) (y_a - y_w)``, so the factor multiplying ``rho g (y_a - y_w)`` is
    ``1 + a_y / g`` with ``a_y`` the particle's acceleration over the last step (the same
    ``dP = rho (g - a) . dr`` extrapolation as the wall pressure of Adami, Hu & Adams 2012,
    J. Comput. Phys. 231:7057, applied here per fluid-wall pair):

    * ``"momentum"``: ``clip(1 + a_y/g, 0, 1)`` -- water at rest gets the full hydrostatic
      support (1), a film falling freely or decelerating under gravity along the wall gets
      none (0), and an impact cannot push it above hydrostatic (no pumping);
    * ``"hydrostatic"``: 1 (every particle held as if at rest -- a film climbs the wall);
    * ``"normal"``: 0 (``P_w = P_a``: a particle next to the wall sees only half the
      hydrostatic gradient and sinks -- it fails the tank at rest, method.md T2).
    """
    if mode == "hydrostatic":
        return jnp.ones_like(acceleration[:, 1])
    if mode == "normal":
        return jnp.zeros_like(acceleration[:, 1])
    safe_g = jnp.where(gravity > 0, gravity, 1.0)
    return jnp.where(gravity > 0, jnp.clip(1.0 + acceleration[:, 1] / safe_g, 0.0, 1.0), 0.0)


def mirror_pressure_jump(pairs: Pairs, density, gravity, horizontal, side_support,
                         pressure_prev):
    """Neumann mirror ``P_w - P_a`` on wall pairs, [M, K] Pa.

    For the bed and the lid (``horizontal`` [M, K], n = +-y): ``dP/dn = rho g.n``, i.e.
    ``rho_a gravity (y_a - y_w)`` (the tangential offset is horizontal, where g has no
    component). For the side walls the normal part vanishes (``g.n = 0``) and the
    tangential part is ``side_support_a rho_a gravity (y_a - y_w)`` (see
    :func:`side_wall_support`). ``r_ab = r_a - r_w`` so ``y_a - y_w = r_ab[..., 1]``.

    The wall is not allowed to hold a tension the fluid does not have: the extrapolated
    pressure is floored at zero, ``P_w >= 0``, using the particle's pressure from the last
    step (``pressure_prev`` [M], so the jump stays a known right-hand-side term of the
    PPE). Without the floor, wall particles above the free surface read
    ``P_w = -rho g (y_w - y_a) < 0`` and suck the corner particle up the wall.
    """
    factor = jnp.where(horizontal, 1.0, side_support[:, None])
    jump = factor * density[:, None] * gravity * pairs.r_ab[..., 1]
    floor = -jnp.maximum(pressure_prev, 0.0)[:, None]
    return jnp.where(pairs.wall, jnp.maximum(jump, floor), 0.0)


def is_horizontal(wall_position, tank):
    """Wall particles of the bed or the lid (outside y_bottom / y_lid), [Nw] bool."""
    y = wall_position[:, 1]
    return (y < tank[2]) | (y > tank[3])


def gravity_shift(wall_position, gravity, dt):
    """Wall positions moved by the gravity predictor ``-g dt^2`` (method.md §7, second study).

    In the predicted configuration the fluid has fallen by ``g dt^2`` relative to fixed walls;
    with mirror walls the wall's reaction to gravity is already in the Neumann flux, so the
    walls are moved with the fluid when rho* and div u* are evaluated, which avoids counting
    it twice (first-step bed pressure 1240 Pa -> 822 Pa against ~860 Pa, method.md §7).
    """
    return wall_position.at[:, 1].add(-gravity * dt * dt)


def guard(position, velocity, tank, dx):
    """Kinematic guard: zero the inward wall-normal velocity of particles within
    ``0.25 dx`` of a tank wall plane (x = tank[0], x = tank[1], y = tank[2], and the lid
    y = tank[3], inf if open).

    The backstop against wall penetration (method.md §7). Returns [M, 2] m/s.
    """
    x_left, x_right, y_bottom, y_top = tank
    band = 0.25 * dx
    u, v = velocity[:, 0], velocity[:, 1]
    u = jnp.where((position[:, 0] < x_left + band) & (u < 0.0), 0.0, u)
    u = jnp.where((position[:, 0] > x_right - band) & (u > 0.0), 0.0, u)
    v = jnp.where((position[:, 1] < y_bottom + band) & (v < 0.0), 0.0, v)
    v = jnp.where((position[:, 1] > y_top - band) & (v > 0.0), 0.0, v)
    return jnp.stack([u, v], axis=-1)
