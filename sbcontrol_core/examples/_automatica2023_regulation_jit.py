"""The numba-compiled functions of :mod:`.automatica2023_regulation`: f (64) with d, g, the
signal model s, p, q (65) and the ODE observer f_o, c_o, fbar_o (67) with its gain L0.

Kept apart so that registering the example imports no numba (nor scipy.signal for the
gain): the example module forwards these names on first use.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..hyperbolic.observer import observer_gain


@njit(cache=True)
def f(w, xm0, d):
    """ODE (64) with the disturbance d (1,)."""
    out = np.empty(3)
    out[0] = 2.0 * xm0[1] - w[0]
    out[1] = (1.0 + w[0] ** 2) * xm0[0] - w[1] + d[0]
    out[2] = (1.0 + w[0] ** 2) * xm0[0] - 2.0 * w[2] + d[0]
    return out


@njit(cache=True)
def g(w, d):
    """Output nonlinearity g = 0 (63)."""
    return np.zeros(2)


@njit(cache=True)
def p(v):
    """Disturbance d = p(v) = v3 (65)."""
    out = np.empty(1)
    out[0] = v[2]
    return out


@njit(cache=True)
def q(v):
    """Reference r = q(v) = (v1, v2) (65)."""
    out = np.empty(2)
    out[0] = v[0]
    out[1] = v[1]
    return out


@njit(cache=True)
def s(v):
    """Signal model vector field (65)."""
    out = np.empty(3)
    out[0] = 5.0 * v[1]
    out[1] = -5.0 * v[0]
    out[2] = 0.0
    return out


# ---------------------------------------------------------------- observer (Sec. 4, 6.2)
# w_o = col(v_d, w) = (v3, w1, w2, w3); ODE observer (67) with error dynamics
# e' = (A_O + L0 C_O) e, eigenvalues -7/2, -4, -9/2, -19
A_O = np.array([[0.0, 0, 0, 0], [0, -1, 0, 0], [1, 0, -1, 0], [1, 0, 0, -2]])
C_O = np.array([[0.0, 1, 0, 0], [0, 0, 2, 1]])
OBSERVER_POLES = (-3.5, -4.0, -4.5, -19.0)
L0 = observer_gain(A_O, C_O, OBSERVER_POLES)


@njit(cache=True)
def f_o(wo, xm0):
    """f_o(w_o, x_-(0)) = col(s_d(v_d), f(w, x_-(0), p_d(v_d)))."""
    out = np.empty(4)
    out[0] = 0.0
    out[1] = 2.0 * xm0[1] - wo[1]
    out[2] = (1.0 + wo[1] ** 2) * xm0[0] - wo[2] + wo[0]
    out[3] = (1.0 + wo[1] ** 2) * xm0[0] - 2.0 * wo[3] + wo[0]
    return out


@njit(cache=True)
def c_o(wo):
    """c_o(w_o) = c(w, p_d(v_d)) (63)."""
    out = np.empty(2)
    out[0] = np.expm1(wo[1])
    out[1] = 2.0 * wo[2] + wo[3]
    return out


@njit(cache=True)
def fbar_o(wh, xm0, co):
    """Nonlinear ODE observer (67) with inputs x_-(0) (estimate) and c_o (estimate).

    ln(1 + c_o,1) = w1 recovers w1 from the first output; its argument is clamped at
    -0.99 so that an early (large) estimation error cannot produce NaN."""
    y1 = np.log1p(max(co[0], -0.99))
    out = f_o(wh, xm0)
    corr = (y1 * y1 - wh[1] * wh[1]) * xm0[0]
    out[2] += corr
    out[3] += corr
    r0 = wh[1] - y1
    r1 = 2.0 * wh[2] + wh[3] - co[1]
    for i in range(4):
        out[i] += L0[i, 0] * r0 + L0[i, 1] * r1
    return out
