"""CSL 2024 Section V: nonlinear ODE (29) behind a Dirichlet reaction-diffusion PDE.

r = 20, w(0) = [2, -2], x(z, 0) = sin³(2πz), exactly linearising κ (31) with
k0 = 6, k1 = 5, so that w1'' + k1 w1' + k0 w1 = ϖ (32).

``csl2024-tracking``: w1 follows a planned Gevrey transition w_r(t) between two
set points (flat output of the ODE, Assumption 2.2 style): with
ξ2 = w1 sin(2 w1) + w2 = w1' the time-varying κ(t, w) makes
e'' + k1 e' + k0 e = ϖ for e = w1 - w_r, and w_ref = (w_r, w_r' - w_r sin 2w_r).
"""
from __future__ import annotations

import numpy as np

from . import Parameter, register
from ._parabolic import SET_POINT_MAX, T_MAX, parabolic_example

__all__ = ["f", "make_kappa", "make_reference", "make_kappa_tracking", "make_w_ref",
           "EXAMPLE", "TRACKING"]


def f(w, y):
    """ODE (29): y = x_z(0, t).

    Parameters
    ----------
    w : (2,) array_like
    y : float

    Returns
    -------
    (2,) ndarray
        Of the operand type (float, or traced nodes inside the Taylor engine).
    """
    return np.array([w[0] * np.sin(2 * w[0]) + w[1],
                     y - np.log(1 + w[0] ** 2) + 2 * np.sin(3 * w[1])])


def make_kappa(p):
    """κ (31) with gains k0, k1 (eigenvalues -2, -3 for k0 = 6, k1 = 5).

    Parameters
    ----------
    p : dict
        Resolved parameters of the example.

    Returns
    -------
    callable
        ``kappa(t, w)`` -> scalar.
    """
    k0, k1 = p["k0"], p["k1"]

    def kappa(t, w):
        return (np.log(1 + w[0] ** 2) - 2 * np.sin(3 * w[1]) - k0 * w[0]
                - (np.sin(2 * w[0]) + 2 * w[0] * np.cos(2 * w[0]) + k1)
                * (w[0] * np.sin(2 * w[0]) + w[1]))
    return kappa


def make_reference(p):
    """The planned w1 transition w_r(t) (a Gevrey step, Signal of t).

    Parameters
    ----------
    p : dict
        As :func:`make_kappa`.
        Reads ``w1_a``, ``w1_b``, ``T_ref``, ``sigma``, ``t_ref``.

    Returns
    -------
    GevreyStep
    """
    from ..parabolic.reference import GevreyStep
    return GevreyStep(p["w1_a"], p["w1_b"], p["T_ref"], p["sigma"], p["t_ref"])


def make_kappa_tracking(p):
    """κ(t, w) with w1'' = w_r'' - k1 (w1' - w_r') - k0 (w1 - w_r) when y = κ.

    Parameters
    ----------
    p : dict
        As :func:`make_kappa`.

    Returns
    -------
    callable
        ``kappa(t, w)`` -> scalar.
    """
    k0, k1 = p["k0"], p["k1"]
    w_r = make_reference(p)
    dw_r, ddw_r = w_r.derivative(1), w_r.derivative(2)

    def kappa(t, w):
        xi2 = w[0] * np.sin(2 * w[0]) + w[1]
        return (np.log(1 + w[0] ** 2) - 2 * np.sin(3 * w[1])
                - (np.sin(2 * w[0]) + 2 * w[0] * np.cos(2 * w[0])) * xi2
                + ddw_r(t) - k1 * (xi2 - dw_r(t)) - k0 * (w[0] - w_r(t)))
    return kappa


def make_w_ref(p):
    """w_ref(t) = (w_r, w_r' - w_r sin 2 w_r): the ODE state along the planned motion.

    Parameters
    ----------
    p : dict
        As :func:`make_kappa`.

    Returns
    -------
    callable
        ``w_ref(t)`` -> (2,) float ndarray.
    """
    w_r = make_reference(p)
    dw_r = w_r.derivative(1)

    def w_ref(t):
        a = w_r(t)
        return np.array([a, dw_r(t) - a * np.sin(2 * a)])
    return w_ref


EXAMPLE = register(parabolic_example(
    "csl2024", "CSL 2024 Sec. V: nonlinear ODE (29), Dirichlet at z=0, r=20",
    f, make_kappa, boundary0="dirichlet"))

TRACKING = register(parabolic_example(
    "csl2024-tracking", "csl2024 with w1 tracking a Gevrey transition 0 -> 1 on [1.5, 3] s",
    f, make_kappa_tracking, boundary0="dirichlet", make_w_ref=make_w_ref, extra_parameters=(
        Parameter("w1_a", 0.0, "reference: initial set point of w1", "1", "both",
                  -SET_POINT_MAX, SET_POINT_MAX),
        Parameter("w1_b", 1.0, "reference: final set point of w1", "1", "both",
                  -SET_POINT_MAX, SET_POINT_MAX),
        Parameter("T_ref", 1.5, "reference: transition time", "s", "both", 1e-3, 1e3),
        Parameter("sigma", 1.1, "reference: Gevrey parameter (order 1 + 1/sigma)", "1",
                  "both", 1.0 + 1e-9, 10.0),
        Parameter("t_ref", 1.5, "reference: start of the transition", "s", "both",
                  0.0, T_MAX))))
