"""CSL 2024 Section V: nonlinear ODE (29) behind a Dirichlet reaction-diffusion PDE.

r = 20, w(0) = [2, -2], x(z, 0) = sin³(2πz), exactly linearising κ (31) with
k0 = 6, k1 = 5, so that w1'' + k1 w1' + k0 w1 = ϖ (32).
"""
from __future__ import annotations

import numpy as np

from . import register
from ._parabolic import parabolic_example

__all__ = ["f", "make_kappa", "EXAMPLE"]


def f(w, y):
    """ODE (29): y = x_z(0, t)."""
    return np.array([w[0] * np.sin(2 * w[0]) + w[1],
                     y - np.log(1 + w[0] ** 2) + 2 * np.sin(3 * w[1])])


def make_kappa(p):
    """κ (31) with gains k0, k1 (eigenvalues -2, -3 for k0 = 6, k1 = 5)."""
    k0, k1 = p["k0"], p["k1"]

    def kappa(t, w):
        return (np.log(1 + w[0] ** 2) - 2 * np.sin(3 * w[1]) - k0 * w[0]
                - (np.sin(2 * w[0]) + 2 * w[0] * np.cos(2 * w[0]) + k1)
                * (w[0] * np.sin(2 * w[0]) + w[1]))
    return kappa


EXAMPLE = register(parabolic_example(
    "csl2024", "CSL 2024 Sec. V: nonlinear ODE (29), Dirichlet at z=0, r=20",
    f, make_kappa, boundary0="dirichlet"))
