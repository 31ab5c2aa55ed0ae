"""Taylor arithmetic: exact time derivatives of kappa(w(t)) along the ODE."""
import math
from fractions import Fraction

import numpy as np
import pytest
import sympy as sp

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples.csl2024 import f as csl_f, make_kappa
from sbcontrol_core.parabolic.taylor import taylor_coefficients


def _sympy_series(f_sym, kappa_sym, w0, ycoef, order):
    """Taylor coefficients φ_k/k! from symbolic Lie derivatives (thesis (3.44)).

    φ_0 = κ(w), φ_{k+1} = ∂φ_k/∂w · f(w, y_0) + Σ_j ∂φ_k/∂y_j y_{j+1}.
    """
    n = len(w0)
    w = sp.symbols(f"w0:{n}")
    ys = sp.symbols(f"y0:{order + 1}")
    rhs = f_sym(list(w), ys[0])
    phi = kappa_sym(list(w))
    values = {w[i]: w0[i] for i in range(n)}
    values.update({ys[j]: (math.factorial(j) * ycoef[j] if j < len(ycoef) else 0.0)
                   for j in range(order + 1)})
    exact = {sym: sp.Rational(v) for sym, v in values.items()}   # the floats' binary values
    out = []
    for k in range(order + 1):
        out.append(float(phi.subs(exact).evalf(30)) / math.factorial(k))   # 30 digits
        if k < order:
            phi = (sum(sp.diff(phi, w[i]) * rhs[i] for i in range(n))
                   + sum(sp.diff(phi, ys[j]) * ys[j + 1] for j in range(order)))
    return np.array(out)


def test_csl_lie_derivatives_match_sympy():
    k0, k1 = 6.0, 5.0

    def f_sym(w, y):
        return [w[0] * sp.sin(2 * w[0]) + w[1], y - sp.log(1 + w[0] ** 2) + 2 * sp.sin(3 * w[1])]

    def kappa_sym(w):
        return (sp.log(1 + w[0] ** 2) - 2 * sp.sin(3 * w[1]) - k0 * w[0]
                - (sp.sin(2 * w[0]) + 2 * w[0] * sp.cos(2 * w[0]) + k1)
                * (w[0] * sp.sin(2 * w[0]) + w[1]))

    w0, ycoef, order = [0.7, -0.3], [0.5, -0.2, 0.1, 0.05], 4
    ref = _sympy_series(f_sym, kappa_sym, w0, ycoef, order)
    got = taylor_coefficients(csl_f, make_kappa({"k0": k0, "k1": k1}), w0, ycoef, order)
    np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())


def test_elementary_functions_match_sympy():
    """Every supported elementary function, through a scalar ODE, against sympy."""
    def f(w, y):
        return np.array([np.tanh(w[0]) + np.arctan(w[1]) * y,
                         np.exp(-w[0]) / (2 + np.cos(w[1])) + np.sqrt(3 + w[0]) - np.log1p(w[1] ** 2)
                         + np.sinh(0.5 * w[0]) * np.cosh(w[1]) + np.tan(0.3 * w[1]) + (2 + w[0]) ** 1.5])

    def kappa(t, w):
        return np.log(2 + w[0]) * np.sin(w[1]) + 1.0 / (1 + w[0] ** 2)

    def f_sym(w, y):
        return [sp.tanh(w[0]) + sp.atan(w[1]) * y,
                sp.exp(-w[0]) / (2 + sp.cos(w[1])) + sp.sqrt(3 + w[0]) - sp.log(1 + w[1] ** 2)
                + sp.sinh(sp.Rational(1, 2) * w[0]) * sp.cosh(w[1]) + sp.tan(sp.Rational(3, 10) * w[1])
                + (2 + w[0]) ** sp.Rational(3, 2)]

    def kappa_sym(w):
        return sp.log(2 + w[0]) * sp.sin(w[1]) + 1 / (1 + w[0] ** 2)

    w0, ycoef, order = [0.4, 0.25], [0.3, 0.2, -0.1], 3
    ref = _sympy_series(f_sym, kappa_sym, w0, ycoef, order)
    got = taylor_coefficients(f, kappa, w0, ycoef, order)
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)


