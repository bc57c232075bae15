"""Pressure gradient ``(grad P / rho)_a`` for the velocity correction (seed eqs. 16, 19).

* :func:`symmetric_form` (Shao & Lo 2003) in its multi-phase number-density version (Hu &
  Adams 2006, J. Comput. Phys. 213:844): ``(1/m_a) sum_b (P_a/sigma_a^2 + P_b/sigma_b^2)
  grad_a W_ab`` with ``sigma = rho/m``. It equals ``sum_b m_b (P_a/rho_a^2 + P_b/rho_b^2)
  grad_a W_ab`` for equal masses; with unequal masses that form gives a lattice at rest a
  spurious force ``(P_a/rho_a^2) sum_b m_b grad W`` across a sediment/water interface, this
  one does not (``sum_b grad W = 0`` on a full lattice).
* :func:`difference_coefficients` (Cummins & Rudman 1999):
  ``(1/rho_a) sum_b V_b (P_b - P_a) grad_a W_ab``.

Scheme ``"seed"`` uses the symmetric form everywhere (:func:`symmetric_gradient`). Scheme
``"jsph"`` (:func:`split_gradient`) uses each form where it is the accurate one:

* on the rows that see the free surface, the physical-surface form
  (:func:`physical_surface_coefficients`): the symmetric form completed by the ghost points
  of the surface half a spacing outside the surface particles, over the rest density;
* the symmetric form on the other rows the free surface cuts;
* the symmetric form at phase interfaces (the multi-phase-consistent form) and next to
  walls: a mirror or image wall carries the particle's own pressure (plus the hydrostatic
  jump), so in the difference form ``P_w - P_a`` does not grow as a particle approaches the
  wall; the symmetric form's ``(P_a + P_w)`` wall term is the contact repulsion;
* the difference form in the bulk: the symmetric form's background term
  ``(P_a/sigma_a^2) sum_b grad W`` is a pair repulsion proportional to the pressure, under
  which the square start lattice has a negative shear stiffness at h = 1.3 dx (a tank at
  rest grows a diagonal shear mode from its bed corners); the difference form is zero-order
  consistent and has no such term;
* tensile-instability control: a row at ``P_a < 0`` always takes the difference form, so
  negative pressure does not pull particles into pairs.

The whole gradient of scheme ``"jsph"`` is divided by the kernel's lattice moment ``M``
(:func:`jsph.kernels.lattice_gradient_moment`), so that it is exact for a linear field on
the rest lattice. Scheme ``"seed"``'s free-surface particles (P = 0, one-sided support)
have their gradient doubled by the mirrored virtual particle at ``2 r_a - r_b`` with
pressure ``-P_b`` (seed eqs. 10-11), i.e. a factor ``(1 + s_a)`` (:func:`surface_doubling`);
skipped for sparse particles (``sigma < sigma0 / 3``, spray) where it would overestimate.
"""
from __future__ import annotations

import jax.numpy as jnp

from ..pairs import Pairs


def _pair_terms(pairs: Pairs, pressure, density, mass, wall_jump, wall_sigma):
    p_a = pressure[:, None]
    rho_a = density[:, None]
    sigma_a = rho_a / mass[:, None]
    sigma_w = sigma_a if wall_sigma is None else wall_sigma
    return p_a, rho_a, sigma_a, sigma_w, p_a + wall_jump


def _reduce(pairs: Pairs, coefficient):
    """``sum_b C_ab grad_a W_ab`` [M, 2] of pair coefficients ``C`` [M, K]. Every form below
    is such a sum (plus, at the physical surface, a term along the normal), so the split
    gradient blends the forms' coefficients row by row and reduces once."""
    return jnp.sum(coefficient[..., None] * pairs.grad_w, axis=1)


