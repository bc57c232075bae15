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


@pytest.mark.parametrize("leaf, eps, overrides", [("gravity", 1e-3, ()), ("kappa", 1e-5, ()),
                                                  ("c", 1e-4, SEDIMENT_LAYER)])
def test_gradient_of_rollout_matches_central_differences(x64, leaf, eps, overrides):
    scene = _scene("float64", *overrides, cg_tol=1e-11)
    loss = _mean_fluid_x(scene, 20)
    params = scene.params
    (value, faults), grads = jax.value_and_grad(loss, has_aux=True)(params)
    assert int(jnp.max(faults)) == 0
    grad = float(getattr(grads, leaf))
    p0 = float(getattr(params, leaf))
    plus = float(loss(params.replace(**{leaf: jnp.asarray(p0 + eps)}))[0])
    minus = float(loss(params.replace(**{leaf: jnp.asarray(p0 - eps)}))[0])
    fd = (plus - minus) / (2 * eps)
    assert np.isfinite(grad) and grad != 0.0
    assert abs(grad - fd) <= 1e-4 * abs(fd), (grad, fd)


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
