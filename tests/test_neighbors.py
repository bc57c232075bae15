"""Unit tests of the cell-binned padded neighbour list (jsph.neighbors).

``neighbors.build`` is compared row by row with the O(N^2) ``neighbors.brute_force``
reference on a uniform random set, a strongly clustered set and the default dam-break
scene; the three overflow flags are checked at their exact thresholds; a jitted build
must reproduce the eager one bit for bit.
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsph import config, neighbors, scenes




# ---------------------------------------------------------------- point sets

def uniform_set(n=800, seed=0):
    return np.random.default_rng(seed).uniform(0.0, 1.0, (n, 2))


def clustered_set(seed=1):
    """Five tight Gaussian blobs of different widths plus a sparse uniform background."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.2, 0.8, (5, 2))
    widths = (0.004, 0.008, 0.015, 0.02, 0.03)
    blobs = [c + w * rng.standard_normal((150, 2)) for c, w in zip(centres, widths)]
    background = rng.uniform(0.0, 1.0, (100, 2))
    pos = np.concatenate(blobs + [background])
    return pos[rng.permutation(len(pos))]


@functools.lru_cache(maxsize=None)
def dam_break_scene():
    return scenes.build(config.Config())


# ---------------------------------------------------------------- helpers

def grid_for(position, cutoff, pad=None):
    pad = cutoff if pad is None else pad
    lo = np.min(position, axis=0) - pad
    hi = np.max(position, axis=0) + pad
    return neighbors.make_grid(tuple(lo), tuple(hi), cutoff)


def true_counts(position, n_rows, cutoff):
    return np.array([len(s) for s in neighbors.brute_force(position, n_rows=n_rows,
                                                           cutoff=cutoff)])


def max_cell_occupancy(position, grid):
    cell_xy = np.floor((np.asarray(position, np.float64) - np.asarray(grid.lo)) / grid.cell)
    cell_xy = cell_xy.astype(np.int64)
    assert np.all(cell_xy >= 0) and np.all(cell_xy < np.asarray(grid.shape))
    _, occupancy = np.unique(cell_xy[:, 0] + grid.shape[0] * cell_xy[:, 1], return_counts=True)
    return int(occupancy.max())


def near_cutoff_pairs(position, n_rows, cutoff, rel=1e-5):
    """Pairs (a, b) whose distance is within ``rel`` of the cutoff: membership may flip with
    the rounding of r^2 in the build's dtype, so either answer is accepted for them."""
    pos = np.asarray(position, np.float64)
    d2 = ((pos[:n_rows, None, :] - pos[None, :, :]) ** 2).sum(-1)
    return [np.nonzero(row)[0] for row in np.abs(d2 - cutoff**2) < rel * cutoff**2]


def assert_matches_brute_force(nl, position, n_rows, cutoff):
    """Every row holds exactly the brute-force set, once each, padded with N at the end
    (pairs within 1e-5 relative of the cutoff may go either way, see near_cutoff_pairs)."""
    n = len(position)
    ref = neighbors.brute_force(np.asarray(position), n_rows=n_rows, cutoff=cutoff)
    ambiguous = near_cutoff_pairs(position, n_rows, cutoff)
    assert sum(len(x) for x in ambiguous) <= 4  # the comparison is essentially exact
    idx = np.asarray(nl.idx)
    count = np.asarray(nl.count)
    assert idx.shape == (n_rows, nl.capacity) and idx.dtype == np.int32
    assert count.shape == (n_rows,)
    for a in range(n_rows):
        row = idx[a]
        k = int(count[a])
        assert np.all(row[:k] < n) and np.all(row[k:] == n), f"row {a}: padding not at the end"
        got = np.sort(row[row < n])
        assert len(np.unique(got)) == len(got), f"row {a}: duplicate neighbours"
        if len(ambiguous[a]) == 0:
            np.testing.assert_array_equal(got, ref[a], err_msg=f"row {a}")
        else:
            np.testing.assert_array_equal(np.setdiff1d(got, ambiguous[a]),
                                          np.setdiff1d(ref[a], ambiguous[a]), err_msg=f"row {a}")
    assert not bool(nl.capacity_overflow)
    assert not bool(nl.cell_overflow)
    assert not bool(nl.out_of_domain)
    assert not bool(nl.overflow)


