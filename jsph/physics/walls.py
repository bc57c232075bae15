"""Wall treatment: hydrostatic-mirror Neumann pressure, gravity-consistent predictor, guard.

Walls are fixed particles (>= 3 layers on the fluid lattice). Method.md §1.3, option A:
for a moving particle a and a wall neighbour w the wall pressure is the hydrostatic
mirror ``P_w = P_a + rho_a g.(r_w - r_a)`` with ``g = (0, -gravity)``, i.e.
``dP/dn = rho g.n``; the PPE matrix stays symmetric (the wall term is known and moves
to the right-hand side) and the same P_w balances gravity in the pressure gradient.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..pairs import Pairs


def mirror_pressure_jump(pairs: Pairs, density, gravity, horizontal):
    """Neumann mirror ``P_w - P_a = rho_a (g.n)(n.(r_w - r_a))`` on wall pairs, [M, K] Pa.

    ``dP/dn = rho g.n`` is imposed along the wall normal n only: for the bed and the lid
    (``horizontal`` [M, K], n = +-y) this is ``rho_a gravity (y_a - y_w)``; for the side
    walls ``g.n = 0`` so ``P_w = P_a``. (Extrapolating the full hydrostatic field
    ``rho_a g.(r_w - r_a)`` to a side wall would hold any particle next to it up against
    gravity -- a film then climbs the wall without decelerating.)
    ``r_ab = r_a - r_w`` so ``y_a - y_w = r_ab[..., 1]``.
    """
    return jnp.where(pairs.wall & horizontal,
                     density[:, None] * gravity * pairs.r_ab[..., 1], 0.0)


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
