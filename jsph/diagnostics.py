"""Diagnostics of a particle state: front, column height, spray, energy, volume, density error.

Definitions:

* **front** ``x_front`` [m]: the largest x of a fluid particle that has at least
  ``FRONT_MIN_NEIGHBORS = 3`` moving neighbours within the kernel support 2h (isolated
  spray is excluded), plus ``dx/2`` (the particle's own half-spacing), measured from the
  back wall x = 0, so ``Z = x_front / a``.
* **sediment front** and **sediment centroid**: the same front definition applied to the
  sediment particles, and their mean position (NaN without sediment).
* **column height** ``h_column`` [m]: the largest y of such a particle in the first two
  lattice columns next to the back wall (x < 2 dx), plus ``dx/2``.
* **spray**: fluid particles with fewer than 2 fluid neighbours within 1.5 dx.
* **volume** [m^2]: ``N / <sigma>`` with ``<sigma>`` the mean number density of the
  particles with a complete kernel support: geometrically interior and not within a kernel
  support of a free-surface particle (surface truncation is not counted as expansion).
* **closest pair** [dx]: the smallest distance between two moving particles at the end of the
  step (after shifting), over the step's neighbour list (every pair closer than the cutoff less
  the step's displacements is in it), in units of dx: clustering, per step.
* **energy** [J per unit depth]: kinetic ``sum m |u|^2 / 2`` + potential ``sum m g y``.
* **density error** (computed in the step): ``max |sigma*_a / sigma0 - 1|`` over the
  same complete-support particles (geometrically interior,
  :func:`jsph.physics.surface.interior`, and no free-surface neighbour), so kernel
  truncation at the surface is not counted as compression.
"""
from __future__ import annotations

import jax.numpy as jnp

from .pairs import Pairs
from .state import FLUID, SEDIMENT

FRONT_MIN_NEIGHBORS = 3
FRONT_DEFINITION = ("largest x of a water particle with at least 3 moving neighbours within "
                    "the kernel support 2h (isolated spray excluded), plus dx/2, measured from "
                    "the back wall x = 0; Z = x_front / a with a = the lattice column width")
SPRAY_RADIUS = 1.5      # dx
SPRAY_MIN_NEIGHBORS = 2


def support_counts(pairs: Pairs):
    """Moving neighbours inside the kernel support 2h of each moving particle, [M] int."""
    return jnp.sum(pairs.moving, axis=1)


def front_position(position, kind, counts, dx, phase=FLUID):
    """Front x [m] of the particles of kind ``phase`` (water by default; see module
    docstring); counts: moving neighbours within 2h. NaN if the phase has no particle."""
    m = counts.shape[0]
    ok = (kind[:m] == phase) & (counts >= FRONT_MIN_NEIGHBORS)
    front = jnp.max(jnp.where(ok, position[:m, 0], -jnp.inf)) + 0.5 * dx
    return jnp.where(jnp.any(ok), front, jnp.nan)


def centroid(position, kind, phase=SEDIMENT):
    """Mean position (x, y) [m] of the particles of kind ``phase``; NaN if there are none."""
    sel = kind == phase
    n = jnp.sum(sel)
    mean = jnp.sum(jnp.where(sel[:, None], position, 0.0), axis=0) / jnp.maximum(n, 1)
    return jnp.where(n > 0, mean, jnp.nan)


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


def closest_pair(position, idx, dx):
    """Smallest distance between two moving particles, in dx, [] (see module docstring).

    ``position`` [N, 2] at the end of the step, ``idx`` [M, K] the step's neighbour indices
    (pad N; moving particles first, so ``b < M`` is moving)."""
    m = idx.shape[0]
    moving = idx < m
    r_ab = position[:m, None, :] - position[jnp.where(moving, idx, 0)]
    d2 = jnp.where(moving, jnp.sum(r_ab * r_ab, axis=-1), jnp.inf)
    return jnp.sqrt(jnp.min(d2)) / dx


def energy(position, velocity, mass, kind, gravity):
    """(kinetic, potential) energy of the moving particles, J per unit depth."""
    moving = kind != 2
    ke = 0.5 * jnp.sum(jnp.where(moving, mass * jnp.sum(velocity**2, axis=-1), 0.0))
    pe = jnp.sum(jnp.where(moving, mass * gravity * position[:, 1], 0.0))
    return ke, pe


def volume(interior_number_density, n_moving):
    """Fluid volume ``N / <sigma>_interior``, m^2 per unit depth.

    Every moving particle is given the mean specific volume of the interior particles
    (``1/sigma``), so kernel truncation at the free surface and spray do not count as
    expansion; the relative drift ``V(t)/V(0) - 1`` is the mean interior compression."""
    return n_moving / interior_number_density
