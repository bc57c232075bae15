"""Wall treatment behind one interface: a wall model, chosen once per scheme.

Walls are fixed particles (>= 3 layers on the fluid lattice). A wall model supplies every
wall term of the step, so no other stage knows which model runs:

* ``predicted(wall_position, gravity, dt)`` -- the walls in the predicted configuration
  (positions and velocity) where rho* and div u* are evaluated;
* ``terms(...)`` -> :class:`WallTerms` -- the walls' pressure, volume and density as the
  PPE and the pressure gradient see them;
* ``gradient_jump(terms, pressure)`` -- ``P_w - P_a`` on every wall pair once P is known;
* ``guard(position, velocity)`` -- the kinematic backstop against wall penetration.

Two models:

* :class:`MirrorWalls` (scheme ``"jsph"``). Bed and lid: hydrostatic mirror of the fluid
  particle, ``P_w = P_a + rho_a g (y_a - y_w)`` (``dP/dn = rho g.n``, a known jump on the
  PPE's right-hand side). Side walls: symmetry planes. A fixed vertical wall has
  ``dP/dn = rho (g.n - Du_n/Dt) = 0``, so a side-wall particle carries the fluid state
  (pressure, number density, density) at its mirror image (:func:`image_values`), the
  pressure as an implicit coupling in symmetric least-squares form
  (:func:`jsph.physics.ppe.solve`). Every wall is free-slip in the continuity equation:
  ``div u*`` takes only the wall-normal relative velocity (:func:`wall_normal`). The walls
  follow the gravity predictor and the kinematic guard is on.
* :class:`PlainWalls` (scheme ``"seed"``): ``P_w = P_a`` on every wall pair (pure Neumann),
  walls fixed, no guard -- the seed paper's walls as written.

Either way the PPE matrix stays symmetric.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import kernels, neighbors
from ..pairs import Pairs


def bed_lid_jump(pairs: Pairs, density, gravity, horizontal, pressure_prev):
    """Hydrostatic-mirror jump ``P_w - P_a`` on the bed and lid pairs, [M, K] Pa (0 elsewhere).

    A horizontal wall (n = +-y) has ``dP/dn = rho g.n``; the mirror of particle a in it
    carries ``P_w = P_a + rho_a gravity (y_a - y_w)`` (the tangential offset is horizontal,
    where g has no component), so the same P_w balances gravity in the PPE and in the
    pressure gradient. ``r_ab = r_a - r_w`` so ``y_a - y_w = r_ab[..., 1]``.

    The wall holds no tension the fluid does not have: the mirror pressure is floored at
    zero, ``P_w >= 0``, with the particle's pressure of the last step (``pressure_prev`` [M],
    so the jump stays a known right-hand side of the PPE). Without the floor a wall
    particle above the free surface reads ``P_w = -rho g (y_w - y_a) < 0`` and sucks the
    corner particle up the wall. ``horizontal`` [M, K]: the pair's wall particle is a bed or
    lid particle (:func:`is_horizontal`).
    """
    jump = density[:, None] * gravity * pairs.r_ab[..., 1]
    floor = -jnp.maximum(pressure_prev, 0.0)[:, None]
    return jnp.where(pairs.wall & horizontal, jnp.maximum(jump, floor), 0.0)


def is_horizontal(wall_position, tank):
    """Wall particles of the bed or the lid (outside y_bottom / y_lid), [Nw] bool."""
    y = wall_position[:, 1]
    return (y < tank[2]) | (y > tank[3])


def gravity_shift(wall_position, gravity, dt):
    """Wall positions moved by the gravity predictor ``-g dt^2``.

    In the predicted configuration the fluid has fallen by ``g dt^2`` relative to fixed walls;
    with mirror walls the wall's reaction to gravity is already in the Neumann flux, so the
    walls are moved with the fluid when rho* and div u* are evaluated, which avoids counting
    it twice (docs/method.md, "Walls").
    """
    return wall_position.at[:, 1].add(-gravity * dt * dt)


def guard(position, velocity, tank, dx):
    """Kinematic guard: zero the inward wall-normal velocity of particles within
    ``0.25 dx`` of a tank wall plane (x = tank[0], x = tank[1], y = tank[2], and the lid
    y = tank[3], inf if open).

    The backstop against wall penetration (docs/method.md, "Walls"). Returns [M, 2] m/s.
    """
    x_left, x_right, y_bottom, y_top = tank
    band = 0.25 * dx
    u, v = velocity[:, 0], velocity[:, 1]
    u = jnp.where((position[:, 0] < x_left + band) & (u < 0.0), 0.0, u)
    u = jnp.where((position[:, 0] > x_right - band) & (u > 0.0), 0.0, u)
    v = jnp.where((position[:, 1] < y_bottom + band) & (v < 0.0), 0.0, v)
    v = jnp.where((position[:, 1] > y_top - band) & (v > 0.0), 0.0, v)
    return jnp.stack([u, v], axis=-1)


def wall_normal(side_pair, dtype):
    """The axis normal to each pair's wall, [M, K, 2]: x on the side-wall pairs (``side_pair``
    [M, K] bool), y on every other pair (the bed and lid; the value is only read on wall
    pairs). The sign does not matter: the divergence takes ``(u . n) n``."""
    x = jnp.asarray([1.0, 0.0], dtype)
    y = jnp.asarray([0.0, 1.0], dtype)
    return jnp.where(side_pair[..., None], x, y)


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
    """Side-wall images in the PPE (:func:`jsph.physics.ppe.operator`); build with
    :func:`image_coupling`.

    The (fluid, side-wall) pairs are held as one compact list of E edges for the whole
    step (``Static.side_capacity``), each with the image's fluid and Shepard weights, so
    every CG iteration touches only the slots of pairs that can exist: a few hundred of the
    [M, K] pair slots are side pairs, and the per-row layout [M, Cs] that came before it
    was mostly empty and cost 60 % of each CG iteration on CPU (docs/performance.md).

    Attributes:
      pair: [M, K] bool, the (fluid, side-wall) pairs;
      image_idx: [R, Ki] fluid indices near each image (pad ``>= M``), one row per image
        (the step lists the side-wall particles' images and one empty row for the others);
      weights: [R, Ki] normalised Shepard weights (:func:`image_weights`);
      row, slot, image_row: [E] the edges' fluid particle a, its slot k in the pair arrays
        and the image row of its wall particle (pads: row and slot 0, ``valid`` false);
      valid: [E] bool, a real edge;
      fluid: [E, Ki] the fluid near the edge wall's image (pad: ``M - 1`` with weight 0);
      fluid_weight: [E, Ki] their weights ``s_wf`` (0 on pads and on pad edges).
    """
    pair: jax.Array
    image_idx: jax.Array
    weights: jax.Array
    row: jax.Array
    slot: jax.Array
    image_row: jax.Array
    valid: jax.Array
    fluid: jax.Array
    fluid_weight: jax.Array

    def wall_pressure(self, pressure):
        """``P_w = sum_f s_wf P_f`` [R] Pa, one per image row."""
        m = pressure.shape[0]
        return jnp.sum(self.weights * pressure[jnp.minimum(self.image_idx, m - 1)], axis=1)

    def edge_image_pressure(self, pressure):
        """``P_w`` of each edge's wall [E] Pa (the gather form of :meth:`wall_pressure`)."""
        return jnp.sum(self.fluid_weight * pressure[self.fluid], axis=1)

    def compact(self, values):
        """Pair values [M, K] on the edges, [E] (0 on pad edges)."""
        return jnp.where(self.valid, values[self.row, self.slot], 0.0)

    def to_rows(self, values, m: int):
        """``sum_(e: a_e = a) v_e`` [M] of edge values ``v`` [E]."""
        return jnp.zeros((m,), values.dtype).at[self.row].add(values)

    def to_images(self, values, m: int, power: int = 1):
        """``sum_e sum_f s_(w_e f)^power v_e`` onto the image fluid f, [M], of edge values
        ``v`` [E]; ``power = 1`` is the transpose of :meth:`edge_image_pressure`."""
        return jnp.zeros((m,), values.dtype).at[self.fluid].add(
            self.fluid_weight**power * values[:, None])


jax.tree_util.register_dataclass(
    ImageCoupling, data_fields=["pair", "image_idx", "weights", "row", "slot", "image_row", "valid",
                                "fluid", "fluid_weight"], meta_fields=[])


def image_coupling(pair, image_row, image_idx, weights, *, side_capacity: int):
    """Assemble :class:`ImageCoupling` once per step, and its overflow flag [] bool.

    Args:
      pair [M, K] bool: the (fluid, side-wall) pairs; image_row [M, K]: the row of each
        pair's wall particle in ``image_idx`` [R, Ki] and ``weights`` [R, Ki] (see
        :class:`ImageCoupling`);
      side_capacity: side pairs listed in all (E, ``Static.side_capacity``).
    The flag is set when there are more than E side pairs (reported as a neighbour-list
    overflow, which re-allocates: nothing is dropped silently).
    """
    m, k = pair.shape
    edge, count = neighbors.first_set(pair, side_capacity)
    valid = edge < m * k
    edge = jnp.where(valid, edge, 0)
    row, slot = edge // k, edge % k
    edge_image = image_row.reshape(-1)[edge]
    fluid = image_idx[edge_image]
    fluid_weight = jnp.where(valid[:, None] & (fluid < m), weights[edge_image], 0.0)
    coupling = ImageCoupling(pair=pair, image_idx=image_idx, weights=weights, row=row,
                             slot=slot, image_row=edge_image, valid=valid,
                             fluid=jnp.minimum(fluid, m - 1), fluid_weight=fluid_weight)
    return coupling, count > side_capacity


def image_weights(image, side, fluid_position, image_idx, dx):
    """Normalised Shepard weights [R, K] of the fluid near each of R images (``image``
    [R, 2], ``side`` [R] bool: a side-wall image), and the mask [R] of images with fluid
    within ``IMAGE_SUPPORT dx`` (see :func:`image_values`).
    Rows of images without fluid (air) and rows with ``side`` false are zero."""
    m = fluid_position.shape[0]
    valid = image_idx < m
    safe = jnp.where(valid, image_idx, 0)
    r = kernels.safe_norm(image[:, None, :] - fluid_position[safe])
    weight = jnp.where(valid, kernels.w(r, 0.5 * IMAGE_SUPPORT * dx), 0.0)
    total = jnp.sum(weight, axis=1)
    found = side & (total > 0)
    weight = weight / jnp.where(total > 0, total, 1.0)[:, None]
    return jnp.where(found[:, None], weight, 0.0), found


def support_only(image_idx, weights, capacity: int, pad: int):
    """The image lists cut to the fluid inside the interpolant's support (weight > 0),
    ``capacity`` slots per image (``Static.image_capacity``; the search radius
    ``IMAGE_CUTOFF dx`` lists about twice as many): ``(image_idx, weights, overflow)``,
    pads ``pad`` (M) with weight 0; overflow [] bool when an image has more."""
    safe, used, count = neighbors.packed_slots(weights > 0, capacity)
    idx = jnp.where(used, jnp.take_along_axis(image_idx, safe, axis=1), pad)
    return (idx, jnp.where(used, jnp.take_along_axis(weights, safe, axis=1), 0.0),
            jnp.max(count, initial=0) > capacity)


def image_values(weights, found, fields, image_idx):
    """Fluid fields at the side-wall images (symmetry-plane walls), [R, F] for R image rows
    (zero where ``found`` [R], the images with fluid within ``IMAGE_SUPPORT dx``, is false).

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
      image_idx [R, K] indices into the fluid arrays (pad ``>= M``).
    """
    m = fields.shape[0]
    value = jnp.einsum("wk,wkf->wf", weights, fields[jnp.minimum(image_idx, m - 1)])
    return jnp.where(found[:, None], value, 0.0)


class WallTerms(NamedTuple):
    """The walls as the PPE and the pressure gradient see them (one step).

    Attributes:
      jump: [M, K] Pa, ``P_w - P_a`` on the wall pairs known before the solve (bed/lid
        mirrors); 0 on the side pairs, whose pressure is solved for through ``image``.
      image: :class:`ImageCoupling` of the side walls, or None.
      wall_volume, wall_density, wall_sigma: [M, K] the walls' own volume (m^2), density
        (kg/m^3) and number density (1/m^2), or None: a wall neighbour then is a mirror of
        particle a (``sigma_w = sigma_a``, ``rho_w = rho_a``).
      side_pair: [M, K] bool, the side-wall pairs (or None); image_row: [M, K] the row of
        each pair's wall particle in the image lists (``image``); air_pair: [M, K] bool, the
        side-wall pairs whose image has no fluid (above the free surface), or None.
      overflow: [] bool, an image list overflowed (reported as a neighbour-list overflow).
      normal: [M, K, 2] the unit normal of each pair's wall (x on the side walls, y on the
        bed and lid), or None: the divergence then takes the whole relative velocity
        (:func:`jsph.physics.ppe.velocity_divergence`).
    """
    jump: jax.Array
    image: ImageCoupling | None
    wall_volume: jax.Array | None
    wall_density: jax.Array | None
    wall_sigma: jax.Array | None
    side_pair: jax.Array | None
    image_row: jax.Array | None
    overflow: jax.Array
    air_pair: jax.Array | None = None
    normal: jax.Array | None = None


@dataclass(frozen=True)
class PlainWalls:
    """The seed's walls: ``P_w = P_a`` (plain Neumann), fixed, no guard."""

    static: object

    def predicted(self, wall_position, gravity, dt):
        """Wall positions [Nw, 2] m and velocity [2] m/s where rho* and div u* are evaluated."""
        return wall_position, jnp.zeros((2,), wall_position.dtype)

    def terms(self, *, pairs: Pairs, wall_position, r_n, r_star, idx, sigma, density,
              pressure_prev, gravity) -> WallTerms:
        return WallTerms(jump=jnp.zeros_like(pairs.w), image=None, wall_volume=None,
                         wall_density=None, wall_sigma=None, side_pair=None, image_row=None,
                         overflow=jnp.asarray(False))

    def gradient_jump(self, terms: WallTerms, pressure):
        return terms.jump

    def guard(self, position, velocity):
        return velocity


IMAGE_CUTOFF = 1.25  #: side-wall image search radius / dx (interpolant support 0.95 dx; the
#: list is built at r^n and used at r*, so the margin covers the predictor's move)


@dataclass(frozen=True)
class MirrorWalls:
    """Hydrostatic-mirror bed and lid, symmetry-image side walls, gravity-consistent
    predicted walls and the kinematic guard (module docstring)."""

    static: object

    def predicted(self, wall_position, gravity, dt):
        """The walls moved by the gravity predictor ``-g dt^2`` (:func:`gravity_shift`), and
        their velocity ``-g dt`` [2] m/s."""
        dtype = wall_position.dtype
        velocity = dt * jnp.stack([jnp.zeros_like(gravity), -gravity]).astype(dtype)
        return gravity_shift(wall_position, gravity, dt), velocity

    def terms(self, *, pairs: Pairs, wall_position, r_n, r_star, idx, sigma, density,
              pressure_prev, gravity) -> WallTerms:
        """Bed/lid jumps and the side-wall image coupling at r* (images found at r^n).

        Args: pairs at r*; wall_position [Nw, 2] (fixed, not the predicted ones); r_n, r_star
        [M, 2]; idx [M, K] the neighbour list; sigma, density [M] at r*; pressure_prev [M]
        the last step's pressure (floor of the mirror); gravity [] m/s^2."""
        st = self.static
        m, dx = r_n.shape[0], st.dx
        n_all = m + wall_position.shape[0]
        horizontal = jnp.concatenate([jnp.zeros((m,), bool), is_horizontal(wall_position, st.tank)])
        horizontal_pair = horizontal[jnp.minimum(idx, n_all - 1)]
        jump = bed_lid_jump(pairs, density, gravity, horizontal_pair, pressure_prev)

        # the images of the side-wall particles only (Static.n_side_walls of them; the
        # bed and lid have no image), searched among the fluid alone; one empty image row
        # (index n_side) stands for every bed/lid particle
        images, side = side_wall_images(wall_position, st.tank)
        n_walls, n_side = wall_position.shape[0], st.n_side_walls
        (side_walls,) = jnp.nonzero(side, size=n_side, fill_value=n_walls - 1)
        row_of_wall = jnp.full((n_walls,), n_side, jnp.int32).at[side_walls].set(
            jnp.arange(n_side, dtype=jnp.int32))
        queries = images[side_walls]
        image_nbrs = neighbors.build(
            jax.lax.stop_gradient(r_n), n_rows=n_side, queries=jax.lax.stop_gradient(queries),
            cutoff=IMAGE_CUTOFF * dx,
            grid=neighbors.make_grid(st.domain_lo, st.domain_hi, IMAGE_CUTOFF * dx),
            capacity=2 * st.image_capacity, cell_capacity=max(8, st.cell_capacity // 2))
        image_row = row_of_wall[jnp.clip(idx - m, 0, n_walls - 1)]
        side_pair = pairs.wall & ~horizontal_pair
        weights, found = image_weights(queries, jnp.ones((n_side,), bool), r_star,
                                       image_nbrs.idx, dx)
        image_idx, weights, support_overflow = support_only(image_nbrs.idx, weights,
                                                            st.image_capacity, m)
        image_idx = jnp.concatenate([image_idx, jnp.full((1, st.image_capacity), m, jnp.int32)])
        weights = jnp.concatenate([weights, jnp.zeros((1, st.image_capacity), weights.dtype)])
        found = jnp.concatenate([found, jnp.zeros((1,), bool)])
        coupling, side_overflow = image_coupling(side_pair, image_row, image_idx, weights,
                                                 side_capacity=st.side_capacity)
        # the wall's volume and density are those of the fluid at the image (known: they do
        # not depend on P); its pressure is the image of the unknown pressure
        state = image_values(weights, found, jnp.stack([sigma, density], axis=-1), image_idx)
        known = side_pair & found[image_row]
        wall_sigma = jnp.where(known, state[image_row, 0], sigma[:, None])
        wall_density = jnp.where(known, state[image_row, 1], density[:, None])
        return WallTerms(jump=jump, image=coupling, wall_volume=1.0 / wall_sigma,
                         wall_density=wall_density, wall_sigma=wall_sigma, side_pair=side_pair,
                         image_row=image_row,
                         overflow=image_nbrs.overflow | support_overflow | side_overflow,
                         air_pair=side_pair & ~found[image_row],
                         normal=wall_normal(side_pair, pairs.r_ab.dtype))

    def gradient_jump(self, terms: WallTerms, pressure):
        """``P_w - P_a`` [M, K] Pa with the side walls' image pressure of the solved P."""
        image_pressure = terms.image.wall_pressure(pressure)[terms.image_row]
        return jnp.where(terms.side_pair, image_pressure - pressure[:, None], terms.jump)

    def guard(self, position, velocity):
        return guard(position, velocity, self.static.tank, self.static.dx)
