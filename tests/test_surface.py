"""Free-surface detection on a flat lattice block (jsph.physics.surface).

A 30 x 30 fluid block fills a tank with 3 wall layers below and at the sides
(``scenes.build`` of a hydrostatic scene). With beta = 0.95 exactly the top row is
flagged (sigma/sigma0 = 0.785 there and 0.997 one row down at h = 1.2 dx), nothing next to
the walls; +-2 % dx random jitter adds no interior flag (while beta = 0.99 does).
``surface.interior`` (the geometric audit) never calls a top-row particle interior and
calls every particle 3+ rows deep interior. ``surface.unanchored`` reports a free-floating
cluster without a Dirichlet node and nothing else.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsph import config, kernels, neighbors, scenes, step
from jsph.pairs import pair_geometry
from jsph.physics import density, surface
from jsph.state import SEDIMENT

DX = 0.01
N_SIDE = 30
BETA = 0.95


def hydrostatic_scene(kappa, jitter=0.0, seed=0, wall_height=0.35):
    """Open tank: walls below and at the sides only (T1), no lid even where the scene
    config offers one (a lid at wall_height = column_height would cover the surface)."""
    scene = {"kind": "hydrostatic", "dx": DX, "tank_width": N_SIDE * DX,
             "column_height": N_SIDE * DX, "wall_height": wall_height,
             "wall_layers": 3, "jitter": jitter, "seed": seed}
    if "lid" in {f.name for f in dataclasses.fields(config.SceneConfig)}:
        scene["lid"] = False
    cfg = config.from_dict({"scene": scene, "physics": {"kappa": kappa, "beta": BETA}})
    built = scenes.build(cfg)
    walls = np.asarray(built.particles.position)[built.static.n_moving:]
    assert len(walls) == len(scenes.wall_particles(N_SIDE * DX, wall_height, DX, 3))
    return built


@functools.partial(jax.jit, static_argnames=("n_rows", "cutoff", "grid", "capacity",
                                             "cell_capacity"))
def analyse(position, h, *, n_rows, cutoff, grid, capacity, cell_capacity):
    """Neighbour list -> pairs -> number density, interior audit (one compiled function)."""
    nl = neighbors.build(position, n_rows=n_rows, cutoff=cutoff, grid=grid, capacity=capacity,
                         cell_capacity=cell_capacity)
    pairs = pair_geometry(position[:n_rows], position, nl.idx, h)
    sigma = density.number_density(pairs)
    return nl, pairs, sigma, surface.interior(pairs, sigma)


def grid_around(position, cutoff):
    pos = np.asarray(position, np.float64)
    return neighbors.make_grid(tuple(pos.min(0) - cutoff), tuple(pos.max(0) + cutoff), cutoff)


def run_analysis(position, n_rows, kappa):
    h = kappa * DX
    cutoff = 2.0 * h + 0.5 * DX
    grid = grid_around(position, cutoff)
    capacity = neighbors.estimate_capacity(position, n_rows=n_rows, cutoff=cutoff)
    nl, pairs, sigma, interior = analyse(jnp.asarray(position), jnp.asarray(h), n_rows=n_rows,
                                         cutoff=cutoff, grid=grid, capacity=capacity,
                                         cell_capacity=64)
    assert not bool(nl.overflow) and not bool(nl.out_of_domain)
    sigma0 = kernels.lattice_number_density(h, DX, layers=int(2 * kappa) + 2)
    return pairs, sigma, sigma0, np.asarray(interior)


@functools.lru_cache(maxsize=None)
def block(kappa, jitter=0.0, seed=0, wall_height=0.35):
    """(pairs, sigma, sigma0, interior, column i, row j, n_moving) of the hydrostatic block."""
    scene = hydrostatic_scene(kappa, jitter, seed, wall_height)
    m = scene.static.n_moving
    assert m == N_SIDE * N_SIDE and scene.n_wall > 0
    pos = np.asarray(scene.particles.position, np.float64)
    pairs, sigma, sigma0, interior = run_analysis(pos, m, kappa)
    i = np.floor(pos[:m, 0] / DX).astype(int)  # lattice column / row (jitter << dx / 2)
    j = np.floor(pos[:m, 1] / DX).astype(int)
    assert i.min() == 0 and i.max() == N_SIDE - 1 and j.min() == 0 and j.max() == N_SIDE - 1
    return pairs, sigma, sigma0, interior, i, j, m


def flags(sigma, sigma0, beta=BETA):
    s = surface.indicator(sigma, sigma0, beta)
    assert s.dtype == sigma.dtype
    return np.asarray(s) > 0.5


TOP = N_SIDE - 1


# ---------------------------------------------------------------- flat lattice

@pytest.mark.parametrize("wall_height", [0.35, 0.30])  # side walls above / level with the top
@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_flat_block_only_top_row_flagged(kappa, wall_height):
    pairs, sigma, sigma0, interior, i, j, m = block(kappa, wall_height=wall_height)
    flagged = flags(sigma, sigma0)
    np.testing.assert_array_equal(flagged, j == TOP)
    # none next to a wall: bottom rows and side columns below the top row
    near_wall = ((i <= 2) | (i >= N_SIDE - 3) | (j <= 2)) & (j < TOP)
    assert not np.any(flagged[near_wall])
    ratio = np.asarray(sigma / sigma0)
    assert np.all(ratio[j < TOP] > BETA) and np.all(ratio[j == TOP] < BETA)
    if kappa == 1.2:  # top layer 0.785, second layer 0.997 (h = 1.2 dx)
        centre = (i >= 3) & (i <= N_SIDE - 4)
        np.testing.assert_allclose(ratio[centre & (j == TOP)], 0.785, atol=2e-3)
        np.testing.assert_allclose(ratio[centre & (j == TOP - 1)], 0.997, atol=1e-3)
        # deeper particles, next to walls included, sit at the rest density
        np.testing.assert_allclose(ratio[j <= TOP - 2], 1.0, atol=1e-5)


@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_soft_indicator_matches_hard_on_lattice(kappa):
    """The soft (sigmoid) indicator is ~1 on the top row and ~0 elsewhere on the lattice."""
    pairs, sigma, sigma0, interior, i, j, m = block(kappa)
    soft = np.asarray(surface.indicator(sigma, sigma0, BETA, mode="soft", width=0.01))
    assert np.all((soft >= 0.0) & (soft <= 1.0))
    assert np.all(soft[j == TOP] > 0.99) and np.all(soft[j < TOP] < 0.05)


def test_soft_width_is_the_configured_one():
    """``solver.soft_width`` reaches the step: a wider sigmoid is less sure of the top row
    and puts more weight on the row below (the lattice of ``block``)."""
    assert scenes.build(config.loads('[solver]\nfree_surface = "soft"\nsoft_width = 0.05\n'
                                     '[scene]\ndx = 0.016\ntank_width = 0.576')).static.soft_width == 0.05
    pairs, sigma, sigma0, interior, i, j, m = block(1.3)
    narrow, wide = (np.asarray(surface.indicator(sigma, sigma0, BETA, mode="soft", width=w))
                    for w in (0.01, 0.05))
    assert np.all(wide[j == TOP] < narrow[j == TOP]) and np.all(wide[j == TOP - 1] >
                                                                 narrow[j == TOP - 1])


@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_two_phase_block_no_interface_flags(kappa):
    """Sediment (c = 2.65) in the bottom half: the number density is phase-blind, so the
    interface is not flagged; rho*/rho0 per phase gives the same flags."""
    scene = hydrostatic_scene(kappa)
    m = scene.static.n_moving
    kind = np.asarray(scene.particles.kind).copy()
    pos = np.asarray(scene.particles.position, np.float64)
    kind[:m][pos[:m, 1] < 0.5 * N_SIDE * DX] = SEDIMENT
    particles = step.phase_properties(scene.particles.replace(kind=jnp.asarray(kind)),
                                      scene.params.replace(c=jnp.float32(2.65)),
                                      scene.fluid_mass, scene.fluid_rest_density)
    mass = np.asarray(particles.mass[:m], np.float64)
    assert np.isclose(mass.max() / mass.min(), 2.65, rtol=1e-6)
    pairs, sigma, sigma0, *_ = block(kappa)
    j = np.floor(pos[:m, 1] / DX).astype(int)
    rho = mass * np.asarray(sigma, np.float64)   # rho*_a = m_a sigma*_a
    rho0 = mass * float(sigma0)                  # rho0_a = m_a sigma0
    np.testing.assert_array_equal(rho < BETA * rho0, j == TOP)
    np.testing.assert_array_equal(flags(sigma, sigma0), j == TOP)


# ---------------------------------------------------------------- jittered lattice

@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_jittered_block_no_interior_flags(kappa, seed):
    pairs, sigma, sigma0, interior, i, j, m = block(kappa, jitter=0.02, seed=seed)
    flagged = flags(sigma, sigma0)
    assert np.all(flagged[j == TOP])            # the surface is still found
    assert not np.any(flagged[j < TOP])         # and nothing below it
    assert not np.any(flagged & interior)       # no false (interior) flags
    assert interior.sum() >= (N_SIDE - 1) * N_SIDE - N_SIDE  # the audit has something to audit


@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_beta_099_trips_on_jitter(kappa):
    """The jitter test discriminates: beta = 0.99 (Shao & Lo) flags interior particles."""
    pairs, sigma, sigma0, interior, i, j, m = block(kappa, jitter=0.02, seed=0)
    flagged = flags(sigma, sigma0, beta=0.99)
    assert np.sum(flagged & interior) >= 10


# ---------------------------------------------------------------- interior audit

@pytest.mark.parametrize("jitter", [0.0, 0.02])
@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_interior_classification(kappa, jitter):
    pairs, sigma, sigma0, interior, i, j, m = block(kappa, jitter=jitter)
    assert not np.any(interior[j == TOP])       # top row: never interior
    assert np.all(interior[j <= TOP - 3])       # 3+ rows deep: interior, next to walls too
    # the two measures behind it: div r ~ 2 deep inside and ~1.45 on the flat surface away
    # from the side walls (the top-row corners see the wall columns: div r ~ 1.7 there, so
    # it is the gradient sum |g| h >= 0.5 that keeps every top-row particle non-interior)
    div_r = np.asarray(surface.position_divergence(pairs, sigma))
    g = np.asarray(surface.kernel_gradient_sum(pairs, sigma))
    g_h = np.hypot(g[:, 0], g[:, 1]) * kappa * DX
    deep = j <= TOP - 3
    np.testing.assert_allclose(div_r[deep], 2.0, atol=0.1 if jitter else 0.03)
    assert np.all(g_h[deep] < surface.INTERIOR_GRADIENT)
    centre_top = (j == TOP) & (i >= 3) & (i <= N_SIDE - 4)
    assert np.all(div_r[centre_top] < surface.INTERIOR_DIVERGENCE)
    assert np.all(g_h[centre_top] >= 0.53)  # surface.interior docstring: >= 0.53
    assert np.all(g_h[j == TOP] >= 0.45)     # corners against the side walls: ~0.47
    assert np.all(g[j == TOP, 1] < 0.0)  # points into the fluid (down) on the top row


# ---------------------------------------------------------------- unanchored clusters

UNANCHORED = jax.jit(surface.unanchored)


def block_with_cluster(kappa, cluster):
    """Positions: 900 block particles, then the extra moving particles, then the walls."""
    scene = hydrostatic_scene(kappa)
    m = scene.static.n_moving
    pos = np.asarray(scene.particles.position, np.float64)
    all_pos = np.concatenate([pos[:m], cluster, pos[m:]])
    n_rows = m + len(cluster)
    pairs, sigma, sigma0, _ = run_analysis(all_pos, n_rows, kappa)
    return pairs, sigma, sigma0, m, n_rows


#: three particles 0.7 dx apart, ~7 dx above the block and 5 dx from the side walls' tops
CLUSTER = np.array([[0.150, 0.370], [0.157, 0.370], [0.1535, 0.376]])


@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_isolated_cluster_is_unanchored(kappa):
    pairs, sigma, sigma0, m, n_rows = block_with_cluster(kappa, CLUSTER)
    moving = np.asarray(pairs.moving)
    b = np.asarray(pairs.b)
    cluster = np.arange(m, n_rows)
    # the cluster is connected to itself only
    for a in cluster:
        assert set(b[a][moving[a]]) == set(cluster) - {a}
    assert not np.any(np.isin(b[:m][moving[:m]], cluster))
    assert not np.any(np.asarray(pairs.wall)[cluster])
    # Dirichlet nodes: the block's flagged top row, none in the cluster
    dirichlet = flags(sigma, sigma0)
    dirichlet[cluster] = False
    assert dirichlet[:m].sum() == N_SIDE
    loose = np.asarray(UNANCHORED(pairs, jnp.asarray(dirichlet)))
    assert loose.dtype == bool and loose.shape == (n_rows,)
    np.testing.assert_array_equal(loose, np.arange(n_rows) >= m)

    # one Dirichlet node anchors its whole cluster
    anchored_one = dirichlet.copy()
    anchored_one[cluster[1]] = True
    assert not np.any(np.asarray(UNANCHORED(pairs, jnp.asarray(anchored_one))))
    # without any Dirichlet node everything is loose: walls are pure Neumann, no anchor
    assert np.all(np.asarray(UNANCHORED(pairs, jnp.zeros(n_rows, bool))))


def test_unanchored_propagates_along_a_long_chain():
    """The anchor spreads to a fixed point: a 120-particle chain flagged at one end only
    (about 60 propagation sweeps) is anchored, its twin chain with no flag is not."""
    kappa, n = 1.3, 120
    x = np.arange(n) * DX
    chain_a = np.stack([x, np.zeros(n)], axis=1)
    chain_b = np.stack([x, np.full(n, 10 * DX)], axis=1)
    pos = np.concatenate([chain_a, chain_b])
    pairs, sigma, sigma0, _ = run_analysis(pos, 2 * n, kappa)
    dirichlet = np.zeros(2 * n, bool)
    dirichlet[n - 1] = True  # the far end of chain a
    loose = np.asarray(UNANCHORED(pairs, jnp.asarray(dirichlet)))
    np.testing.assert_array_equal(loose, np.arange(2 * n) >= n)


# ---------------------------------------------------------------- the schemes' detectors

DETECTORS = {"seed": surface.density_threshold, "jsph": surface.open_support}


def free_block(nx, stretch):
    """A free nx x nx lattice block (no walls) with spacing ``stretch * DX``."""
    i, jj = np.meshgrid(np.arange(nx), np.arange(nx), indexing="ij")
    pos = np.stack([i.ravel(), jj.ravel()], axis=1) * stretch * DX
    return pos, np.minimum(np.minimum(i, nx - 1 - i), np.minimum(jj, nx - 1 - jj)).ravel()


@pytest.mark.parametrize("kappa", [1.2, 1.3])
def test_stretched_interior_is_flagged_by_the_density_threshold_only(kappa):
    """A block stretched uniformly by 4 % (sigma/sigma0 ~ 0.92 < beta everywhere, as in the
    stretching front of a dam break): eq. 8 alone (scheme "seed") puts P = 0 holes inside
    the water; scheme "jsph" flags only the particles whose support is geometrically open
    (the outer ring), and the rows whose support the surface cuts stop within 2h of it."""
    pos, depth = free_block(20, 1.04)
    pairs, sigma, sigma0, _ = run_analysis(pos, len(pos), kappa)
    assert np.all(np.asarray(sigma / sigma0)[depth >= 3] < BETA)
    marks = {name: detect(pairs, sigma, sigma0, BETA, mode="hard", width=0.01)
             for name, detect in DETECTORS.items()}
    seed, jsph = ({k: np.asarray(v) for k, v in m._asdict().items()} for m in
                  (marks["seed"], marks["jsph"]))
    assert np.all(seed["free_surface"][depth >= 3])            # holes inside the water
    np.testing.assert_array_equal(jsph["free_surface"], depth == 0)
    assert not np.any(jsph["dirichlet"] > 0.5)  # the surface's condition is its ghost points
    ghost = np.asarray(surface.physical_surface(pairs, sigma, marks["jsph"], DX).ghost)
    np.testing.assert_array_equal(ghost > 0.5, jsph["cut_support"])
    np.testing.assert_array_equal(jsph["below_threshold"], seed["free_surface"])
    assert not np.any(jsph["cluster"])
    support = 2 * kappa / 1.04  # kernel support in lattice spacings
    assert np.all(jsph["cut_support"][depth < support - 1e-9])
    assert not np.any(jsph["cut_support"][depth > support + 1e-9])
    assert np.all(seed["cut_support"])


@pytest.mark.parametrize("scheme", sorted(DETECTORS))
def test_flat_block_detectors_flag_the_top_row(scheme):
    """On the lattice at rest both detectors flag the same top row, and its support (two rows
    below at h = 1.3 dx) is cut. Scheme "seed" puts P = 0 on it; scheme "jsph" sees the
    physical surface dx/2 above it, from the top row and from the two rows below, at
    0.5, 1.5 and 2.5 dx along the vertical."""
    pairs, sigma, sigma0, interior, i, j, m = block(1.3)
    marks = DETECTORS[scheme](pairs, sigma, sigma0, BETA, mode="hard", width=0.01)
    np.testing.assert_array_equal(np.asarray(marks.free_surface), j == TOP)
    p_zero = (j == TOP) if scheme == "seed" else np.zeros_like(j, bool)
    np.testing.assert_array_equal(np.asarray(marks.dirichlet), p_zero.astype(float))
    np.testing.assert_array_equal(np.asarray(marks.cut_support), j >= TOP - 2)
    if scheme == "jsph":  # where its surface is, seen from each row
        marks = surface.physical_surface(pairs, sigma, marks, DX)
        np.testing.assert_array_equal(np.asarray(marks.ghost), (j >= TOP - 2).astype(float))
        cut = (j >= TOP - 2) & (i >= 3) & (i <= i.max() - 3)  # 2h off the walls above it
        np.testing.assert_allclose(np.asarray(marks.distance)[cut] / DX,
                                   0.5 + (TOP - j[cut]), atol=1e-4)
        np.testing.assert_allclose(np.asarray(marks.normal)[cut], [[0.0, 1.0]] * cut.sum(),
                                   atol=1e-3)
    np.testing.assert_array_equal(np.asarray(marks.interior), interior)
