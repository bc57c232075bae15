"""Probes and gauges: wall-pressure sensors and water-level gauges, sampled every step.

A probe is configured by ``[[probes]]`` (:class:`jsph.config.ProbeConfig`) and carried into
the step as a :class:`Probe` in ``Static.probes`` (it fixes shapes and code: hashable).
Every step of a rollout samples every probe on the new state (inside the jitted loop; no
host sync), so the series ``probes [steps, P]`` resolves impacts that last a few ms.

* **pressure** (Pa): the mean over the sensor face of the Shepard-interpolated water
  pressure, extrapolated from each particle to the sensor point by the body force
  (Adami, Hu & Adams 2012, eq. 27, for a wall at rest),

      P(x) = sum_b [P_b + rho_b g (y_b - y)] W(|x - x_b|, h) V_b / sum_b W(|x - x_b|, h) V_b,

  over the water particles b (fluid and sediment), ``V_b = m_b / rho0_b`` (their rest
  volume), ``rho_b = rho0_b`` their rest density, W the solver's kernel with
  ``h = kappa dx``. Without the body-force term a sensor on the bed would read the pressure
  at the mean height of the particles in its one-sided support (about 0.8 dx above it). The face is a segment of length
  ``size`` centred at the probe's position: vertical for a probe on a side wall or inside
  the water, horizontal for a probe on the bed (y = 0). It is sampled at
  ``max(3, ceil(2 size / dx) + 1)`` evenly spaced points; a point with no water within the
  kernel support reads 0 (a dry sensor reads the atmosphere's gauge pressure).
* **level** (m): the water depth at x above the probe's y,

      d(x) = sum_b V_b w1(x_b - x, h1) clip((y_b - y) / dx + 1/2, 0, 1),

  with w1 the 1D cubic spline (normalised to unit integral) of smoothing length
  ``h1 = max(dx, size / 2)``: a particle counts by the part of its cell above y, spread
  over a window of about ``4 h1`` around x. On the lattice with ``h1 = dx`` the weights
  sum to one exactly, so a tank at rest of depth H reads H.

Both are smooth in the particle positions (a gradient of a probe value flows to every
water particle in its window), so probes serve as differentiable observables.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from . import kernels
from .state import WALL

KINDS = ("pressure", "level")


class Probe(NamedTuple):
    """One probe as the step sees it (hashable; in ``Static.probes``).

    Attributes: kind (``"pressure"`` or ``"level"``), x, y (m), size (m: the sensor face's
    length, or the level gauge's window), vertical (the pressure face's orientation).
    """
    kind: str
    x: float
    y: float
    size: float
    vertical: bool = True


def face_points(probe: Probe, dx: float):
    """The points a pressure probe averages over, [S, 2] m (numpy-free: static floats)."""
    n = max(3, math.ceil(2.0 * probe.size / dx) + 1)
    offsets = [(k / (n - 1) - 0.5) * probe.size for k in range(n)]
    if probe.vertical:
        return [(probe.x, probe.y + o) for o in offsets]
    return [(probe.x + o, probe.y) for o in offsets]


def _w1(r, h):
    """1D cubic spline with unit integral, [1/m]."""
    q = jnp.abs(r) / h
    inner = 1.0 - 1.5 * q**2 + 0.75 * q**3
    outer = 0.25 * jnp.clip(2.0 - q, 0.0, None) ** 3
    return 2.0 / (3.0 * h) * jnp.where(q < 1.0, inner, outer)


def pressure(points, position, pressure_field, rest_density, volume, water, h, gravity):
    """Water pressure at ``points`` [S, 2] (see module docstring), [S] Pa (0 where dry)."""
    d = points[:, None, :] - position[None, :, :]
    w = kernels.w(kernels.safe_norm(d), h) * jnp.where(water, volume, 0.0)[None, :]
    den = jnp.sum(w, axis=1)
    head = rest_density[None, :] * gravity * (-d[..., 1])  # rho g (y_b - y)
    num = jnp.sum(w * (pressure_field[None, :] + head), axis=1)
    wet = den > 0.0
    return jnp.where(wet, num / jnp.where(wet, den, 1.0), 0.0)


def level(x, y, position, volume, water, dx, h1):
    """Water depth at ``x`` above ``y`` (see module docstring), m."""
    inside = jnp.clip((position[:, 1] - y) / dx + 0.5, 0.0, 1.0)
    return jnp.sum(jnp.where(water, volume * _w1(position[:, 0] - x, h1) * inside, 0.0))


def sample(probes: tuple, particles, h, dx, gravity):
    """Every probe's value on ``particles``, [P] (Pa or m, in the order of ``probes``)."""
    dtype = particles.position.dtype
    if not probes:
        return jnp.zeros((0,), dtype)
    water = particles.kind != WALL
    volume = particles.mass / particles.rest_density
    out = []
    for probe in probes:
        if probe.kind == "pressure":
            pts = jnp.asarray(face_points(probe, dx), dtype)
            out.append(jnp.mean(pressure(pts, particles.position, particles.pressure,
                                         particles.rest_density, volume, water, h, gravity)))
        else:
            out.append(level(probe.x, probe.y, particles.position, volume, water, dx,
                             max(dx, 0.5 * probe.size)))
    return jnp.stack(out).astype(dtype)


def from_config(config) -> tuple:
    """The :class:`Probe` tuple of a configuration's ``[[probes]]`` (size default: dx)."""
    dx = config.scene.dx
    return tuple(Probe(kind=p.kind, x=float(p.position[0]), y=float(p.position[1]),
                       size=float(p.size if p.size is not None else dx),
                       vertical=not (p.kind == "pressure" and abs(p.position[1]) <= 1e-9))
                 for p in config.probes)


def table(names, series) -> dict:
    """``{"t": [steps], name: [steps], ...}`` from a run's per-step ``series`` (s; Pa or m)."""
    values = series["probes"]
    return {"t": series["time"], **{n: values[:, k] for k, n in enumerate(names)}}
