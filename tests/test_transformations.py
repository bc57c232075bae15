"""Gradients (float64, vs central finite differences) and vmap over Params."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jsph
from jsph.state import FLUID


def _scene(dtype, *overrides, **solver):
    extra = "".join(f"{k} = {v}\n" for k, v in solver.items())
    return jsph.build_scene(jsph.loads_config(f'[solver]\ndtype = "{dtype}"\n{extra}',
                                              list(overrides)))


def _mean_fluid_x(scene, n_steps):
    fluid = np.asarray(scene.particles.kind) == FLUID

    @jax.jit
    def loss(params):
        final, _, faults = jsph.unroll(scene.static, scene.particles, params, n_steps)
        return jnp.mean(final.position[fluid, 0]), faults
    return loss


#: c only acts through sediment particles: its case has a c = 2.65 sediment layer at the bed.
#: (Not c = 1: there sediment and water have equal masses, so scheme "jsph" sees no phase
#: interface and takes the difference-form gradient on those rows, while at any c != 1 it
#: takes the symmetric form -- the rollout is not differentiable at c = 1 exactly.)
SEDIMENT_LAYER = ("sediment.bottom_layer=0.08", "physics.c=2.65")


#: the central-difference step of each leaf checked (absolute)
GRADIENT_EPS = {"gravity": 1e-3, "kappa": 1e-5, "c": 1e-4}


def test_gradient_of_rollout_matches_central_differences(x64):
    """One jax.grad of a 20-step rollout of the default dam break (with the sediment layer,
    so c acts) against central differences in gravity, kappa and c: within 1e-4."""
    scene = _scene("float64", *SEDIMENT_LAYER, cg_tol=1e-11)
    loss = _mean_fluid_x(scene, 20)
    params = scene.params
    (value, faults), grads = jax.value_and_grad(loss, has_aux=True)(params)
    assert int(jnp.max(faults)) == 0
    for leaf, eps in GRADIENT_EPS.items():
        grad = float(getattr(grads, leaf))
        p0 = float(getattr(params, leaf))
        plus = float(loss(params.replace(**{leaf: jnp.asarray(p0 + eps)}))[0])
        minus = float(loss(params.replace(**{leaf: jnp.asarray(p0 - eps)}))[0])
        fd = (plus - minus) / (2 * eps)
        assert np.isfinite(grad) and grad != 0.0, leaf
        assert abs(grad - fd) <= 1e-4 * abs(fd), (leaf, grad, fd)


def test_vmap_over_params_matches_single_runs():
    scene = _scene("float32")
    fluid = np.asarray(scene.particles.kind) == FLUID

    def run(params):
        final, records, faults = jsph.unroll(scene.static, scene.particles, params, 20,
                                              checkpoint=False)
        return final.position[fluid], records["cg_iterations"], faults

    gravities = jnp.asarray([9.81, 4.0], jnp.float32)
    batched = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), scene.params)
    batched = batched.replace(gravity=gravities)
    pos_b, it_b, faults_b = jax.jit(jax.vmap(run))(batched)
    assert int(jnp.max(faults_b)) == 0
    for k, g in enumerate(gravities):
        pos, it, _ = jax.jit(run)(scene.params.replace(gravity=g))
        np.testing.assert_allclose(np.asarray(pos_b[k]), np.asarray(pos), rtol=0, atol=1e-6)
    # the two members really differ (the vmapped axis is not ignored)
    assert float(jnp.max(jnp.abs(pos_b[0] - pos_b[1]))) > 1e-4


# ---------------------------------------------------------------- jit + vmap of the PPE operator
# jax 0.10.2 on CPU miscompiles jit(vmap(f)) when f adds two row reductions of different widths
# that both broadcast the batched input, f(p) = sum(A (p_a - p_b), 1) + sum(B p_a, 1): the
# batched result differs from the eager one by the size of the entries. The PPE matvec with
# image side walls had exactly that shape (sum_b w_ab (P_a - P_b) over K neighbours plus the
# side-wall rows over their own pair list). It is now written in row-sum form,
# ``rowsum(w) P_a - sum_b w_ab P_b``, with the side walls on one edge list: no broadcast of
# the batched input inside a reduction, and the operator applied to a batch of vectors under
# jit is right (the test after the reproduction).


@pytest.mark.xfail(strict=True, reason=(
    "XLA CPU (jax 0.10.2): jit(vmap(.)) of sum(A*(p[:,None]-p[idx]),1) + sum(B*p[:,None],1) "
    "is wrong (relative error of order 1); eager vmap and per-column jit agree. Remove the "
    "xfail when JAX fixes it."))
def test_jax_jit_vmap_of_two_broadcast_row_sums():
    rng = np.random.default_rng(0)
    m, k1, k2 = 64, 16, 16
    A = jnp.asarray(rng.random((m, k1)), jnp.float32)
    B = jnp.asarray(rng.random((m, k2)), jnp.float32)
    idx = jnp.asarray(rng.integers(0, m, (m, k1)), jnp.int32)

    def f(p):
        return jnp.sum(A * (p[:, None] - p[idx]), axis=1) + jnp.sum(B * p[:, None], axis=1)

    eye = jnp.eye(m, dtype=jnp.float32)
    eager = np.asarray(jax.vmap(f)(eye))
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(f))(eye)), eager,
                               rtol=1e-5, atol=1e-5 * np.abs(eager).max())


def _ppe_operator_at_start(scene):
    """The PPE matvec of the dam break's first step (image side walls), and M."""
    from jsph import neighbors, schemes, step
    from jsph.physics import ppe
    st, params = scene.static, scene.params
    p = step.phase_properties(scene.particles, params, st.fluid_mass, st.fluid_rest_density)
    grid = neighbors.make_grid(st.domain_lo, st.domain_hi, st.cutoff)
    nbrs = neighbors.build(p.position, n_rows=st.n_moving, cutoff=st.cutoff, grid=grid,
                           capacity=st.capacity, cell_capacity=st.cell_capacity)
    scheme = schemes.get(st.scheme)
    walls = scheme.walls(st)
    predicted = step.predict(p, nbrs, params, st, step.time_step(p, params, st))
    state = step.predicted_state(predicted, p, nbrs, params, st, scheme, walls)
    matvec, _, _, overflow = ppe.operator(
        state.pairs, density=state.density, mass=predicted.mass,
        dirichlet=state.surface.dirichlet, image=state.walls.image,
        wall_volume=state.walls.wall_volume, wall_density=state.walls.wall_density,
        support_capacity=st.support_capacity)
    assert not overflow
    return matvec, st.n_moving


def test_ppe_operator_on_a_batch_of_vectors_under_jit():
    """``jit(vmap(matvec))`` over the unit vectors assembles the same matrix as ``matvec``
    applied column by column under ``jit`` (float32 round-off)."""
    matvec, m = _ppe_operator_at_start(_scene("float32", "solver.neighbor_capacity=64"))
    eye = jnp.eye(m, dtype=jnp.float32)
    column = jax.jit(matvec)
    by_columns = np.stack([np.asarray(column(eye[i])) for i in range(m)])
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(matvec))(eye)), by_columns,
                               rtol=1e-5, atol=1e-5 * np.abs(by_columns).max())
