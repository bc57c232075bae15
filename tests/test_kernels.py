"""Unit tests of the 2D cubic-spline kernel (jsph.kernels).

Every property is checked in float32 and float64 (the ``dtype`` fixture switches
``jax_enable_x64`` on or off for the duration of one test only) with per-dtype tolerances.
Reference values are computed independently in numpy float64.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jsph import kernels


#: relative tolerance of a value computed in the given dtype against a float64 reference
RTOL = {"float32": 2e-6, "float64": 1e-13}



# ---------------------------------------------------------------- numpy float64 reference

def ref_w(r, h):
    """Independent numpy float64 cubic spline (Monaghan 1992), 2D normalisation."""
    q = np.asarray(r, np.float64) / h
    f = np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3,
                 np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return 10.0 / (7.0 * math.pi * h * h) * f


def ref_lattice_sum(h, dx, layers=8):
    """``sum_b W(r_ab)`` over a square lattice of spacing dx (self term included), 1/m^2."""
    i = np.arange(-layers, layers + 1, dtype=np.float64)
    gx, gy = np.meshgrid(i, i)
    return ref_w(np.hypot(gx, gy) * dx, h).sum()


# jitted entry points: one compilation per (shape, dtype) instead of one per eager op
W = jax.jit(kernels.w)
DW = jax.jit(kernels.dw_dr)
GRADW = jax.jit(kernels.grad_w)
LATTICE = jax.jit(kernels.lattice_number_density, static_argnames="layers")
#: jax.grad of r_a -> W(|r_a - r_b|) through safe_norm, batched over r_ab
AUTO_GRAD = jax.jit(jax.vmap(jax.grad(lambda v, h: kernels.w(kernels.safe_norm(v), h)),
                             in_axes=(0, None)))


def as_array(x, dtype):
    return jnp.asarray(np.asarray(x, np.float64), dtype)


# ---------------------------------------------------------------- normalisation

@pytest.mark.parametrize("dx", [1.0, 0.008])
@pytest.mark.parametrize("kappa, expected, tol", [
    (1.2, 0.99976, 1e-4),   # lattice sum 0.99976 at h = 1.2 dx
    (1.3, 1.0, 2e-4),       # closer to 1 for the default kappa (0.99995)
])
def test_square_lattice_normalisation(dtype, dx, kappa, expected, tol):
    """``sum_b W(r_ab, h) dx^2`` on a square lattice (self term included) ~ 1."""
    h = kappa * dx
    i = np.arange(-6, 7)
    gx, gy = np.meshgrid(i, i)
    r = as_array(np.hypot(gx, gy) * dx, dtype)
    total = W(r, jnp.asarray(h, dtype)).sum() * jnp.asarray(dx * dx, dtype)
    assert total.dtype == dtype
    assert abs(float(total) - expected) < tol
    # and the same number from the independent float64 reference, to dtype precision
    np.testing.assert_allclose(float(total), ref_lattice_sum(h, dx) * dx * dx,
                               rtol=10 * RTOL[dtype.name])


def test_continuous_normalisation():
    """``2 pi int_0^2h W(r) r dr = 1`` (the analytic normalisation 10 / (7 pi h^2))."""
    with jax.enable_x64(True):
        h = 0.37
        # Gauss-Legendre on each polynomial piece [0, h] and [h, 2h] is exact (degree <= 4)
        x, wq = np.polynomial.legendre.leggauss(8)
        total = 0.0
        for a, b in ((0.0, h), (h, 2.0 * h)):
            r = 0.5 * (b - a) * x + 0.5 * (b + a)
            total += 0.5 * (b - a) * np.sum(
                wq * 2.0 * math.pi * r * np.asarray(W(jnp.asarray(r), h)))
        assert abs(total - 1.0) < 1e-13
        np.testing.assert_allclose(float(kernels.normalisation(h)), 10.0 / (7.0 * math.pi * h * h),
                                   rtol=1e-15)


# ---------------------------------------------------------------- values, support, continuity

def test_values_match_reference(dtype):
    h = 0.013
    r = np.linspace(0.0, 2.5 * h, 101)
    got = W(as_array(r, dtype), jnp.asarray(h, dtype))
    assert got.dtype == dtype
    ref = ref_w(r, h)
    np.testing.assert_allclose(np.asarray(got, np.float64), ref, rtol=RTOL[dtype.name] * 5,
                               atol=RTOL[dtype.name] * 5 * ref.max())
    assert np.all(np.asarray(got) >= 0.0)
    assert np.all(np.diff(np.asarray(got, np.float64)) <= 0.0)  # non-increasing in r
    assert np.all(np.asarray(DW(as_array(r, dtype), h)) <= 0.0)


@pytest.mark.parametrize("h", [1.0, 1.2, 0.0104])
def test_compact_support(dtype, h):
    """W, dW/dr and grad W are exactly zero for r >= 2h; non-zero just inside."""
    hh = jnp.asarray(h, dtype)
    two_h = 2.0 * hh  # exact (multiplication by 2)
    outside = jnp.stack([two_h, jnp.nextafter(two_h, jnp.asarray(np.inf, dtype)),
                         two_h * 1.001, two_h * 1.5, two_h * 3.0, two_h * 1e3])
    assert np.all(np.asarray(W(outside, hh)) == 0.0)
    assert np.all(np.asarray(DW(outside, hh)) == 0.0)
    # vectors of norm >= 2h: axis-aligned (norm exactly 2h) and oblique, clearly outside
    theta = np.linspace(0.0, 2.0 * math.pi, 13)
    unit = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    vecs = jnp.concatenate([
        jnp.asarray([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], dtype) * two_h,
        as_array(unit, dtype) * two_h * 1.001,
        as_array(unit, dtype) * two_h * 7.0])
    assert np.all(np.asarray(GRADW(vecs, hh)) == 0.0)
    inside = jnp.stack([two_h * 0.999, two_h * 0.75, hh * 0.5])
    assert np.all(np.asarray(W(inside, hh)) > 0.0)
    assert np.all(np.asarray(DW(inside, hh)) < 0.0)


@pytest.mark.parametrize("h", [1.0, 0.0104])
def test_continuity_at_q1_and_q2(dtype, h):
    """W, dW/dr and d2W/dr2 are continuous at q = 1; W and dW/dr vanish at q = 2."""
    hh = jnp.asarray(h, dtype)
    sigma = 10.0 / (7.0 * math.pi * h * h)
    rtol = {"float32": 1e-5, "float64": 1e-12}[dtype.name]
    below = jnp.nextafter(hh, jnp.asarray(0.0, dtype))
    above = jnp.nextafter(hh, jnp.asarray(np.inf, dtype))
    d2w = jax.jit(jax.grad(DW))
    for f, exact in ((W, 0.25 * sigma), (DW, -0.75 * sigma / h),
                     (d2w, 1.5 * sigma / h**2)):
        lo, mid, hi = (float(f(x, hh)) for x in (below, hh, above))
        for v in (lo, mid, hi):
            assert v == pytest.approx(exact, rel=rtol)
    # at q = 2 the kernel and its slope go to zero continuously:
    # at q = 2 - 2e-3, W = sigma (2e-3)^3 / 4 = 2e-9 sigma, dW/dr = -3e-6 sigma / h
    just_in = jnp.asarray(2.0 * h * (1.0 - 1e-3), dtype)
    assert 0.0 < float(W(just_in, hh)) < 1e-8 * sigma
    assert abs(float(DW(just_in, hh))) < 1e-5 * sigma / h


def test_dw_dr_is_derivative_of_w(dtype):
    h = jnp.asarray(0.02, dtype)
    rng = np.random.default_rng(1)
    r = as_array(rng.uniform(0.0, 2.4 * 0.02, 200), dtype)
    auto = jax.jit(jax.vmap(jax.grad(W), in_axes=(0, None)))(r, h)
    scale = float(kernels.normalisation(h)) / 0.02
    np.testing.assert_allclose(np.asarray(auto), np.asarray(DW(r, h)),
                               rtol=RTOL[dtype.name] * 10, atol=RTOL[dtype.name] * 10 * scale)


# ---------------------------------------------------------------- gradient

def random_vectors(dtype, h, n=300, seed=0):
    rng = np.random.default_rng(seed)
    rad = rng.uniform(0.0, 2.3 * h, n)
    ang = rng.uniform(0.0, 2.0 * math.pi, n)
    return as_array(np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1), dtype)


@pytest.mark.parametrize("h", [1.2, 0.0104])
def test_grad_w_antisymmetric(dtype, h):
    """``grad_w(r_ab) = -grad_w(-r_ab)`` (bitwise: r^2 and r do not depend on the sign)."""
    r_ab = random_vectors(dtype, h)
    g = GRADW(r_ab, jnp.asarray(h, dtype))
    assert g.shape == r_ab.shape and g.dtype == dtype
    np.testing.assert_array_equal(np.asarray(GRADW(-r_ab, jnp.asarray(h, dtype))),
                                  -np.asarray(g))
    # it points from a towards b (attractive kernel slope): r_ab . grad_a W_ab <= 0
    assert np.all(np.asarray(jnp.sum(r_ab * g, axis=-1)) <= 0.0)


@pytest.mark.parametrize("h", [1.2, 0.0104])
def test_grad_w_equals_autodiff(dtype, h):
    """``grad_w(r_ab) = d/dr_a W(|r_ab|)``, checked against jax.grad through safe_norm."""
    hh = jnp.asarray(h, dtype)
    r_ab = random_vectors(dtype, h, seed=3)
    auto = AUTO_GRAD(r_ab, hh)
    scale = float(kernels.normalisation(hh)) / h
    rtol = {"float32": 1e-4, "float64": 1e-11}[dtype.name]
    np.testing.assert_allclose(np.asarray(GRADW(r_ab, hh)), np.asarray(auto),
                               rtol=rtol, atol=rtol * scale)


def test_grad_w_and_autodiff_safe_at_zero(dtype):
    """At r = 0: grad_w is exactly 0; jax.grad through safe_norm gives 0, not NaN."""
    h = jnp.asarray(1.3, dtype)
    zero = jnp.zeros((2,), dtype)
    g = GRADW(zero, h)
    assert np.all(np.isfinite(np.asarray(g))) and np.all(np.asarray(g) == 0.0)
    assert float(kernels.safe_norm(zero)) == 0.0
    for f in (lambda v: kernels.safe_norm(v),
              lambda v: W(kernels.safe_norm(v), h),
              lambda v: jnp.sum(GRADW(v, h))):
        gz = jax.jit(jax.grad(f))(zero)
        assert gz.dtype == dtype
        assert np.all(np.isfinite(np.asarray(gz))), f"NaN/inf gradient at r = 0: {gz}"
    np.testing.assert_array_equal(np.asarray(jax.grad(kernels.safe_norm)(zero)), [0.0, 0.0])
    np.testing.assert_array_equal(
        np.asarray(jax.grad(lambda v: W(kernels.safe_norm(v), h))(zero)), [0.0, 0.0])
    # also inside vmap / jit, and for a batch mixing r = 0 and r > 0
    batch = jnp.asarray([[0.0, 0.0], [0.3, -0.4]], dtype)
    gb = jax.jit(jax.vmap(jax.grad(lambda v: W(kernels.safe_norm(v), h))))(batch)
    assert np.all(np.isfinite(np.asarray(gb)))
    np.testing.assert_array_equal(np.asarray(gb[0]), [0.0, 0.0])
    np.testing.assert_allclose(np.asarray(gb[1]), np.asarray(GRADW(batch[1], h)),
                               rtol=RTOL[dtype.name] * 10)


# ---------------------------------------------------------------- lattice number density

@pytest.mark.parametrize("dx", [1.0, 0.008])
@pytest.mark.parametrize("kappa", [1.0, 1.2, 1.3, 1.5, 2.0])
def test_lattice_number_density_matches_explicit_sum(dtype, dx, kappa):
    h = jnp.asarray(kappa * dx, dtype)
    sigma0 = LATTICE(h, jnp.asarray(dx, dtype),
                                            layers=int(2 * kappa) + 2)
    assert sigma0.dtype == dtype
    ref = ref_lattice_sum(kappa * dx, dx, layers=8)
    np.testing.assert_allclose(float(sigma0), ref, rtol=10 * RTOL[dtype.name])
    # the default 4 layers cover every kappa <= 2; more layers change nothing
    np.testing.assert_allclose(float(LATTICE(h, dx)), ref,
                               rtol=10 * RTOL[dtype.name])
    np.testing.assert_allclose(float(LATTICE(h, dx, layers=7)), ref,
                               rtol=10 * RTOL[dtype.name])


def test_lattice_number_density_differentiable_in_h():
    """d sigma0 / dh by jax.grad equals a central finite difference (float64)."""
    with jax.enable_x64(True):
        dx = 0.01
        f = lambda h: LATTICE(h, dx, layers=5)  # noqa: E731
        for kappa in (1.2, 1.3, 1.7):
            h = kappa * dx
            eps = 1e-7 * h
            fd = (ref_lattice_sum(h + eps, dx) - ref_lattice_sum(h - eps, dx)) / (2 * eps)
            g = float(jax.jit(jax.grad(f))(jnp.asarray(h)))
            assert np.isfinite(g)
            np.testing.assert_allclose(g, fd, rtol=1e-6)


# ---------------------------------------------------------------- lattice gradient moment

def test_lattice_gradient_moment_is_the_gradient_of_a_linear_field_and_tends_to_one():
    """kernels.lattice_gradient_moment equals the difference-form gradient of P = x summed
    explicitly over the lattice, is off by about 1 % at h = 1.3 dx (what the tank at rest's
    pressure slope shows, tests/test_validation.py) and tends to 1 as h/dx grows."""
    dx = 1.0
    i, j = np.meshgrid(np.arange(-8, 9), np.arange(-8, 9))
    r_b = np.stack([i.ravel(), j.ravel()], axis=1).astype(float) * dx
    for kappa in (1.3, 3.0):
        grad = np.asarray(kernels.grad_w(jnp.asarray(-r_b), kappa * dx))  # grad_a W, a at 0
        explicit = np.sum(dx * dx * r_b[:, 0] * grad[:, 0])  # sum V_b (P_b - P_a) dW/dx_a
        moment = float(kernels.lattice_gradient_moment(kappa * dx, dx, layers=8))
        assert moment == pytest.approx(explicit, rel=1e-5)
    assert abs(float(kernels.lattice_gradient_moment(1.3, 1.0)) - 1.0) > 0.005
    assert abs(float(kernels.lattice_gradient_moment(3.0, 1.0, layers=8)) - 1.0) < 5e-4


@pytest.mark.parametrize("kappa", [1.2, 1.3, 1.5])
def test_half_lattice_sums_are_the_lattice_beyond_a_flat_surface(kappa):
    """The ghost points of the physical surface (jsph.physics.surface): beyond a surface
    dx/2 above a lattice particle they are the lattice's upper half without its own row, so
    their normal moment is half the full lattice's M, their gradient sum is the full
    lattice's rows above, and their Shao sum is the full lattice's minus the rows at and
    below; nothing is left once the surface is out of the support (d >= 2h - dx/2)."""
    with jax.enable_x64(True):
        _check_half_lattice_sums(kappa)


def _check_half_lattice_sums(kappa):
    dx, h = 1.0, kappa
    eta = 0.1 * h
    shao, grad, moment = (float(v[0]) for v in kernels.half_lattice_sums(
        jnp.asarray([0.5 * dx], jnp.float64), h, dx, eta, layers=5))
    assert moment == pytest.approx(float(kernels.lattice_gradient_moment(h, dx, layers=5)) / 2,
                                   rel=1e-12)
    i, j = np.meshgrid(np.arange(-5, 6), np.arange(-5, 6))
    r = np.hypot(i, j) * dx
    up = j > 0
    dw = np.asarray(kernels.dw_dr(jnp.asarray(r[up]), h))
    assert grad == pytest.approx(float(np.sum(-dw * j[up] * dx / r[up])), rel=1e-12)
    assert shao == pytest.approx(float(np.sum(-dw * r[up] / (r[up] ** 2 + eta**2) * j[up] * dx)),
                                 rel=1e-12)
    beyond = kernels.half_lattice_sums(jnp.asarray([2 * h - 0.5 * dx], jnp.float64), h, dx, eta,
                                       layers=5)
    assert all(float(v[0]) == 0.0 for v in beyond)
