"""Linear cascade w' = F w + b y behind the reaction-diffusion PDE.

F = [[0, 1], [2, -1]] (eigenvalues 1, -2: unstable), b = [0, 1];
κ = kᵀ w places the eigenvalues of F + b kᵀ at -2, -3 (k = [-8, -4]).
Here the solution-based controller must coincide with the explicit
backstepping controller (thesis (3.24)-(3.26); CSL (25)-(26)).
"""
from __future__ import annotations

import numpy as np

from . import register
from ._parabolic import parabolic_example

__all__ = ["F", "b", "place_gains", "f", "make_kappa", "EXAMPLES"]

F = np.array([[0.0, 1.0], [2.0, -1.0]])
b = np.array([0.0, 1.0])


def place_gains(p1, p2):
    """kᵀ with det(sI - F - b kᵀ) = s² + p1 s + p2 for this (F, b).

    Parameters
    ----------
    p1, p2 : float
        Coefficients of the closed-loop characteristic polynomial.

    Returns
    -------
    (2,) float ndarray

    Examples
    --------
    >>> k = place_gains(5.0, 6.0)                  # eigenvalues -2, -3
    >>> k, np.round(np.sort(np.linalg.eigvals(F + np.outer(b, k))), 12)
    (array([-8., -4.]), array([-3., -2.]))
    """
    # F + b k^T = [[0, 1], [2 + k1, -1 + k2]] -> s^2 + (1 - k2) s - (2 + k1)
    return np.array([-(2.0 + p2), 1.0 - p1])


def f(w, y):
    """w' = F w + b y.

    Parameters
    ----------
    w : (2,) array_like
    y : float

    Returns
    -------
    (2,) ndarray
    """
    return F @ w + b * y


def make_kappa(p):
    """κ(t, w) = kᵀ w placing s² + k1 s + k0.

    Parameters
    ----------
    p : dict
        Resolved parameters (``k0``, ``k1``).

    Returns
    -------
    callable
        ``kappa(t, w)`` -> float.
    """
    k = place_gains(p["k1"], p["k0"])

    def kappa(t, w):
        return k[0] * w[0] + k[1] * w[1]
    return kappa


EXAMPLES = {
    name: register(parabolic_example(
        name, f"linear ODE, eigenvalues -2, -3 placed; {bc} boundary at z=0, r=20",
        f, make_kappa, boundary0=bc, w0=(1.0, -1.0)))
    for name, bc in (("parabolic-linear", "dirichlet"), ("parabolic-linear-neumann", "neumann"))
}
