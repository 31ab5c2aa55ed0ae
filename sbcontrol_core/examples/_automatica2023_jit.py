"""The numba-compiled functions of :mod:`.automatica2023` (f, c, k(w), the planned flat
output and the tracking feedback).

Kept apart so that registering the example imports no numba: the example module forwards
these names on first use (``automatica2023.f`` etc.).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def f(w, xm0, d):
    """ODE (64) with d = 0 (the disturbance argument is unused)."""
    out = np.empty(3)
    out[0] = 2.0 * xm0[1] - w[0]
    out[1] = (1.0 + w[0] ** 2) * xm0[0] - w[1]
    out[2] = (1.0 + w[0] ** 2) * xm0[0] - 2.0 * w[2]
    return out


@njit(cache=True)
def c(w, xm0, d):
    """Boundary nonlinearity (63)."""
    out = np.empty(2)
    out[0] = np.expm1(w[0])
    out[1] = 2.0 * w[1] + w[2]
    return out


@njit(cache=True)
def kappa(t, w):
    """Stabilising feedback k(w) (66) (time invariant: stabilise w_r = 0)."""
    out = np.empty(2)
    out[0] = (-6.0 * w[1] + 2.0 * w[2]) / (1.0 + w[0] ** 2)
    out[1] = -7.0 * w[0]
    return out


# ---------------------------------------------------------------- tracking (Assumption 2.2)
# The ODE (64) is flat with flat output y = (w1, w2 - w3):
#   w = (y1, 2 y2 + y2', y2 + y2'),  x_-(0) = ((y2'' + 3 y2' + 2 y2) / (1 + y1^2), (y1' + y1) / 2).
# Planned flat output y_r(t) = (a1 sin(om1 t), a2 sin(om2 t)).
REF_FLAT = (0.05, 2.0, 0.05, 3.0)          # a1, om1, a2, om2


@njit(cache=True)
def flat_reference(t):
    """(w_r(t), x_{-,r}(0, t)) from the planned flat output (exact solution of (2.6a))."""
    a1, om1, a2, om2 = REF_FLAT
    y1, dy1 = a1 * np.sin(om1 * t), a1 * om1 * np.cos(om1 * t)
    y2, dy2, ddy2 = a2 * np.sin(om2 * t), a2 * om2 * np.cos(om2 * t), -a2 * om2 ** 2 * np.sin(om2 * t)
    w = np.empty(3)
    w[0], w[1], w[2] = y1, 2.0 * y2 + dy2, y2 + dy2
    v = np.empty(2)
    v[0] = (ddy2 + 3.0 * dy2 + 2.0 * y2) / (1.0 + y1 ** 2)
    v[1] = 0.5 * (dy1 + y1)
    return w, v


@njit(cache=True)
def kappa_tracking(t, w):
    """Tracking feedback kappa(t, w) (Assumption 2.2): error dynamics e = w - w_r(t) with
    e1' = -15 e1, (e2, e3)' = [[-7, 2], [-6, 0]] (e2, e3) (the poles of (66)), and
    kappa(t, w_r(t)) = x_{-,r}(0, t)."""
    wr, vr = flat_reference(t)
    e0, e1, e2 = w[0] - wr[0], w[1] - wr[1], w[2] - wr[2]
    qr = (1.0 + wr[0] ** 2) * vr[0]
    out = np.empty(2)
    out[0] = (qr - 6.0 * e1 + 2.0 * e2) / (1.0 + w[0] ** 2)
    out[1] = vr[1] - 7.0 * e0
    return out
