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


def compact_rows(mask, values, capacity: int, pad: int):
    """Per row, the ``values`` [R, L] int where ``mask`` [R, L] is set, in order, packed into
    [R, capacity] (rest ``pad``), and the true counts [R] int32 (a count above ``capacity``
    means entries were left out: the caller reports it as an overflow)."""
    count = jnp.sum(mask, axis=1).astype(jnp.int32)
    slot = jnp.where(mask, jnp.cumsum(mask, axis=1) - 1, capacity)  # out of range: dropped
    rows = jnp.broadcast_to(jnp.arange(mask.shape[0])[:, None], mask.shape)
    packed = jnp.full((mask.shape[0], capacity), pad, dtype=jnp.int32)
    return packed.at[rows, slot].set(values.astype(jnp.int32), mode="drop"), count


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
          cell_capacity: int, targets_from: int = 0) -> NeighborList:
    """Build the neighbour list of the first ``n_rows`` particles (pure, jit-able).

    Args:
      position: [N, 2] m.
      targets_from: only particles with index >= this are listed as neighbours (0: all;
        ``n_rows``: the rows search the other particles only, as the side-wall images do).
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
    block = cell_xy[:n_rows, None, :] + offsets[None]
    valid = jnp.all((block >= 0) & (block < jnp.array([nx, ny])), axis=-1)
    block_id = jnp.where(valid, block[..., 0] + nx * block[..., 1], grid.n_cells)
    cand = table[block_id].reshape(n_rows, -1)  # [n_rows, 9 C]

    pos_pad = jnp.concatenate([position, jnp.full((1, 2), jnp.inf, position.dtype)])
    r_ab = position[:n_rows, None, :] - pos_pad[cand]
    r2 = jnp.sum(r_ab * r_ab, axis=-1)
    self_index = jnp.arange(n_rows, dtype=jnp.int32)[:, None]
    mask = (cand < n) & (cand >= targets_from) & (cand != self_index) & (r2 < cutoff * cutoff)

    idx, count = compact_rows(mask, cand, capacity, pad=n)
    return NeighborList(
        idx=idx, count=count, reference_position=position,
        capacity_overflow=jnp.max(count) > capacity, cell_overflow=cell_overflow,
        out_of_domain=~jnp.all(inside))


def estimate_capacity(position, *, n_rows: int, cutoff: float, margin: float = 1.4,
                      multiple: int = 8) -> int:
    """Host-side capacity estimate: max brute-force count times ``margin``, rounded up."""
    pos = np.asarray(position, dtype=np.float64)
    counts = pair_counts(pos[:n_rows], pos, cutoff) - 1  # less the particle itself
    k = int(np.max(counts)) if counts.size else 0
    return int(math.ceil(k * margin / multiple) * multiple)


def pair_counts(rows, targets, cutoff: float):
    """Host-side count of ``targets`` [T, 2] within ``cutoff`` of each of ``rows`` [R, 2]
    (numpy, in blocks of 512 rows), [R] int."""
    rows, targets = np.asarray(rows, np.float64), np.asarray(targets, np.float64)
    counts = [np.zeros(0, int)]
    for start in range(0, len(rows), 512):
        d = rows[start:start + 512, None, :] - targets[None, :, :]
        counts.append(((d**2).sum(-1) < cutoff**2).sum(1))
    return np.concatenate(counts)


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
