"""Cell-binned, padded neighbour lists (jax-md style: allocate on the host, update under jit).

The list holds, for each of the first ``n_rows`` particles (the moving ones: fluid and
sediment come first, walls last), the indices of all particles within
``Static.cutoff = 2 kappa_max dx + skin`` as a padded ``[n_rows, K]`` int32 array; the pad
index is N. Fixed wall particles need no row of their own (they carry no unknowns).

Nothing is dropped silently: ``update`` returns flags for

* ``capacity_overflow`` -- a particle had more than K neighbours,
* ``cell_overflow`` -- a binning cell held more than ``cell_capacity`` particles,
* ``out_of_domain`` -- a particle left the binning grid ``[domain_lo, domain_hi)``,

and the rollout checks them once per chunk on the host (re-allocating or raising).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .kernels import safe_norm


@dataclass(frozen=True)
class NeighborList:
    """Padded neighbour indices and overflow flags.

    Attributes:
      idx: [n_rows, K] int32 neighbour indices, pad value N (self excluded).
      count: [n_rows] int32 true neighbour counts (may exceed K on overflow).
      reference_position: [N, 2] positions the list was built at (for the skin check).
      capacity_overflow, cell_overflow, out_of_domain: [] bool.
    """
    idx: jax.Array
    count: jax.Array
    reference_position: jax.Array
    capacity_overflow: jax.Array
    cell_overflow: jax.Array
    out_of_domain: jax.Array

    @property
    def capacity(self) -> int:
        return self.idx.shape[-1]

    @property
    def overflow(self):
        return self.capacity_overflow | self.cell_overflow


jax.tree_util.register_dataclass(
    NeighborList, data_fields=[f.name for f in dataclasses.fields(NeighborList)], meta_fields=[])


@dataclass(frozen=True)
class Grid:
    """Static binning grid: cell size >= cutoff so the 3x3 block covers the support."""
    lo: tuple
    cell: float
    shape: tuple  # (nx, ny)

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]


def make_grid(domain_lo, domain_hi, cutoff) -> Grid:
    nx = max(1, int(math.floor((domain_hi[0] - domain_lo[0]) / cutoff)))
    ny = max(1, int(math.floor((domain_hi[1] - domain_lo[1]) / cutoff)))
    cell = max((domain_hi[0] - domain_lo[0]) / nx, (domain_hi[1] - domain_lo[1]) / ny)
    return Grid(lo=tuple(float(v) for v in domain_lo), cell=float(cell), shape=(nx, ny))


TRIANGULAR_MAX = 256  #: rows up to this length are counted by a triangular product


def prefix_count(mask):
    """Inclusive running count of ``mask`` [..., L] bool along its last axis, int32.

    ``jnp.cumsum`` costs several ns per element on XLA:CPU; for short rows
    (L <= :data:`TRIANGULAR_MAX`: the candidate and pair rows of a step) a product with the
    upper-triangular ones matrix is the same count (exact: integer products and sums below
    2^24 in float32) at a fraction of the cost (docs/performance.md). Longer rows use
    ``jnp.cumsum`` (the product's cost grows like L^2)."""
    length = mask.shape[-1]
    if length > TRIANGULAR_MAX:
        return jnp.cumsum(mask.astype(jnp.int32), axis=-1, dtype=jnp.int32)
    upper = jnp.triu(jnp.ones((length, length), jnp.float32))
    return jnp.matmul(mask.astype(jnp.float32), upper,
                      precision=jax.lax.Precision.HIGHEST).astype(jnp.int32)


def compact_rows(mask, values, capacity: int, pad: int):
    """Per row, the ``values`` [R, L] int where ``mask`` [R, L] is set, in order, packed into
    [R, capacity] (rest ``pad``), and the true counts [R] int32 (a count above ``capacity``
    means entries were left out: the caller reports it as an overflow)."""
    running = prefix_count(mask)
    count = running[:, -1] if mask.shape[1] else jnp.zeros((mask.shape[0],), jnp.int32)
    slot = jnp.where(mask, running - 1, capacity)  # out of range: dropped
    rows = jnp.broadcast_to(jnp.arange(mask.shape[0])[:, None], mask.shape)
    packed = jnp.full((mask.shape[0], capacity), pad, dtype=jnp.int32)
    return packed.at[rows, slot].set(values.astype(jnp.int32), mode="drop"), count


def first_set(mask, size: int):
    """The flat indices of the first ``size`` set entries of ``mask`` [R, L], in row-major
    order, padded with ``R L`` (``jnp.nonzero(mask.ravel(), size=size, fill_value=R L)``),
    and the number of set entries []. Entry e is found by a binary search of e + 1 in the
    running count (per row by :func:`prefix_count`, plus the rows before): no scatter and
    no running count over all R L entries, the dear parts of ``jnp.nonzero`` on XLA:CPU."""
    r, length = mask.shape
    running = prefix_count(mask)
    per_row = running[:, -1]
    before = jnp.cumsum(per_row, dtype=jnp.int32) - per_row
    total = (before[:, None] + running).reshape(-1)
    wanted = jnp.arange(1, size + 1, dtype=jnp.int32)
    index = jnp.searchsorted(total, wanted, side="left", method="scan_unrolled")
    return index.astype(jnp.int32), jnp.sum(per_row)


def packed_slots(mask, capacity: int):
    """The slots k of each row's set ``mask`` [R, K] entries, in order, packed into
    ``capacity``: ``(slot, used, count)``, ``slot`` [R, capacity] clipped into [0, K) for
    ``take_along_axis`` (meaningless where ``used`` is false) and the true counts [R] (a
    count above ``capacity``: entries were left out, the caller reports an overflow)."""
    k = mask.shape[1]
    slots = jnp.broadcast_to(jnp.arange(k, dtype=jnp.int32)[None, :], mask.shape)
    slot, count = compact_rows(mask, slots, capacity, pad=k)
    return jnp.minimum(slot, k - 1), slot < k, count


def build(position, *, n_rows: int, cutoff: float, grid: Grid, capacity: int,
          cell_capacity: int, queries=None) -> NeighborList:
    """Build the neighbour list of the first ``n_rows`` particles (pure, jit-able).

    Args:
      position: [N, 2] m, the particles binned and listed.
      queries: optional [n_rows, 2] m, points that are not particles (the side-wall images):
        their rows list the particles of ``position`` within the cutoff, and only
        ``position`` is binned (``reference_position`` is then ``position``).
    """
    n = position.shape[0]
    nx, ny = grid.shape
    lo = jnp.asarray(grid.lo, position.dtype)
    cell_xy = jnp.floor((position - lo) / grid.cell).astype(jnp.int32)
    inside = jnp.all((cell_xy >= 0) & (cell_xy < jnp.array([nx, ny])), axis=1)
    inside &= jnp.all(jnp.isfinite(position), axis=1)
    cell_xy = jnp.clip(cell_xy, 0, jnp.array([nx - 1, ny - 1]))
    cell_id = cell_xy[:, 0] + nx * cell_xy[:, 1]

    # bin: sort by cell, rank inside the cell, scatter into [n_cells + 1, C] (last row empty)
    order = jnp.argsort(cell_id)
    sorted_cell = cell_id[order]
    first = jnp.searchsorted(sorted_cell, jnp.arange(grid.n_cells, dtype=jnp.int32))
    rank = jnp.arange(n, dtype=jnp.int32) - first[sorted_cell].astype(jnp.int32)
    cell_overflow = jnp.max(rank) >= cell_capacity
    table = jnp.full((grid.n_cells + 1, cell_capacity), n, dtype=jnp.int32)
    table = table.at[sorted_cell, rank].set(order.astype(jnp.int32), mode="drop")

    # candidates from the 3x3 block of cells around each row particle
    offsets = jnp.array([(i, j) for j in (-1, 0, 1) for i in (-1, 0, 1)], dtype=jnp.int32)
    if queries is None:
        rows, row_cell = position[:n_rows], cell_xy[:n_rows]
    else:
        rows = queries
        row_cell = jnp.clip(jnp.floor((queries - lo) / grid.cell).astype(jnp.int32), 0,
                            jnp.array([nx - 1, ny - 1]))
    block = row_cell[:, None, :] + offsets[None]
    valid = jnp.all((block >= 0) & (block < jnp.array([nx, ny])), axis=-1)
    block_id = jnp.where(valid, block[..., 0] + nx * block[..., 1], grid.n_cells)
    cand = table[block_id].reshape(n_rows, -1)  # [n_rows, 9 C]

    pos_pad = jnp.concatenate([position, jnp.full((1, 2), jnp.inf, position.dtype)])
    r_ab = rows[:, None, :] - pos_pad[cand]
    r2 = jnp.sum(r_ab * r_ab, axis=-1)
    mask = (cand < n) & (r2 < cutoff * cutoff)
    if queries is None:
        mask &= cand != jnp.arange(n_rows, dtype=jnp.int32)[:, None]

    idx, count = compact_rows(mask, cand, capacity, pad=n)
    return NeighborList(
        idx=idx, count=count, reference_position=position,
        capacity_overflow=jnp.max(count) > capacity, cell_overflow=cell_overflow,
        out_of_domain=~jnp.all(inside))


def estimate_capacity(position, *, n_rows: int, cutoff: float, margin: float = 1.4,
                      multiple: int = 8) -> int:
    """Host-side capacity estimate: the largest exact count (:func:`pair_counts`) times
    ``margin``, rounded up to ``multiple``."""
    pos = np.asarray(position, dtype=np.float64)
    counts = pair_counts(pos[:n_rows], pos, cutoff) - 1  # less the particle itself
    k = int(np.max(counts)) if counts.size else 0
    return int(math.ceil(k * margin / multiple) * multiple)


def pair_counts(rows, targets, cutoff: float):
    """Host-side count of ``targets`` [T, 2] within ``cutoff`` of each of ``rows`` [R, 2]
    (numpy), [R] int: the same strict test ``|r - t|^2 < cutoff^2`` in float64 as a brute
    force, on the candidates of the 3 x 3 cells of side ``cutoff`` around each row (targets
    sorted by cell once), so it costs O(R + T) rather than O(R T): a scene of 100k
    particles is sized in seconds."""
    rows, targets = np.asarray(rows, np.float64), np.asarray(targets, np.float64)
    counts = np.zeros(len(rows), int)
    if len(rows) == 0 or len(targets) == 0:
        return counts
    lo = np.minimum(rows.min(axis=0), targets.min(axis=0))
    cell_t = np.floor((targets - lo) / cutoff).astype(np.int64)
    cell_r = np.floor((rows - lo) / cutoff).astype(np.int64)
    stride = int(max(cell_t[:, 1].max(), cell_r[:, 1].max())) + 3  # y cells, with a ring
    key_t = (cell_t[:, 0] + 1) * stride + cell_t[:, 1] + 1
    order = np.argsort(key_t, kind="stable")
    keys, points = key_t[order], targets[order]
    for ox in (-1, 0, 1):
        for oy in (-1, 0, 1):
            key_r = (cell_r[:, 0] + 1 + ox) * stride + cell_r[:, 1] + 1 + oy
            start = np.searchsorted(keys, key_r, side="left")
            occupancy = np.searchsorted(keys, key_r, side="right") - start
            for j in range(int(occupancy.max(initial=0))):  # the j-th target of the cell
                has = np.nonzero(occupancy > j)[0]
                d = rows[has] - points[start[has] + j]
                counts[has] += (d**2).sum(-1) < cutoff**2
    return counts


def brute_force(position, *, n_rows: int, cutoff: float):
    """Reference O(N^2) neighbour sets (host, numpy): list of sorted index arrays."""
    pos = np.asarray(position, dtype=np.float64)
    out = []
    for a in range(n_rows):
        d2 = ((pos - pos[a]) ** 2).sum(-1)
        nb = np.nonzero(d2 < cutoff**2)[0]
        out.append(np.sort(nb[nb != a]))
    return out


def max_displacement(position, nbrs: NeighborList):
    """Largest displacement since the list was built, m (the skin check)."""
    return jnp.max(safe_norm(position - nbrs.reference_position))