def _symmetric_coefficients(pairs: Pairs, moving_term, *, pressure, density, mass, wall_jump,
                            wall_sigma):
    """``C_ab = T_ab / m_a`` with ``T_ab = moving_term(p_a, sigma_a, sigma_b)`` [M, K] on moving
    pairs and the mirror/image term ``P_a/sigma_a^2 + P_w/sigma_w^2`` on wall pairs (the form
    shared by :func:`symmetric_form` and :func:`interface_coefficients`)."""
    p_a, _, sigma_a, sigma_w, p_w = _pair_terms(pairs, pressure, density, mass, wall_jump,
                                                wall_sigma)
    sigma_b = pairs.gather(density) / pairs.gather(mass)
    return (jnp.where(pairs.moving, moving_term(p_a, sigma_a, sigma_b), 0.0)
            + jnp.where(pairs.wall, p_a / sigma_a**2 + p_w / sigma_w**2, 0.0)) / mass[:, None]


def symmetric_coefficients(pairs: Pairs, *, pressure, density, mass, wall_jump, wall_sigma=None):
    """Pair coefficients [M, K] of :func:`symmetric_form`."""
    p_b = pairs.gather(pressure)
    return _symmetric_coefficients(pairs, lambda p_a, s_a, s_b: p_a / s_a**2 + p_b / s_b**2,
                                   pressure=pressure, density=density, mass=mass,
                                   wall_jump=wall_jump, wall_sigma=wall_sigma)


def symmetric_form(pairs: Pairs, **terms):
    """Number-density symmetric form ``(1/m_a) sum_b (P_a/sigma_a^2 + P_b/sigma_b^2) grad_a W_ab``
    [M, 2] m/s^2 (Hu & Adams 2006; Shao & Lo's for equal masses, seed eq. 16).

    Args: pressure [M] Pa; density [M] rho*; mass [M]; wall_jump [M, K] ``P_w - P_a``;
    wall_sigma [M, K] the walls' own number density (default: a mirror of a)."""
    return _reduce(pairs, symmetric_coefficients(pairs, **terms))


def interface_coefficients(pairs: Pairs, *, pressure, density, mass, wall_jump, wall_sigma=None):
    """:func:`symmetric_form` with, for the pairs of unlike phases (``m_b != m_a``), Hu & Adams'
    (2007, J. Comput. Phys. 227:264) inter-particle pressure
    ``(1/m_a) sum_b (V_a^2 + V_b^2) Pt_ab grad_a W_ab``, ``Pt_ab = (rho_b P_a + rho_a P_b) /
    (rho_a + rho_b)``, ``V = 1/sigma``. Returns the pair coefficients [M, K] (the form is their
    :func:`_reduce`); arguments as :func:`symmetric_form`.

    Why: the PPE couples a pair of unlike phases through the harmonic mean ``2/(rho_a + rho_b)``
    of ``1/rho`` (:func:`jsph.physics.ppe.pair_weights`). The plain symmetric form corrects
    the pair's relative velocity with ``1/rho_a + 1/rho_b`` instead, i.e. by
    ``(1 + c)^2 / (4 c)`` times what the PPE solved for: 1.26 at c = 2.65, 3.0 at c = 10,
    5.5 at c = 20, and above 2 the correction overshoots each step by more than the error
    it removes (at c = 20 the dam break and the stratified tank blew up within tens of steps,
    docs/stability.md). With ``Pt_ab`` the pair sees ``2 (P_b - P_a) / (rho_a + rho_b)``, the
    PPE's own coefficient. Like pairs and walls are as :func:`symmetric_form`."""
    p_b, rho_b = pairs.gather(pressure), pairs.gather(density)
    rho_a = density[:, None]
    unlike = pairs.gather(mass) != mass[:, None]

    def term(p_a, s_a, s_b):
        p_tilde = (rho_b * p_a + rho_a * p_b) / (rho_a + rho_b)
        return jnp.where(unlike, (1.0 / s_a**2 + 1.0 / s_b**2) * p_tilde,
                         p_a / s_a**2 + p_b / s_b**2)

    return _symmetric_coefficients(pairs, term, pressure=pressure, density=density, mass=mass,
                                   wall_jump=wall_jump, wall_sigma=wall_sigma)


def _interface_factor(pairs: Pairs, mass, rho_a, rho_b):
    """``2 rho_a / (rho_a + rho_b)`` on the pairs of unlike phases (``m_b != m_a``), 1 on like
    pairs, [M, K]: the difference form's ``1/rho_a`` becomes the PPE's ``2/(rho_a + rho_b)``
    (the harmonic mean of ``1/rho``, :func:`jsph.physics.ppe.pair_weights`), as Hu & Adams'
    ``Pt_ab`` does for the symmetric form (:func:`interface_coefficients`)."""
    unlike = pairs.gather(mass) != mass[:, None]
    return jnp.where(unlike, 2.0 * rho_a / (rho_a + rho_b), 1.0)