#: jitted build; every shape-fixing argument is static (Grid is frozen and hashable)
BUILD = jax.jit(neighbors.build,
                static_argnames=("n_rows", "cutoff", "grid", "capacity", "cell_capacity"))


def build_case(position, n_rows, cutoff, dtype, capacity=None, cell_capacity=None, grid=None):
    grid = grid_for(position, cutoff) if grid is None else grid
    if capacity is None:
        capacity = neighbors.estimate_capacity(position, n_rows=n_rows, cutoff=cutoff)
    if cell_capacity is None:
        cell_capacity = max_cell_occupancy(position, grid) + 4
    nl = BUILD(jnp.asarray(position, dtype), n_rows=n_rows, cutoff=cutoff, grid=grid,
               capacity=capacity, cell_capacity=cell_capacity)
    return nl, grid, capacity, cell_capacity


# ---------------------------------------------------------------- build vs brute force

@pytest.mark.parametrize("rows", ["all", "first_600"])
def test_uniform_random_set(dtype, rows):
    pos = uniform_set()
    n_rows = len(pos) if rows == "all" else 600  # the remaining 200 act as wall particles
    cutoff = 0.06
    pos = np.asarray(jnp.asarray(pos, dtype), np.float64)  # compare on the rounded positions
    nl, *_ = build_case(pos, n_rows, cutoff, dtype)
    assert_matches_brute_force(nl, pos, n_rows, cutoff)
    assert np.asarray(nl.count).max() > 5  # a non-trivial case


def test_clustered_set(dtype):
    pos = clustered_set()
    cutoff = 0.03
    n_rows = len(pos)
    pos = np.asarray(jnp.asarray(pos, dtype), np.float64)
    nl, grid, _, _ = build_case(pos, n_rows, cutoff, dtype)
    counts = np.asarray(nl.count)
    # strongly inhomogeneous: dense blob cores and isolated background points
    assert counts.max() > 100 and counts.min() == 0
    assert max_cell_occupancy(pos, grid) > 100
    assert_matches_brute_force(nl, pos, n_rows, cutoff)


def test_closest_pair_diagnostic_is_the_brute_force_one_over_moving_particles(dtype):
    """jsph.diagnostics.closest_pair (the rollout's per-step clustering series) reads the
    neighbour list: it equals the brute-force smallest distance between two moving particles,
    and a wall particle closer than any of them is not counted."""
    from jsph import diagnostics
    pos = uniform_set()
    n_rows, cutoff, dx = 600, 0.06, 0.01
    pos[3] = pos[7] + [0.0007, 0.0]          # two moving particles 0.07 dx apart
    pos[650] = pos[20] + [0.0001, 0.0]        # a "wall" particle closer still
    pos = np.asarray(jnp.asarray(pos, dtype), np.float64)
    nl, *_ = build_case(pos, n_rows, cutoff, dtype)
    got = float(diagnostics.closest_pair(jnp.asarray(pos, dtype), nl.idx, dx))
    moving = pos[:n_rows]
    d = np.linalg.norm(moving[:, None] - moving[None], axis=-1)[np.triu_indices(n_rows, 1)]
    assert got == pytest.approx(d.min() / dx, rel=1e-4) and got == pytest.approx(0.07, rel=1e-2)