def test_linear_case_matches_closed_form_high_order():
    """Thesis (3.23)/CSL (24): d^k kᵀw = kᵀF^k w + Σ kᵀF^{k-1-l} b y^(l), to order 30."""
    F = np.array([[0.0, 1.0], [2.0, -1.0]])
    b = np.array([0.0, 1.0])
    k = np.array([-8.0, -4.0])
    w0 = np.array([0.3, -0.2])
    ycoef = np.array([0.5, 0.1, -0.3, 0.2])
    order = 30
    got = taylor_coefficients(lambda w, y: F @ w + b * y, lambda t, w: k @ w, w0, ycoef, order)
    Fq = [[Fraction(int(v)) for v in row] for row in F]

    def matvec(A, x):
        return [sum(a * xi for a, xi in zip(row, x)) for row in A]

    wq = [Fraction(v) for v in w0]
    for kk in range(order + 1):
        terms = []
        x = wq
        for _ in range(kk):
            x = matvec(Fq, x)
        terms.append(sum(Fraction(int(ki)) * xi for ki, xi in zip(k, x)))
        for l in range(min(kk, ycoef.size)):
            x = [Fraction(int(v)) for v in b]
            for _ in range(kk - 1 - l):
                x = matvec(Fq, x)
            terms.append(sum(Fraction(int(ki)) * xi for ki, xi in zip(k, x))
                         * math.factorial(l) * Fraction(ycoef[l]))
        exact = sum(terms) / math.factorial(kk)
        # rounding bound: the same sums with |F|, |b|, |k|, |w|, |y|
        Fa = np.abs(F)
        scale = np.abs(k) @ np.linalg.matrix_power(Fa, kk) @ np.abs(w0) + sum(
            np.abs(k) @ np.linalg.matrix_power(Fa, kk - 1 - l) @ np.abs(b)
            * math.factorial(l) * abs(ycoef[l]) for l in range(min(kk, ycoef.size)))
        assert abs(got[kk] - float(exact)) <= 1e-13 * scale / math.factorial(kk)


def test_branching_f_is_rejected_with_clear_error():
    def f(w, y):
        return np.array([w[0] if w[0] > 0 else -w[0]])

    with pytest.raises(SbcontrolError, match="analytic"):
        taylor_coefficients(f, lambda t, w: w[0], [1.0], [0.0], 3)


def test_wrong_shapes_are_rejected():
    with pytest.raises(SbcontrolError, match="must return 2 values"):
        taylor_coefficients(lambda w, y: np.array([w[0]]), lambda t, w: w[0], [1.0, 2.0], [0.0], 3)
    with pytest.raises(SbcontrolError, match="one value"):
        taylor_coefficients(lambda w, y: w * y, lambda t, w: w, [1.0, 2.0], [0.0], 3)


def test_time_varying_kappa_matches_sympy():
    """t is traced with t' = 1: d/dt adds ∂κ/∂t to the Lie derivative (tracking κ(t, w))."""
    t0, w0, ycoef, order = 0.3, [0.4, -0.2], [0.2, -0.1, 0.05], 5

    def f(w, y):
        return np.array([w[1], -np.sin(w[0]) + y])

    def kappa(t, w):
        return np.sin(2 * t) * w[0] + t ** 2 * np.cos(w[1]) + np.exp(-t)

    t, s = sp.symbols("t s")
    w = sp.symbols("w0:2")
    ys = sp.symbols(f"y0:{order + 1}")
    rhs = [w[1], -sp.sin(w[0]) + ys[0]]
    phi = sp.sin(2 * t) * w[0] + t ** 2 * sp.cos(w[1]) + sp.exp(-t)
    values = {t: t0, w[0]: w0[0], w[1]: w0[1]}
    values.update({ys[j]: (math.factorial(j) * ycoef[j] if j < len(ycoef) else 0.0)
                   for j in range(order + 1)})
    exact = {sym: sp.Rational(v) for sym, v in values.items()}   # the floats' binary values
    ref = []
    for k in range(order + 1):
        ref.append(float(phi.subs(exact).evalf(30)) / math.factorial(k))
        if k < order:                     # (the derivative after the last is not needed)
            phi = (sp.diff(phi, t) + sum(sp.diff(phi, w[i]) * rhs[i] for i in range(2))
                   + sum(sp.diff(phi, ys[j]) * ys[j + 1] for j in range(order)))
    got = taylor_coefficients(f, kappa, w0, ycoef, order, t=t0)
    np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-13)


def test_no_ode_kappa_is_a_function_of_time():
    """n_w = 0: the Taylor coefficients of κ(t) = a reference y_r(t) itself."""
    got = taylor_coefficients(None, lambda t, w: np.exp(2 * t), [], [0.0], 8, t=0.5)
    ref = [np.exp(1.0) * 2.0 ** j / math.factorial(j) for j in range(9)]
    np.testing.assert_allclose(got, ref, rtol=1e-14)
