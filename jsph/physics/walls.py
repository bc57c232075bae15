"""Wall treatment: Neumann walls for the PPE, gravity-consistent predictor, guard.

Walls are fixed particles (>= 3 layers on the fluid lattice); the PPE matrix stays
symmetric: the bed/lid term is a known jump (right-hand side), the side-wall term an
implicit coupling in symmetric least-squares form (:func:`jsph.physics.ppe.solve`).

* Bed and lid: hydrostatic mirror of the fluid particle (method.md §1.3, option A),
  ``P_w = P_a + rho_a g (y_a - y_w)`` (``dP/dn = rho g.n``); the same P_w balances
  gravity in the pressure gradient.
* Side walls, default ``side_walls = "image"``: symmetry planes. A fixed vertical wall
  has ``dP/dn = rho (g.n - Du_n/Dt) = 0``, so a side-wall particle carries the fluid
  state at its mirror image (:func:`image_values`). The extrapolating modes
  (``"momentum"``, ``"hydrostatic"``, ``"normal"``, :func:`mirror_pressure_jump`) give the
  wall the pressure of particle a extrapolated along the wall and a's own number density;
  at the top corner of a tank at rest that is the truncated surface value (0.785 sigma0),
  which made the wall push the corner particle inward (0.4 dx in 1 s, method.md T2).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from .. import kernels, neighbors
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


def side_wall_images(wall_position, tank):
    """Mirror images of the side-wall particles in their wall plane, [Nw, 2] m, and the
    side-wall mask [Nw] bool.

    A wall particle at ``x_w < x_left`` (``> x_right``) and ``y_w`` inside the bed/lid
    range has its image at ``2 x_left - x_w`` (``2 x_right - x_w``), same ``y``; bed and
    lid particles (:func:`is_horizontal`) are not side-wall particles and keep their own
    position (their image value is not used).
    """
    x_left, x_right = tank[0], tank[1]
    x = wall_position[:, 0]
    side = ~is_horizontal(wall_position, tank) & ((x < x_left) | (x > x_right))
    x_image = jnp.where(x < x_left, 2.0 * x_left - x, 2.0 * x_right - x)
    image = wall_position.at[:, 0].set(jnp.where(side, x_image, x))
    return image, side


IMAGE_SUPPORT = 0.95  #: support radius of the image interpolant / dx


@dataclass(frozen=True)
class ImageCoupling:
    """Side-wall images in the PPE (:func:`jsph.physics.ppe.solve`); build with
    :func:`image_coupling`.

    Attributes:
      pair: [M, K] bool, the (fluid, side-wall) pairs;
      image_idx: [Nw, Ki] fluid indices near each image (pad ``>= M``);
      weights: [Nw, Ki] normalised Shepard weights (:func:`image_weights`);
      side_slot: [M, Cs] the slots k of row a's side pairs (pad K): the compact pair list;
      side_wall: [M, Cs] the wall particle of each compact pair (pad: any, weight 0).

    The maps applied in every CG iteration work on the compact list: the [M, K] pair
    arrays are mostly not side pairs (391 of 41 000 at the dam-break start), and a
    scatter-add over all of them there cost 2.3x the step on CPU.
    """
    pair: jax.Array
    image_idx: jax.Array
    weights: jax.Array
    side_slot: jax.Array
    side_wall: jax.Array

    def wall_pressure(self, pressure):
        """``P_w = sum_f s_wf P_f`` [Nw] Pa."""
        m = pressure.shape[0]
        return jnp.sum(self.weights * pressure[jnp.minimum(self.image_idx, m - 1)], axis=1)

    def compact(self, values):
        """Pair values [M, K] on the compact side-pair list, [M, Cs] (pad 0)."""
        k = values.shape[1]
        picked = jnp.take_along_axis(values, jnp.minimum(self.side_slot, k - 1), axis=1)
        return jnp.where(self.side_slot < k, picked, 0.0)

    def to_walls(self, values):
        """Sum of compact pair values [M, Cs] (pad 0) over each wall particle's pairs, [Nw]."""
        n_wall = self.weights.shape[0]
        return jnp.zeros((n_wall,), values.dtype).at[self.side_wall].add(values)

    def to_fluid(self, values, power: int = 1):
        """``sum_w s_wf^power u_w`` [M] of wall values ``u`` [Nw]; ``power = 1`` is the
        transpose of :meth:`wall_pressure`."""
        m = self.pair.shape[0]
        return jnp.zeros((m,), values.dtype).at[self.image_idx].add(
            self.weights**power * values[:, None], mode="drop")


