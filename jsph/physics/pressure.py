"""Pressure gradient ``(grad P / rho)_a`` for the velocity correction (seed eqs. 16, 19).

* symmetric form (Shao & Lo 2003) in its multi-phase number-density version (Hu & Adams
  2006, J. Comput. Phys. 213:844; method.md §1.4): ``(1/m_a) sum_b (P_a/sigma_a^2 + P_b/sigma_b^2) grad_a W_ab`` with
  ``sigma = rho/m``. It equals ``sum_b m_b (P_a/rho_a^2 + P_b/rho_b^2) grad_a W_ab`` for
  equal masses; with unequal masses that form gives a lattice at rest a spurious force
  ``(P_a/rho_a^2) sum_b m_b grad W`` across a sediment/water interface (the stratified tank
  blew up in 0.04 s), this one does not (``sum_b grad W = 0`` on a full lattice);
* difference form (Cummins & Rudman 1999): ``(1/rho_a) sum_b V_b (P_b - P_a) grad_a W_ab``;
* TIC (tensile-instability control): symmetric where ``P_a >= 0``, difference where
  ``P_a < 0`` (method.md §7), so negative pressure does not pull particles into pairs;
* interior difference (``Static.interior_difference``): symmetric on the free-surface
  particles, their neighbours, the particles at a phase interface and those with a wall
  neighbour, difference everywhere else (and, with TIC, wherever ``P_a < 0``). At a flat
  free surface (P_a = 0) the symmetric sum
  ``sum_b P_b/(m sigma_b^2) grad W`` is exactly half of ``grad P / rho`` and the mirror
  doubling makes it exact, while the difference form's ``1/rho_a`` carries the truncated
  ``sigma_a`` (0.785 sigma0) and overshoots by 27 %; one row down the support is still
  truncated and the difference form lets the row sink; at a density jump the symmetric
  number-density form is the consistent one (Hu & Adams 2006). In the interior the
  symmetric form's background term ``(P_a/sigma_a^2) sum_b grad W`` acts as a pairwise
  repulsion proportional to the pressure, under which the square start lattice has a
  negative shear stiffness at h = 1.3 dx: a tank at rest 1 m deep grows a diagonal shear
  mode from the bed corners with an e-folding time of about 0.2 s (method.md T2; the same
  in float32 and float64). The difference form (Cummins & Rudman 1999) has no such term
  (zero-order consistent). Next to a wall, though, the difference form has no contact
  force: an image or mirror wall carries the particle's own pressure (plus the
  hydrostatic jump), so ``P_w - P_a`` does not grow as the particle approaches and only
  the PPE's density source resists it -- the bed-corner particle of the tank at rest
  drifted towards the side wall in a slowly growing mode (1.07e-3 sqrt(gH) by 2 s). The
  symmetric form's ``(P_a + P_w)`` wall term is that contact repulsion (2.7e-4 sqrt(gH)).

Wall neighbours are hydrostatic mirrors (mass m_a, density rho_a, ``P_w = P_a + J_aw``).
Free-surface particles (P = 0, one-sided support) have their gradient doubled by the
mirrored virtual particle at ``2 r_a - r_b`` with pressure ``-P_b`` (seed eqs. 10-11),
i.e. a factor ``(1 + s_a)``; skipped for sparse particles (``sigma < sigma0 / 3``,
spray) where it would overestimate (method.md §1.5).
"""
from __future__ import annotations

import jax.numpy as jnp

from ..pairs import Pairs


def gradient(pairs: Pairs, *, pressure, density, mass, wall_jump, tic: bool = True,
             wall_sigma=None, symmetric=None):
    """``(grad P / rho)_a`` [M, 2] in m/s^2 (before free-surface doubling).

    ``wall_sigma`` [M, K] (optional): the walls' own number density (symmetry-image walls);
    by default a wall neighbour is a mirror of a, ``sigma_w = sigma_a``.
    ``symmetric`` [M] bool (optional): the particles that may take the symmetric form, all
    others the difference form (``interior_difference``); with ``tic`` a particle at
    negative pressure takes the difference form in either case. (Without the sign rule on
    these rows, a symmetric row with ``P_a + P_b < 0`` pulls its neighbours in: the 2 s dam
    break had a particle jump half the neighbour skin in one step at t = 1.02 s with it
    off everywhere, the c = 1.5 sediment dam break at 0.6 s with it on the wall rows only.)
    """
    p_a = pressure[:, None]
    p_b = pairs.gather(pressure)
    rho_a = density[:, None]
    rho_b = pairs.gather(density)
    m_b = pairs.gather(mass)
    p_w = p_a + wall_jump

    # number-density form: sigma = rho / m (Hu & Adams 2006)
    sigma_a = rho_a / mass[:, None]
    sigma_b = rho_b / m_b
    sigma_w = sigma_a if wall_sigma is None else wall_sigma
    sym = (jnp.where(pairs.moving, p_a / sigma_a**2 + p_b / sigma_b**2, 0.0)
           + jnp.where(pairs.wall, p_a / sigma_a**2 + p_w / sigma_w**2, 0.0)) / mass[:, None]
    grad_sym = jnp.sum(sym[..., None] * pairs.grad_w, axis=1)
    if not tic and symmetric is None:
        return grad_sym
    diff = (jnp.where(pairs.moving, m_b / rho_b * (p_b - p_a), 0.0)
            + jnp.where(pairs.wall, wall_jump / sigma_w, 0.0)) / rho_a
    grad_diff = jnp.sum(diff[..., None] * pairs.grad_w, axis=1)
    use_sym = jnp.ones_like(pressure, dtype=bool) if symmetric is None else symmetric
    if tic:
        use_sym = use_sym & (pressure >= 0.0)
    return jnp.where(use_sym[:, None], grad_sym, grad_diff)


def surface_doubling(surface, sigma, sigma0):
    """Factor ``1 + s_a`` (mirror virtual particle), 1 for sparse particles, [M]."""
    return 1.0 + jnp.where(sigma >= sigma0 / 3.0, surface, 0.0)
