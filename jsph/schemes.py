"""Schemes: named choices of the step's stages (``solver.scheme``).

The step (:func:`jsph.step.make_step`) is the same sequence of stages for every scheme; a
scheme says which wall model, free-surface detector, density error and pressure-gradient
form the stages use:

* ``"jsph"`` -- the validated default: hydrostatic-mirror bed and lid with symmetry-image
  side walls, gravity-consistent predicted walls and the kinematic guard
  (:class:`~jsph.physics.walls.MirrorWalls`); the free surface needs an open kernel support
  and free-floating clusters get P = 0 (:func:`~jsph.physics.surface.open_support`); the
  density error of the source counts compression only where the surface cuts the support
  (:func:`~jsph.physics.ppe.density_error_near_surface`); P = 0 at the physical surface,
  half a spacing outside the surface particles, by ghost points in the PPE
  (:func:`~jsph.physics.surface.physical_surface_diagonal`, rest-state weights
  :func:`~jsph.physics.ppe.rest_state_weights`) and in the gradient; symmetric pressure
  gradient at the surface, at phase interfaces and next to walls, difference form in the
  bulk and at negative pressure, normalised by the lattice moment
  (:func:`~jsph.physics.pressure.split_gradient`).
* ``"seed"`` -- the seed paper's method as written (Mollaie Nia et al.; Shao & Lo 2003):
  ``P_w = P_a`` walls (:class:`~jsph.physics.walls.PlainWalls`), eq. 8 alone
  (:func:`~jsph.physics.surface.density_threshold`), the symmetric gradient everywhere.
  Kept to show where it fails (it blows up after the first tenths of a second of the dam
  break; docs/method.md).

The coefficients a user chooses (source term, relaxation time, artificial viscosity,
shifting, kappa, ...) are independent of the scheme; ``configs/dam_break_seed.toml`` sets
them to the seed's values too. Why each ``"jsph"`` stage replaced the seed's is in
docs/method.md, "Changes to the seed method".
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .physics import ppe, pressure, surface, walls


@dataclass(frozen=True)
class Scheme:
    """The stage choices of a scheme.

    Attributes:
      name: ``solver.scheme``.
      walls: the wall-model class, built once per step factory with the Static
        (:mod:`jsph.physics.walls`).
      free_surface: ``(pairs, sigma, sigma0, beta, *, mode, width) -> FreeSurface``.
      density_error: ``(sigma_star, sigma0, surface, beta) -> [M]`` the relative density error
        of the PPE source.
      pressure_gradient: ``(pairs, surface, *, pressure, density, mass, wall_jump,
        wall_sigma, sigma0, ghost_sums, moment) -> [M, 2]``, ``grad P / rho``.
      surface_diagonal: None (P = 0 on the free-surface rows, eliminated) or the PPE's
        free-surface condition as a diagonal term (``(surface, *, density, mass, sigma0,
        shao) -> [M]``).
      ppe_state: ``(predicted_state, predicted) -> (density, wall_volume, wall_density)``,
        the densities and volumes of the PPE's weights.
    """
    name: str
    walls: type
    free_surface: Callable
    density_error: Callable
    pressure_gradient: Callable
    surface_diagonal: Callable | None
    ppe_state: Callable


SCHEMES = {
    "jsph": Scheme(name="jsph", walls=walls.MirrorWalls, free_surface=surface.open_support,
                   density_error=ppe.density_error_near_surface,
                   pressure_gradient=pressure.split_gradient,
                   surface_diagonal=surface.physical_surface_diagonal,
                   ppe_state=ppe.rest_state_weights),
    "seed": Scheme(name="seed", walls=walls.PlainWalls, free_surface=surface.density_threshold,
                   density_error=ppe.density_error, pressure_gradient=pressure.symmetric_gradient,
                   surface_diagonal=None, ppe_state=ppe.predicted_state_weights),
}


def get(name: str) -> Scheme:
    """The scheme called ``name`` (one of :data:`jsph.state.SCHEMES`)."""
    if name not in SCHEMES:
        raise ValueError(f"scheme = {name!r}; allowed: {', '.join(SCHEMES)}")
    return SCHEMES[name]