jax.tree_util.register_dataclass(
    ImageCoupling, data_fields=["pair", "image_idx", "weights", "side_slot", "side_wall"],
    meta_fields=[])


def image_coupling(pair, wall_index, image_idx, weights, *, side_capacity: int):
    """Assemble :class:`ImageCoupling` once per step, and its overflow flag [] bool.

    Args:
      pair [M, K] bool: the (fluid, side-wall) pairs; wall_index [M, K]: the wall particle
        of each pair; image_idx [Nw, Ki], weights [Nw, Ki]: see :class:`ImageCoupling`;
      side_capacity: side pairs listed per fluid particle (Cs).
    The flag is set when a fluid particle has more than Cs side pairs (reported as a
    neighbour-list overflow: nothing is dropped silently).
    """
    k = pair.shape[1]
    slots = jnp.broadcast_to(jnp.arange(k, dtype=jnp.int32)[None, :], pair.shape)
    side_slot, count = neighbors.compact_rows(pair, slots, side_capacity, pad=k)
    overflow = jnp.max(count, initial=0) > side_capacity
    side_wall = jnp.where(
        side_slot < k, jnp.take_along_axis(wall_index, jnp.minimum(side_slot, k - 1), axis=1), 0)
    coupling = ImageCoupling(pair=pair, image_idx=image_idx, weights=weights,
                             side_slot=side_slot, side_wall=side_wall)
    return coupling, overflow


def image_weights(image, side, fluid_position, image_idx, dx):
    """Normalised Shepard weights [Nw, K] of the fluid near each side-wall image, and the
    mask [Nw] of images with fluid within ``IMAGE_SUPPORT dx`` (see :func:`image_values`).
    Rows of images without fluid (air) and of bed/lid particles are zero."""
    m = fluid_position.shape[0]
    valid = image_idx < m
    safe = jnp.where(valid, image_idx, 0)
    r = kernels.safe_norm(image[:, None, :] - fluid_position[safe])
    weight = jnp.where(valid, kernels.w(r, 0.5 * IMAGE_SUPPORT * dx), 0.0)
    total = jnp.sum(weight, axis=1)
    found = side & (total > 0)
    weight = weight / jnp.where(total > 0, total, 1.0)[:, None]
    return jnp.where(found[:, None], weight, 0.0), found


def image_values(weights, found, fields, image_idx):
    """Fluid fields at the side-wall images (symmetry-plane walls), [Nw, F] (zero where
    ``found`` [Nw], the images with fluid within ``IMAGE_SUPPORT dx``, is false).

    A vertical wall is a symmetry plane: the momentum equation normal to a fixed
    vertical wall gives ``dP/dn = rho (g.n - Du_n/Dt) = 0``, so the wall particle at
    ``r_w`` carries the fluid state (pressure, number density, density) at its mirror
    image ``r_w'`` -- the ghost-particle idea of Colagrossi & Landrini 2003 (J. Comput.
    Phys. 191:448) applied to fixed wall particles. The value is the Shepard interpolant
    ``sum_f q_f W(r_w' - r_f, h_i) / sum_f W`` over the fluid within ``2 h_i = 0.95 dx``
    of the image; on the initial lattice it is exactly the state of the fluid particle at
    the image (its lattice neighbours, at dx, are outside the support with a margin that
    round-off cannot cross), so
    the tank at rest is mirror-symmetric about each wall (no net wall-parallel or
    wall-normal force from the wall beyond the fluid's own). An image with no fluid
    within ``0.95 dx`` (above the free surface, or in a gap) is reported as not found.

    Args:
      weights, found: from :func:`image_weights`; fields [M, F];
      image_idx [Nw, K] indices into the fluid arrays (pad ``>= M``).
    """
    m = fields.shape[0]
    value = jnp.einsum("wk,wkf->wf", weights, fields[jnp.minimum(image_idx, m - 1)])
    return jnp.where(found[:, None], value, 0.0)
