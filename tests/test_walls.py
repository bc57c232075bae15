"""Symmetry-image side walls (scheme ``"jsph"``, :class:`jsph.physics.walls.MirrorWalls`): the images, the interpolant
of the fluid state at them, the PPE with known wall values, and the tank-at-rest symmetry.

The method (docs/method.md, "Walls"): a vertical wall is a symmetry plane of
the pressure (``dP/dn = rho (g.n - Du_n/Dt) = 0`` at a fixed vertical wall), so a side-wall
particle carries the fluid state at its mirror image.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsph import neighbors
from jsph.physics import walls

DX = 0.01
TANK = (0.0, 0.1, 0.0, float("inf"))


def _lattice(nx, ny, x0, y0, dx=DX):
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return np.stack([x0 + (i.ravel() + 0.5) * dx, y0 + (j.ravel() + 0.5) * dx], axis=1)


def _tank(depth_rows=6, wall_rows=9, layers=3):
    """Water 10 x depth_rows on a lattice in a tank 0.1 m wide; walls of 3 layers up to
    wall_rows (above the water) on both sides and under the bed."""
    fluid = _lattice(10, depth_rows, 0.0, 0.0)
    left = _lattice(layers, wall_rows, -layers * DX, 0.0)
    right = _lattice(layers, wall_rows, 0.1, 0.0)
    bed = _lattice(10 + 2 * layers, layers, -layers * DX, -layers * DX)
    return fluid, np.concatenate([left, right, bed])


def _image_idx(images, fluid):
    """[Nw, K] indices of the fluid within 1.25 dx of each image (pad: len(fluid))."""
    sets = [np.nonzero(np.linalg.norm(fluid - p, axis=1) < 1.25 * DX)[0] for p in images]
    k = max(1, max(len(s) for s in sets))
    idx = np.full((len(images), k), len(fluid), np.int32)
    for w, s in enumerate(sets):
        idx[w, :len(s)] = s
    return idx


def test_side_wall_images_mirror_only_the_side_walls():
    _, wall = _tank()
    image, side = walls.side_wall_images(jnp.asarray(wall), TANK)
    image, side, wall = np.asarray(image), np.asarray(side), np.asarray(wall)
    left = (wall[:, 0] < 0) & (wall[:, 1] > 0)
    right = (wall[:, 0] > 0.1) & (wall[:, 1] > 0)
    np.testing.assert_array_equal(side, left | right)
    np.testing.assert_allclose(image[left, 0], -wall[left, 0], rtol=1e-6)
    np.testing.assert_allclose(image[right, 0], 0.2 - wall[right, 0], rtol=1e-6)
    np.testing.assert_allclose(image[:, 1], wall[:, 1], rtol=1e-6)
    np.testing.assert_allclose(image[~side], wall[~side], rtol=1e-6)  # bed: own position, unused


def test_image_values_are_the_mirrored_fluid_state_and_air_above_the_surface():
    """On the lattice the interpolant returns exactly the state of the fluid particle at the
    image; wall particles above the water mirror air (not found)."""
    fluid, wall = _tank(depth_rows=6, wall_rows=9)
    image, side = walls.side_wall_images(jnp.asarray(wall), TANK)
    rng = np.random.default_rng(0)
    fields = rng.uniform(1.0, 2.0, (len(fluid), 3))
    idx = jnp.asarray(_image_idx(np.asarray(image), fluid))
    weights, found = walls.image_weights(image, side, jnp.asarray(fluid), idx, DX)
    value = walls.image_values(weights, found, jnp.asarray(fields), idx)
    value, found, image = np.asarray(value), np.asarray(found), np.asarray(image)
    wet = np.asarray(side) & (np.asarray(wall)[:, 1] < 0.06)
    np.testing.assert_array_equal(found, wet)
    for w in np.nonzero(wet)[0]:
        f = np.argmin(np.linalg.norm(fluid - image[w], axis=1))
        np.testing.assert_allclose(value[w], fields[f], rtol=1e-6)
    np.testing.assert_array_equal(value[~found], 0.0)


def test_image_values_reproduce_a_constant_on_a_disordered_block():
    """Shepard interpolant: a constant field is reproduced exactly wherever fluid is found,
    and a field is bounded by its neighbours' values (no overshoot)."""
    fluid, wall = _tank(depth_rows=6)
    fluid = fluid + np.random.default_rng(1).uniform(-0.2, 0.2, fluid.shape) * DX
    image, side = walls.side_wall_images(jnp.asarray(wall), TANK)
    idx = _image_idx(np.asarray(image), fluid)
    y = fluid[:, 1:2]
    fields = np.concatenate([np.full_like(y, 7.5), y], axis=1)
    weights, found = walls.image_weights(image, side, jnp.asarray(fluid), jnp.asarray(idx), DX)
    value = walls.image_values(weights, found, jnp.asarray(fields), jnp.asarray(idx))
    value, found = np.asarray(value), np.asarray(found)
    assert found.sum() >= 30
    np.testing.assert_allclose(value[found, 0], 7.5, rtol=1e-6)
    for w in np.nonzero(found)[0]:
        near = idx[w][idx[w] < len(fluid)]
        near = near[np.linalg.norm(fluid[near] - np.asarray(image)[w], axis=1)
                    < walls.IMAGE_SUPPORT * DX]
        assert y[near].min() * (1 - 1e-6) <= value[w, 1] <= y[near].max() * (1 + 1e-6)


