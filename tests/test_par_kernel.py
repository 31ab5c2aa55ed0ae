"""Backstepping kernels: closed form vs series, kernel PDE, inverse, sampled maps."""
import numpy as np
import pytest

from sbcontrol_core.parabolic.flat import FlatCoordinateFit, SampleQuadrature
from sbcontrol_core.parabolic.kernel import Kernel, volterra_integral


@pytest.mark.parametrize("bc", ["dirichlet", "neumann"])
@pytest.mark.parametrize("r", [20.0, -7.0, 3.0])
def test_bessel_kernel_equals_series_and_solves_kernel_equations(bc, r):
    k = Kernel(r, bc)
    z = np.array([0.3, 0.55, 0.8, 1.0])[:, None]
    zeta = z * np.array([0.1, 0.4, 0.7, 0.95])[None, :]
    # closed form (3.11b)/(A.21b) equals the series (A.9)/(A.22) of (A.8a)/(A.20a)
    np.testing.assert_allclose(k(z, zeta), k.series(z, zeta), rtol=1e-12, atol=1e-14)
    # kernel PDE (3.13a)/(4a): k_zz - k_zeta_zeta = r k, by 4th-order differences
    h = 1e-3

    def d2(fun, a, b, axis):
        da, db = (h, 0.0) if axis == 0 else (0.0, h)
        return (-fun(a + 2 * da, b + 2 * db) + 16 * fun(a + da, b + db) - 30 * fun(a, b)
                + 16 * fun(a - da, b - db) - fun(a - 2 * da, b - 2 * db)) / (12 * h * h)

    zi, zetai = z[:-1], zeta[:-1]          # interior (z + 2h <= 1)
    residual = d2(k, zi, zetai, 0) - d2(k, zi, zetai, 1) - r * k(zi, zetai)
    assert np.max(np.abs(residual)) < 1e-6 * max(1.0, r * r)
    # boundary conditions: 2 k(z, z) = -r z, and k(z, 0) = 0 or k_zeta(z, 0) = 0
    zz = np.linspace(0, 1, 11)
    np.testing.assert_allclose(2 * k(zz, zz), -r * zz, atol=1e-14)
    if bc == "dirichlet":
        np.testing.assert_allclose(k(zz, 0 * zz), 0.0, atol=1e-15)
    else:
        np.testing.assert_allclose(k.dzeta(zz, 0 * zz), 0.0, atol=1e-14)
    # analytic partial derivatives agree with differences
    dz = (k(z + h, zeta) - k(z - h, zeta)) / (2 * h)
    dzeta = (k(z, zeta + h) - k(z, zeta - h)) / (2 * h)
    np.testing.assert_allclose(k.dz(z, zeta), dz, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(k.dzeta(z, zeta), dzeta, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("bc", ["dirichlet", "neumann"])
def test_inverse_kernel_inverts_the_transformation(bc):
    r = 20.0
    k, l = Kernel(r, bc), Kernel(r, bc, inverse=True)

    def x(z):
        return np.sin(2 * np.pi * z) ** 3 + (z ** 2 if bc == "neumann" else z) * np.exp(z)

    def xbar(z):
        z = np.asarray(z, float)
        return x(z) - volterra_integral(k, x, z.ravel()).reshape(z.shape)

    z = np.linspace(0.05, 1, 12)
    back = xbar(z) + volterra_integral(l, xbar, z)
    np.testing.assert_allclose(back, x(z), atol=1e-12)


def test_sample_quadrature_is_sixth_order():
    def K(zeta):
        return np.cos(3 * zeta)

    def x(z):
        return np.exp(np.sin(2 * z))

    exact = volterra_integral(lambda z, zeta: K(zeta), x, [1.0], order=80)[0]
    errors = []
    for M in (10, 20, 40):
        q = SampleQuadrature(M)
        errors.append(abs(q.weights(K) @ x(q.z) - exact))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 5.0), orders


@pytest.mark.parametrize("M", [2, 7, 65, 130])
def test_volterra_matrix_rows_are_the_sample_quadrature(M):
    """The blocked matrix product gives row j = weights(kernel(z_j, .), up to z_j) for every
    j (block edges at 64 and 128 included), and integrates exactly what the degree-5
    spline reproduces: (V z^2)_j = int_0^{z_j} (z_j - zeta) zeta^2 dzeta = z_j^4 / 12."""
    q = SampleQuadrature(M)
    k = Kernel(20.0, "dirichlet")
    V = q.volterra_matrix(k)
    rows = np.array([q.weights(lambda zeta, zj=zj: k(zj, zeta), j) if j else np.zeros(M + 1)
                     for j, zj in enumerate(q.z)])
    assert np.max(np.abs(V - rows)) <= 1e-14 * np.max(np.abs(rows))
    W = q.volterra_matrix(lambda z, zeta: z - zeta)
    if M >= 5:                                          # the degree-5 spline needs M >= 5
        np.testing.assert_allclose(W @ q.z ** 2, q.z ** 4 / 12, rtol=0, atol=1e-14)


@pytest.mark.parametrize("odd", [True, False])
def test_flat_coordinate_fit_recovers_polynomials_and_is_well_conditioned(odd):
    import math
    fit = FlatCoordinateFit(30, 10, odd=odd)
    assert fit.condition < 10.0
    rng = np.random.default_rng(1)
    a = rng.normal(size=10)                      # monomial coefficients a_k = y_k/(2k+1)!
    degrees = 2 * np.arange(10) + (1 if odd else 0)
    samples = sum(a[k] * fit.z ** d for k, d in enumerate(degrees))
    np.testing.assert_allclose(fit.monomial_matrix @ samples, a, rtol=0, atol=1e-8)
    y = a * np.array([math.factorial(int(d)) for d in degrees], dtype=float)
    np.testing.assert_allclose(fit.flat_coordinates(samples), y, rtol=1e-7)
    zz = np.linspace(0, 1, 50)
    np.testing.assert_allclose(fit.evaluate(samples, zz),
                               sum(a[k] * zz ** d for k, d in enumerate(degrees)), atol=1e-12)
    # Taylor scaling Y_k = y_k / k!
    np.testing.assert_allclose(fit.matrix @ samples * [math.factorial(k) for k in range(10)],
                               fit.flat_coordinates(samples), rtol=1e-12)
