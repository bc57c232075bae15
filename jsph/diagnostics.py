"""Diagnostics of a particle state: front, column height, spray, energy, volume, density error.

Definitions (also in the README):

* **front** ``x_front`` [m]: the largest x of a fluid particle that has at least
  ``FRONT_MIN_NEIGHBORS = 3`` moving neighbours within the kernel support 2h (isolated
  spray is excluded), plus ``dx/2`` (the particle's own half-spacing), measured from the
  back wall x = 0, so ``Z = x_front / a``.
* **column height** ``h_column`` [m]: the largest y of such a particle in the first two
  lattice columns next to the back wall (x < 2 dx), plus ``dx/2``.
* **spray**: fluid particles with fewer than 2 fluid neighbours within 1.5 dx.
* **volume** [m^2]: ``sum_a 1/sigma_a`` over moving particles.
* **energy** [J per unit depth]: kinetic ``sum m |u|^2 / 2`` + potential ``sum m g y``.
* **density error** (computed in the step): ``max |sigma*_a / sigma0 - 1|`` over
  geometrically interior particles (:func:`jsph.physics.surface.interior`), so kernel
  truncation at the surface is not counted as compression.
"""
from __future__ import annotations

import jax.numpy as jnp

from .pairs import Pairs
from .state import FLUID

FRONT_MIN_NEIGHBORS = 3
SPRAY_RADIUS = 1.5      # dx
SPRAY_MIN_NEIGHBORS = 2


def support_counts(pairs: Pairs):
    """Moving neighbours inside the kernel support 2h of each moving particle, [M] int."""
    return jnp.sum(pairs.moving, axis=1)


def front_position(position, kind, counts, dx):
    """Water front x [m] (see module docstring); counts: moving neighbours within 2h."""
    m = counts.shape[0]
    ok = (kind[:m] == FLUID) & (counts >= FRONT_MIN_NEIGHBORS)
    return jnp.max(jnp.where(ok, position[:m, 0], -jnp.inf)) + 0.5 * dx


def column_height(position, kind, counts, dx, x_wall=0.0):
    """Residual column height at the back wall [m] (see module docstring)."""
    m = counts.shape[0]
    ok = (kind[:m] == FLUID) & (counts >= FRONT_MIN_NEIGHBORS) & (position[:m, 0] < x_wall + 2 * dx)
    return jnp.maximum(jnp.max(jnp.where(ok, position[:m, 1], -jnp.inf)) + 0.5 * dx, 0.0)


def spray_fraction(pairs: Pairs, kind, dx):
    """Fraction of fluid particles with < 2 fluid neighbours within 1.5 dx, [].

    ``pairs`` is the geometry at the positions to measure (``StepInfo.end_pairs``)."""
    fluid = kind[: pairs.r.shape[0]] == FLUID
    close = pairs.moving & (pairs.r < SPRAY_RADIUS * dx) & fluid[pairs.b]
    spray = fluid & (jnp.sum(close, axis=1) < SPRAY_MIN_NEIGHBORS)
    return jnp.sum(spray) / jnp.maximum(jnp.sum(fluid), 1)


def energy(position, velocity, mass, kind, gravity):
    """(kinetic, potential) energy of the moving particles, J per unit depth."""
    moving = kind != 2
    ke = 0.5 * jnp.sum(jnp.where(moving, mass * jnp.sum(velocity**2, axis=-1), 0.0))
    pe = jnp.sum(jnp.where(moving, mass * gravity * position[:, 1], 0.0))
    return ke, pe


def volume(density, mass, n_moving):
    """``sum 1/sigma_a = sum m_a / rho_a`` over moving particles, m^2 per unit depth."""
    return jnp.sum(mass[:n_moving] / density[:n_moving])