def test_image_search_through_the_cell_list_matches_brute_force():
    """The step's image search (cell list over images + fluid, rows = images) finds the
    same fluid within the cutoff as brute force."""
    fluid, wall = _tank(depth_rows=6)
    fluid = fluid + np.random.default_rng(2).uniform(-0.3, 0.3, fluid.shape) * DX
    image, _ = walls.side_wall_images(jnp.asarray(wall), TANK)
    image = np.asarray(image)
    both = jnp.asarray(np.concatenate([image, fluid]))
    grid = neighbors.make_grid((-0.05, -0.05), (0.15, 0.15), 1.25 * DX)
    nl = neighbors.build(both, n_rows=len(image), cutoff=1.25 * DX, grid=grid, capacity=12,
                         cell_capacity=16)
    assert not bool(nl.overflow)
    idx = np.asarray(nl.idx)
    for w in range(len(image)):
        got = sorted(int(i) - len(image) for i in idx[w] if len(image) <= i < len(both))
        want = sorted(np.nonzero(np.linalg.norm(fluid - image[w], axis=1) < 1.25 * DX)[0])
        assert got == want, w


def _image_part(m, side_pair, w_wall, wall_index, image_idx, s_w):
    """Dense image coupling ``1/2 sum_(a,w) w_aw (e_a - s_w)(e_a - s_w)^T`` (float64)."""
    part = np.zeros((m, m))
    air = s_w.sum(1) == 0.0
    for a, k in zip(*np.nonzero(side_pair)):
        w = wall_index[a, k]
        vec = np.zeros(m)
        vec[a] += 1.0
        for slot, f in enumerate(image_idx[w]):
            if f < m:
                vec[f] -= s_w[w, slot]
        part += 0.5 * w_wall[a, k] * (2.0 if air[w] else 1.0) * np.outer(vec, vec)
    return part