def difference_coefficients(pairs: Pairs, *, pressure, density, mass, wall_jump, wall_sigma=None):
    """Difference form ``(1/rho_a) sum_b V_b (P_b - P_a) grad_a W_ab`` (Cummins & Rudman 1999)
    as pair coefficients [M, K]; arguments as :func:`symmetric_form`. A pair of unlike phases
    (a row at an interface that takes this form at ``P_a < 0``) has ``2/(rho_a + rho_b)`` for
    ``1/rho_a`` (:func:`_interface_factor`): with ``1/rho_a`` its relative velocity would be
    corrected ``(1 + c)^2 / 4c`` times what the PPE solved for, the overshoot of
    :func:`interface_coefficients`."""
    p_a, rho_a, _, sigma_w, _ = _pair_terms(pairs, pressure, density, mass, wall_jump, wall_sigma)
    m_b, rho_b = pairs.gather(mass), pairs.gather(density)
    interface = _interface_factor(pairs, mass, rho_a, rho_b)
    return (jnp.where(pairs.moving, interface * m_b / rho_b * (pairs.gather(pressure) - p_a), 0.0)
            + jnp.where(pairs.wall, wall_jump / sigma_w, 0.0)) / rho_a


def physical_surface_coefficients(pairs: Pairs, surface, *, pressure, density, mass, wall_jump,
                                  wall_sigma=None, sigma0, gradient, moment, air_pair=None):
    """The gradient on the rows that see the physical surface, with its ghost-fluid points
    (Gibou et al. 2002; :func:`jsph.physics.surface.physical_surface_diagonal`),
    as pair coefficients ``C`` [M, K] and the ghosts' term ``G`` [M] along ``surface.normal``:
    the gradient is ``sum_b C_ab grad_a W_ab + G_a n_a``.

    Over the pairs that are there and the ghosts j of the half plane beyond the surface
    (pressure ``P_j = P_a (1 - zeta_j / d_a)``, volume ``V_0 = 1/sigma0``), divided by the
    rest density ``m_a sigma0`` (at the surface ``rho*`` is low by truncation, not by
    expansion): the symmetric form ``sum_b V_b (P_a + P_b) grad_a W_ab`` at ``P_a >= 0``,
    whose ghosts add ``V_0 (2 P_a gamma_a - P_a mu_a / d_a) n_a``, and the difference form
    ``sum_b V_b (P_b - P_a) grad_a W_ab`` at ``P_a < 0`` (TIC), whose ghosts add ``-V_0 P_a
    mu_a / d_a n_a``; ``gamma``, ``mu`` [M] are the half plane's gradient and moment sums
    (:func:`jsph.kernels.half_lattice_sums`). Moving and wall pairs have volume
    ``1 / max(sigma_b, sigma0)`` (a deficit is truncation, an excess compression). On the
    lattice both forms are ``M grad P / rho`` for a linear field, and the symmetric form
    keeps the pair and wall contact repulsion of a row that is closer than the lattice.
    Side-wall pairs whose image is in the air (``air_pair`` [M, K]) are left out: the ghosts
    stand for them. Keywords: those of :func:`symmetric_form` and ``sigma0``, ``gradient``
    (gamma), ``moment`` (mu), ``air_pair``."""
    p_a = pressure[:, None]
    sigma_w = density[:, None] / mass[:, None] if wall_sigma is None else wall_sigma
    sigma_b = pairs.gather(density) / pairs.gather(mass)
    v_b = 1.0 / jnp.maximum(sigma_b, sigma0)
    v_w = 1.0 / jnp.maximum(sigma_w, sigma0)
    p_w = p_a + wall_jump
    p_b = pairs.gather(pressure)
    wall = pairs.wall if air_pair is None else pairs.wall & ~air_pair
    positive = pressure >= 0.0
    # unlike phases over the rest densities (ratio m_b / m_a): P_a + P_b becomes 2 Pt_ab and
    # P_b - P_a takes the factor 2 m_a / (m_a + m_b), the PPE's coefficient
    m_a, m_b = mass[:, None], pairs.gather(mass)
    unlike = m_b != m_a
    pair_sum = jnp.where(unlike, 2.0 * (m_b * p_a + m_a * p_b) / (m_a + m_b), p_a + p_b)
    pair_difference = jnp.where(unlike, 2.0 * m_a / (m_a + m_b), 1.0) * (p_b - p_a)
    coefficient = jnp.where(
        positive[:, None],
        jnp.where(pairs.moving, v_b * pair_sum, 0.0) + jnp.where(wall, v_w * (p_a + p_w), 0.0),
        jnp.where(pairs.moving, v_b * pair_difference, 0.0)
        + jnp.where(wall, v_w * wall_jump, 0.0))
    ghost_moment = -(pressure / surface.distance) * moment / sigma0
    along = jnp.where(positive, 2.0 * pressure * gradient / sigma0 + ghost_moment, ghost_moment)
    rest_density = mass * sigma0
    return coefficient / rest_density[:, None], along / rest_density


