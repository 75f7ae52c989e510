"""Kernel constants: unit integrals by quadrature, gradients against finite differences,
the viscosity Laplacian against its defining kernel (PHYSICS.md s. 2)."""
import math

import numpy as np
import pytest
from scipy import integrate

from dasph import _core

HS = 0.7


def values(r, family=1, dims=1, hs=HS):
    r = np.ascontiguousarray(r, dtype=float)
    w, f, lap = np.zeros_like(r), np.zeros_like(r), np.zeros_like(r)
    _core.kernel_values(r, family, dims, hs, w, f, lap)
    return w, f, lap


def measure(dims):
    """Line element for a radial integral over the dimension (1-D: both sides)."""
    return (lambda r: 2.0) if dims == 1 else (lambda r: 2 * math.pi * r)


@pytest.mark.parametrize("dims", [1, 2])
@pytest.mark.parametrize("family", [1, 2])
def test_depth_kernel_integrates_to_one(dims, family):
    support = HS if family == 1 else 1.5 * HS
    m = measure(dims)
    val, _ = integrate.quad(lambda r: values([r], family, dims)[0][0] * m(r), 0, support,
                            epsabs=1e-13, epsrel=1e-13, limit=200)
    assert val == pytest.approx(1.0, abs=1e-10)


@pytest.mark.parametrize("dims", [1, 2])
def test_spiky_gradient_comes_from_a_unit_kernel(dims):
    """W_spiky(r) = -int_r^l dW/dr' dr' must integrate to one (catches eq. 19's -2/l^2)."""
    dwdr = lambda r: values([r], 1, dims)[1][0] * r
    W = lambda r: -integrate.quad(dwdr, r, HS, epsabs=1e-14)[0]
    m = measure(dims)
    val, _ = integrate.quad(lambda r: W(r) * m(r), 0, HS, epsabs=1e-12, limit=200)
    assert val == pytest.approx(1.0, abs=1e-9)
    # and the closed form of the spiky kernel of PHYSICS.md
    r = np.linspace(0.01, 0.99, 7) * HS
    q = r / HS
    closed = 2 / HS * (1 - q) ** 3 if dims == 1 else 10 / (math.pi * HS**2) * (1 - q) ** 3
    np.testing.assert_allclose([W(x) for x in r], closed, rtol=1e-9)


@pytest.mark.parametrize("dims", [1, 2])
@pytest.mark.parametrize("family", [1, 2])
def test_gradient_matches_finite_differences_of_its_kernel(dims, family):
    """Gaussian: dW/dr of the depth kernel itself; poly6 family: spiky dW/dr vs the spiky closed form."""
    r = np.linspace(0.05, 0.95, 19) * HS
    eps = 1e-6 * HS
    if family == 2:
        wp, wm = values(r + eps, 2, dims)[0], values(r - eps, 2, dims)[0]
        fd = (wp - wm) / (2 * eps)
    else:
        c = 2 / HS if dims == 1 else 10 / (math.pi * HS**2)
        spiky = lambda x: c * (1 - x / HS) ** 3
        fd = (spiky(r + eps) - spiky(r - eps)) / (2 * eps)
    analytic = values(r, family, dims)[1] * r
    np.testing.assert_allclose(analytic, fd, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("dims", [1, 2])
def test_viscosity_laplacian_belongs_to_a_unit_kernel(dims):
    """Rebuild W_visc from lap W with W(l) = W'(l) = 0 and check it integrates to one;
    also the second moment int r^2 lap W dV = 2 D that makes the viscous sum a Laplacian."""
    lap = lambda r: values([r], 1, dims)[2][0]
    m = measure(dims)
    # radial ODE: (r^(D-1) W')' = r^(D-1) lap  =>  W'(r) = -r^(1-D) int_r^l s^(D-1) lap(s) ds
    dW = lambda r: -integrate.quad(lambda s: s ** (dims - 1) * lap(s), r, HS, epsabs=1e-14)[0] / r ** (dims - 1)
    W = lambda r: -integrate.quad(dW, r, HS, epsabs=1e-13, limit=200)[0]
    val, _ = integrate.quad(lambda r: W(r) * m(r), 1e-12, HS, epsabs=1e-10, limit=200)
    assert val == pytest.approx(1.0, abs=1e-7)
    moment, _ = integrate.quad(lambda r: r * r * lap(r) * m(r), 0, HS, epsabs=1e-13)
    assert moment == pytest.approx(2.0 * dims, rel=1e-10)


@pytest.mark.parametrize("dims", [1, 2])
def test_kernels_vanish_at_and_beyond_support(dims):
    w, f, lap = values([HS, 1.2 * HS, 5 * HS], 1, dims)
    assert np.all(w == 0) and np.all(f == 0) and np.all(lap == 0)