@pytest.mark.parametrize("jitter", [0.0, 0.15])
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_ppe_with_image_side_walls_is_spd_and_matches_the_dense_solve(dtype, jitter):
    """The implicit image coupling is the gradient of ``1/4 sum w_aw (P_a - P_w)^2`` with
    ``P_w = sum_f s_wf P_f``: the assembled operator is symmetric positive definite and CG
    matches numpy's solve of it; on the lattice each wet row of the image part reads exactly
    ``sum_w w_aw (P_a - P_image(w))`` (the wall is a symmetry plane)."""
    from jsph import pairs as pairs_mod
    from jsph.physics import density, ppe

    with jax.enable_x64(dtype == "float64"):
        dt = jnp.dtype(dtype)
        fluid, wall = _tank(depth_rows=8)
        rng = np.random.default_rng(3)
        fluid = fluid + rng.uniform(-jitter, jitter, fluid.shape) * DX
        pos = np.concatenate([fluid, wall])
        m, h = len(fluid), 1.3 * DX
        sets = neighbors.brute_force(pos, n_rows=m, cutoff=2 * h)
        idx = np.full((m, max(len(x) for x in sets)), len(pos), np.int32)
        for a, x in enumerate(sets):
            idx[a, :len(x)] = x
        pr = pairs_mod.pair_geometry(jnp.asarray(fluid, dt), jnp.asarray(pos, dt),
                                     jnp.asarray(idx), jnp.asarray(h, dt))
        mass = jnp.full((m,), 1000.0 * DX * DX, dt)
        rho = mass * density.number_density(pr)
        image, side = walls.side_wall_images(jnp.asarray(wall, dt), TANK)
        image_idx = jnp.asarray(_image_idx(np.asarray(image), fluid))
        weights, found = walls.image_weights(image, side, jnp.asarray(fluid, dt), image_idx, DX)
        wall_index = jnp.clip(jnp.asarray(idx) - m, 0, len(wall) - 1)
        side_pair = np.asarray(pr.wall) & np.asarray(side)[np.asarray(wall_index)]
        coupling, overflow = walls.image_coupling(
            jnp.asarray(side_pair), wall_index, image_idx, weights,
            side_capacity=int(np.sum(side_pair)) + 40)
        assert not bool(overflow)
        # the edge list is exact at its capacity and flags one pair more (never drops)
        most = int(np.sum(side_pair))
        assert not bool(walls.image_coupling(jnp.asarray(side_pair), wall_index, image_idx,
                                             weights, side_capacity=most)[1])
        assert bool(walls.image_coupling(jnp.asarray(side_pair), wall_index, image_idx,
                                         weights, side_capacity=most - 1)[1])
        # the wall's volume and density are the image's (as in the step), so w_aw = w_jw'
        sigma = rho / mass
        state = walls.image_values(weights, found, jnp.stack([sigma, rho], -1), image_idx)
        known = jnp.asarray(side_pair) & found[wall_index]
        wall_volume = jnp.where(known, 1.0 / state[wall_index, 0], (1.0 / sigma)[:, None])
        wall_rho = jnp.where(known, state[wall_index, 1], rho[:, None])
        jump = np.where(np.asarray(pr.wall) & ~side_pair, rng.normal(0.0, 20.0, idx.shape), 0.0)
        source = rng.normal(0.0, 50.0, m)
        dirichlet = (fluid[:, 1] > 0.07).astype(float)
        tol = 1e-6 if dtype == "float32" else 1e-11
        p, info = ppe.solve(pr, density=rho, mass=mass, source=jnp.asarray(source, dt),
                            wall_jump=jnp.asarray(jump, dt), dirichlet=jnp.asarray(dirichlet, dt),
                            pressure_guess=jnp.zeros(m, dt), tol=tol, maxiter=3000, image=coupling,
                            wall_volume=wall_volume, wall_density=wall_rho)
        assert int(info.iterations) < 3000

        w_moving, w_wall = (np.asarray(x, np.float64)
                            for x in ppe.pair_weights(pr, rho, mass, wall_volume, wall_rho))
        s_w, ii, wi = np.asarray(weights, np.float64), np.asarray(image_idx), np.asarray(wall_index)
        a_mat = np.zeros((m, m))
        rows, slots = np.nonzero(idx < m)
        np.add.at(a_mat, (rows, idx[rows, slots]), -w_moving[rows, slots])
        a_mat[np.arange(m), np.arange(m)] += w_moving.sum(1)
        image_part = _image_part(m, side_pair, w_wall, wi, ii, s_w)
        a_mat += image_part
        np.testing.assert_allclose(a_mat, a_mat.T, atol=1e-12 * np.abs(a_mat).max())
        keep = 1.0 - dirichlet
        mat = keep[:, None] * a_mat * keep[None, :] + np.diag(dirichlet)
        assert np.linalg.eigvalsh(mat).min() > 0  # SPD
        b = -np.asarray(mass / rho, np.float64) * source + (np.where(~side_pair, w_wall, 0) * jump).sum(1)
        p_ref = keep * np.linalg.solve(mat, keep * b)
        atol = (2e-3 if dtype == "float32" else 1e-7) * np.abs(p_ref).max()
        np.testing.assert_allclose(np.asarray(p, np.float64), p_ref, rtol=0, atol=atol)

        if jitter == 0.0:  # lattice: the symmetric form is exactly the image condition
            q = rng.normal(size=m)
            direct = np.zeros(m)
            for a, k in zip(*np.nonzero(side_pair)):
                w = wi[a, k]
                p_image = sum(s_w[w, j] * q[f] for j, f in enumerate(ii[w]) if f < m)
                direct[a] += w_wall[a, k] * (q[a] - p_image)
            wet_rows = ~np.array([any(s_w[wi[a, k]].sum() == 0 for k in np.nonzero(side_pair[a])[0])
                                  for a in range(m)])
            np.testing.assert_allclose((image_part @ q)[wet_rows], direct[wet_rows],
                                       rtol=1e-5, atol=1e-6 * np.abs(direct).max())