def symmetric_gradient(pairs: Pairs, surface, *, sigma0, ghost_sums, moment, air_pair,
                       **terms):
    """Scheme ``"seed"``: the symmetric form on every particle (seed eq. 16), doubled on
    the free surface by the mirrored virtual particle (:func:`surface_doubling`). The ghost
    and lattice-moment arguments of the scheme's signature are not used."""
    sigma = terms["density"] / terms["mass"]
    doubling = surface_doubling(surface.indicator, sigma, sigma0)
    return symmetric_form(pairs, **terms) * doubling[:, None]


def symmetric_rows(pairs: Pairs, surface, pressure, mass):
    """The rows :func:`split_gradient` gives the symmetric form, [M] bool: those the free
    surface cuts, at a phase interface or next to a wall, and only at ``P_a >= 0`` (TIC);
    every other row takes the difference form, which has no mutual repulsion."""
    interface = jnp.any(pairs.moving & (pairs.gather(mass) != mass[:, None]), axis=1)
    rows = surface.cut_support | interface | jnp.any(pairs.wall, axis=1)
    return rows & (pressure >= 0.0)


def split_gradient(pairs: Pairs, surface, *, pressure, density, mass, wall_jump,
                   wall_sigma=None, sigma0, ghost_sums, moment, air_pair=None):
    """Scheme ``"jsph"``: on the rows that see the free surface the physical-surface form
    (:func:`physical_surface_coefficients`, weighted by ``surface.ghost``); elsewhere the
    symmetric form where it is the accurate one -- on the rows the free surface cuts
    (``surface.cut_support``), at phase interfaces and next to walls -- and only at
    ``P_a >= 0`` (TIC); the difference form everywhere else (module docstring).
    [M, 2] m/s^2; ``surface`` a :class:`~jsph.physics.surface.FreeSurface`. The forms are
    blended as pair coefficients and reduced once (:func:`_reduce`)."""
    terms = dict(pressure=pressure, density=density, mass=mass, wall_jump=wall_jump,
                 wall_sigma=wall_sigma)
    symmetric_row = symmetric_rows(pairs, surface, pressure, mass)[:, None]
    row_form = jnp.where(symmetric_row, interface_coefficients(pairs, **terms),
                         difference_coefficients(pairs, **terms))
    _, gamma, mu = ghost_sums
    surface_form, along = physical_surface_coefficients(pairs, surface, **terms, sigma0=sigma0,
                                                        gradient=gamma, moment=mu,
                                                        air_pair=air_pair)
    ghost = surface.ghost
    coefficient = row_form + ghost[:, None] * (surface_form - row_form)
    return (_reduce(pairs, coefficient) + (ghost * along)[:, None] * surface.normal) / moment


def surface_doubling(surface, sigma, sigma0):
    """Factor ``1 + s_a`` (mirror virtual particle), 1 for sparse particles, [M]."""
    return 1.0 + jnp.where(sigma >= sigma0 / 3.0, surface, 0.0)