def test_query_points_list_the_particles_near_them(dtype):
    """``queries``: rows that are points, not particles (the side-wall images). Each row is
    the brute-force set of particles within the cutoff of its point; only the particles
    are binned, and a query point on top of a particle lists it (no self to exclude)."""
    pos = uniform_set(n=600, seed=4)
    queries = np.concatenate([uniform_set(n=150, seed=5), pos[:10]])
    cutoff = 0.06
    pos = np.asarray(jnp.asarray(pos, dtype), np.float64)
    queries = np.asarray(jnp.asarray(queries, dtype), np.float64)
    grid = grid_for(np.concatenate([pos, queries]), cutoff)
    everything = np.concatenate([queries, pos])  # brute force over queries + particles
    capacity = neighbors.estimate_capacity(everything, n_rows=len(queries), cutoff=cutoff)
    nl = jax.jit(neighbors.build, static_argnames=("n_rows", "cutoff", "grid", "capacity",
                                                    "cell_capacity"))(
        jnp.asarray(pos, dtype), n_rows=len(queries), cutoff=cutoff, grid=grid,
        capacity=capacity, cell_capacity=max_cell_occupancy(pos, grid) + 4,
        queries=jnp.asarray(queries, dtype))
    d2 = ((queries[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
    idx, count = np.asarray(nl.idx), np.asarray(nl.count)
    assert idx.shape[0] == len(queries) and not bool(nl.overflow)
    for a in range(len(queries)):
        got = np.sort(idx[a][idx[a] < len(pos)])
        sure = np.nonzero(d2[a] < cutoff**2 * (1 - 1e-5))[0]
        maybe = np.nonzero(d2[a] < cutoff**2 * (1 + 1e-5))[0]
        assert set(sure) <= set(got) <= set(maybe), f"query {a}"
        assert len(got) == count[a]
    for a in range(150, len(queries)):  # the query on particle a - 150 lists it
        assert a - 150 in idx[a]
    assert count.max() > 5


@pytest.mark.parametrize("shape", [(37, 144), (5, 1), (3, neighbors.TRIANGULAR_MAX + 9)])
def test_prefix_count_and_first_set_are_cumsum_and_nonzero(shape):
    """The compaction helpers equal ``jnp.cumsum`` and ``jnp.nonzero(size=...)`` exactly, on
    both sides of the triangular-product length, with room to spare, at the exact number of
    set entries and one short (the count says how many there were: never a silent drop)."""
    rng = np.random.default_rng(shape[1])
    mask = jnp.asarray(rng.random(shape) < 0.3)
    np.testing.assert_array_equal(np.asarray(neighbors.prefix_count(mask)),
                                  np.cumsum(np.asarray(mask), axis=1))
    total = int(np.sum(np.asarray(mask)))
    for size in (total + 7, total, max(total - 1, 1)):
        index, count = jax.jit(neighbors.first_set, static_argnums=1)(mask, size)
        (ref,) = jnp.nonzero(mask.reshape(-1), size=size, fill_value=mask.size)
        np.testing.assert_array_equal(np.asarray(index), np.asarray(ref))
        assert int(count) == total
    empty = jnp.zeros(shape, bool)
    index, count = neighbors.first_set(empty, 4)
    assert int(count) == 0 and np.all(np.asarray(index) == empty.size)


def test_dam_break_scene():
    """The default dam-break scene with the grid, cutoff and capacities the rollout uses."""
    scene = dam_break_scene()
    st = scene.static
    pos = scene.particles.position
    grid = neighbors.make_grid(st.domain_lo, st.domain_hi, st.cutoff)
    assert grid.cell >= st.cutoff
    nl = BUILD(pos, n_rows=st.n_moving, cutoff=st.cutoff, grid=grid,
               capacity=st.capacity, cell_capacity=st.cell_capacity)
    assert st.n_moving < st.n  # fluid rows only; wall particles appear as neighbours
    assert_matches_brute_force(nl, np.asarray(pos, np.float64), st.n_moving, st.cutoff)
    idx = np.asarray(nl.idx)
    assert np.any((idx >= st.n_moving) & (idx < st.n))  # fluid rows see wall neighbours


# ---------------------------------------------------------------- overflow flags

def test_capacity_overflow_at_threshold():
    pos = uniform_set(400, seed=2)
    cutoff = 0.08
    n_rows = len(pos)
    k_max = int(true_counts(pos, n_rows, cutoff).max())
    grid = grid_for(pos, cutoff)
    nl_ok, *_ = build_case(pos, n_rows, cutoff, jnp.float32, capacity=k_max, grid=grid)
    assert not bool(nl_ok.capacity_overflow)  # K = max count is enough
    assert_matches_brute_force(nl_ok, pos, n_rows, cutoff)

    nl, *_ = build_case(pos, n_rows, cutoff, jnp.float32, capacity=k_max - 1, grid=grid)
    assert bool(nl.capacity_overflow)
    assert bool(nl.overflow)
    assert not bool(nl.cell_overflow) and not bool(nl.out_of_domain)
    assert nl.capacity == k_max - 1
    # counts stay the true counts; stored entries are a subset of the true sets
    ref = neighbors.brute_force(pos, n_rows=n_rows, cutoff=cutoff)
    np.testing.assert_array_equal(np.asarray(nl.count), [len(s) for s in ref])
    idx = np.asarray(nl.idx)
    for a in range(n_rows):
        got = idx[a][idx[a] < len(pos)]
        assert len(got) == min(len(ref[a]), k_max - 1)
        assert np.all(np.isin(got, ref[a]))


def test_cell_overflow_at_threshold():
    pos = clustered_set(seed=4)
    cutoff = 0.03
    n_rows = len(pos)
    grid = grid_for(pos, cutoff)
    c_max = max_cell_occupancy(pos, grid)
    nl_ok, *_ = build_case(pos, n_rows, cutoff, jnp.float32, cell_capacity=c_max, grid=grid)
    assert not bool(nl_ok.cell_overflow)
    assert_matches_brute_force(nl_ok, pos, n_rows, cutoff)

    nl, *_ = build_case(pos, n_rows, cutoff, jnp.float32, cell_capacity=c_max - 1, grid=grid)
    assert bool(nl.cell_overflow)
    assert bool(nl.overflow)
    assert not bool(nl.out_of_domain)


@pytest.mark.parametrize("where", ["right", "below", "far", "nan", "inf", "wall_row"])
def test_out_of_domain(where):
    pos = uniform_set(300, seed=5)
    cutoff = 0.07
    n_rows = 250
    grid = neighbors.make_grid((-0.1, -0.1), (1.1, 1.1), cutoff)
    hi = np.asarray(grid.lo) + grid.cell * np.asarray(grid.shape)  # grid upper corner
    nl, *_ = build_case(pos, n_rows, cutoff, jnp.float32, grid=grid)
    assert not bool(nl.out_of_domain)
    moved = pos.copy()
    particle = 17
    if where == "right":
        moved[particle] = [hi[0] + 0.01, 0.5]
    elif where == "below":
        moved[particle] = [0.5, grid.lo[1] - 1e-3]
    elif where == "far":
        moved[particle] = [1e12, -1e12]  # would overflow an int32 cell index
    elif where == "nan":
        moved[particle] = [np.nan, 0.5]
    elif where == "inf":
        moved[particle] = [0.5, np.inf]
    elif where == "wall_row":  # a non-row (wall) particle leaving the grid is reported too
        particle = 280
        moved[particle] = [hi[0] + 0.5, hi[1] + 0.5]
    nl = BUILD(jnp.asarray(moved, jnp.float32), n_rows=n_rows, cutoff=cutoff,
               grid=grid, capacity=nl.capacity, cell_capacity=64)
    assert bool(nl.out_of_domain)
    # the particles that stayed inside keep correct neighbour sets
    idx = np.asarray(nl.idx)
    ref = neighbors.brute_force(np.where(np.isfinite(moved), moved, 1e6), n_rows=n_rows,
                                cutoff=cutoff)
    for a in range(n_rows):
        if a != particle:
            np.testing.assert_array_equal(
                np.sort(idx[a][(idx[a] < len(pos)) & (idx[a] != particle)]),
                ref[a][ref[a] != particle])


# ---------------------------------------------------------------- jit

def test_jitted_build_equals_eager():
    """Eager (op-by-op) and jitted builds agree bit for bit (float32: the eager run costs
    ~2.5 s of per-op compilation, so it is not repeated per dtype; float64 builds are
    covered through the jitted BUILD above)."""
    dtype = jnp.dtype("float32")
    pos = clustered_set(seed=6)
    cutoff = 0.03
    n_rows = len(pos) - 100
    grid = grid_for(pos, cutoff)
    capacity = neighbors.estimate_capacity(pos, n_rows=n_rows, cutoff=cutoff)
    cell_capacity = max_cell_occupancy(pos, grid) + 4
    pos_j = jnp.asarray(pos, dtype)
    nl = neighbors.build(pos_j, n_rows=n_rows, cutoff=cutoff, grid=grid, capacity=capacity,
                         cell_capacity=cell_capacity)  # eager
    build = jax.jit(functools.partial(neighbors.build, n_rows=n_rows, cutoff=cutoff, grid=grid,
                                      capacity=capacity, cell_capacity=cell_capacity))
    nl_jit = build(pos_j)
    for name in ("idx", "count", "reference_position", "capacity_overflow", "cell_overflow",
                 "out_of_domain"):
        a, b = np.asarray(getattr(nl, name)), np.asarray(getattr(nl_jit, name))
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    # the compiled function updates the list at new positions (same shapes, no retrace)
    moved = np.asarray(pos_j, np.float64) + np.random.default_rng(7).uniform(-2e-3, 2e-3,
                                                                             pos.shape)
    moved = np.asarray(jnp.asarray(moved, dtype), np.float64)
    nl_moved = build(jnp.asarray(moved, dtype))
    assert_matches_brute_force(nl_moved, moved, n_rows, cutoff)
    assert build._cache_size() == 1
    # the skin check: largest displacement since the reference positions
    disp = float(jax.jit(neighbors.max_displacement)(jnp.asarray(moved, dtype), nl_jit))
    assert disp == pytest.approx(np.max(np.hypot(*(moved - np.asarray(pos_j)).T)),
                                 rel=1e-5)


def test_estimate_capacity():
    pos = clustered_set(seed=8)
    cutoff = 0.03
    k_max = int(true_counts(pos, len(pos), cutoff).max())
    cap = neighbors.estimate_capacity(pos, n_rows=len(pos), cutoff=cutoff, margin=1.4, multiple=8)
    assert cap % 8 == 0
    assert cap >= 1.4 * k_max and cap < 1.4 * k_max + 8
    assert math.isclose(neighbors.estimate_capacity(pos, n_rows=len(pos), cutoff=cutoff,
                                                    margin=1.0, multiple=1), k_max)


@pytest.mark.parametrize("seed", [0, 1])
def test_pair_counts_match_the_brute_force_count(seed):
    """The cell-binned host count (used to size every list of a scene) against all pairs:
    clustered, lattice (pairs at the cutoff, where the strict test decides, and the same
    float64 arithmetic must decide alike) and a few far-off rows and targets."""
    rng = np.random.default_rng(seed)
    cutoff = 0.03
    lattice = np.stack(np.meshgrid(np.arange(12), np.arange(9)), -1).reshape(-1, 2) * 0.01
    targets = np.concatenate([clustered_set(seed=seed), lattice, rng.uniform(-1.0, 2.0, (20, 2))])
    rows = np.concatenate([targets[::3], rng.uniform(-0.5, 1.5, (50, 2))])
    d2 = ((rows[:, None, :] - targets[None, :, :]) ** 2).sum(-1)
    expected = (d2 < cutoff**2).sum(1)
    got = neighbors.pair_counts(rows, targets, cutoff)
    np.testing.assert_array_equal(got, expected)
    assert expected.max() > 10  # the case has dense rows, not only empty ones
    assert neighbors.pair_counts(rows[:0], targets, cutoff).shape == (0,)