def _lone_particle_pairs(position, wall):
    """Pairs of one moving particle at ``position`` with every wall particle (brute force)."""
    from jsph.pairs import pair_geometry
    idx = jnp.arange(1, 1 + len(wall), dtype=jnp.int32)[None, :]
    all_positions = jnp.concatenate([jnp.asarray([position]), jnp.asarray(wall)])
    return pair_geometry(jnp.asarray([position]), all_positions, idx, 1.3 * DX)


@pytest.mark.parametrize("where, velocity", [
    ("side", (0.0, -1.0)),   # sliding down the left wall, off the wall lattice's rows
    ("bed", (1.0, 0.0)),     # running along the bed, off its columns
])
def test_divergence_is_free_slip_at_the_walls(where, velocity):
    """A particle moving along a wall reads no divergence from it (the wall is free-slip in
    the continuity equation); the whole relative velocity would give one that changes sign
    with the particle's place on the wall lattice (the Buchner noise, docs/method.md,
    "Walls"). Moving towards the wall, the normal part is kept whole."""
    from jsph.physics import ppe
    _, wall = _tank(depth_rows=6, wall_rows=12)
    wall = np.asarray(wall, np.float64)
    position = (0.4 * DX, 0.05 + 0.3 * DX) if where == "side" else (0.05 + 0.3 * DX, 0.4 * DX)
    pairs = _lone_particle_pairs(position, wall)
    side = ~walls.is_horizontal(jnp.asarray(wall), TANK)[None, :]
    normal = walls.wall_normal(side, jnp.float64)
    sigma = jnp.asarray([1.0 / DX**2])
    still = jnp.zeros((2,))

    def div(u, n):
        return float(ppe.velocity_divergence(pairs, jnp.asarray([u], jnp.float64), sigma,
                                             still, n)[0])

    along = div(velocity, normal)
    whole = div(velocity, None)
    assert along == 0.0
    # the lattice term that the free-slip form drops: of the order of |u| / dx * 1e-2
    assert abs(whole) > 1e-3 / DX
    towards = (-1.0, 0.0) if where == "side" else (0.0, -1.0)
    assert div(towards, normal) == pytest.approx(div(towards, None), rel=1e-6)
    assert div(towards, normal) < -0.1 / DX  # approaching a wall is a compression
