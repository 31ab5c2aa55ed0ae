"""Closed-form backstepping kernels of the reaction-diffusion equation.

The preliminary transformation (CSL (6), thesis (3.12))

    x̄(z) = x(z) - ∫_0^z k(z, ζ) x(ζ) dζ

maps x_t = x_zz + r x into the heat equation x̄_t = x̄_zz.  With
g(a) = I_1(√a)/√a (an entire function of a, = J_1(√-a)/√-a for a < 0):

    Dirichlet at z = 0 (A.21b):  k(z, ζ) = -r ζ g(r (z² - ζ²)),  k(z, 0) = 0
    Neumann   at z = 0 (3.11b):  k(z, ζ) = -r z g(r (z² - ζ²)),  k_ζ(z, 0) = 0

both with k_zz - k_ζζ = r k and 2 k(z, z) = -r z (3.13, 4).  The inverse
x(z) = x̄(z) + ∫_0^z l(z, ζ) x̄(ζ) dζ has the same form with r -> -r inside g
(Krstic & Smyshlyaev 2008, Ch. 4).
"""
from __future__ import annotations

import numpy as np
from scipy import special

from ..base import SbcontrolError

__all__ = ["bessel_g", "bessel_g_prime", "ParabolicKernel", "Kernel", "volterra_integral"]


def bessel_g(a):
    """g(a) = I1(√a)/√a for a >= 0, J1(√-a)/√-a for a < 0 (g(0) = 1/2).

    Parameters
    ----------
    a : float or array_like

    Returns
    -------
    float ndarray
        Of the shape of ``a``; for |a| < 1e-6 the Taylor value 1/2 + a/16.

    Examples
    --------
    >>> bessel_g([0.0, 4.0])
    array([0.5       , 0.79531843])
    """
    a = np.asarray(a, dtype=float)
    out = np.empty_like(a)
    small = np.abs(a) < 1e-6
    out[small] = 0.5 + a[small] / 16.0
    pos = (a >= 1e-6)
    s = np.sqrt(a[pos])
    out[pos] = special.i1(s) / s
    neg = (a <= -1e-6)
    s = np.sqrt(-a[neg])
    out[neg] = special.j1(s) / s
    return out


def bessel_g_prime(a):
    """g'(a) = I2(√a)/(2a) (a > 0), J2(√-a)/(-2a) (a < 0); g'(0) = 1/16.

    Parameters
    ----------
    a : float or array_like
        As :func:`bessel_g`.

    Returns
    -------
    float ndarray
        Of the shape of ``a``; for |a| < 1e-6 the Taylor value 1/16 + a/384.
    """
    a = np.asarray(a, dtype=float)
    out = np.empty_like(a)
    small = np.abs(a) < 1e-6
    out[small] = 1.0 / 16.0 + a[small] / 384.0
    pos = (a >= 1e-6)
    out[pos] = special.iv(2, np.sqrt(a[pos])) / (2.0 * a[pos])
    neg = (a <= -1e-6)
    out[neg] = special.jv(2, np.sqrt(-a[neg])) / (-2.0 * a[neg])
    return out


class ParabolicKernel:
    """Backstepping kernel k(z, ζ) of the preliminary transformation.

    Parameters
    ----------
    r : float
        Reaction coefficient.
    boundary0 : {'dirichlet', 'neumann'}
        Boundary condition at z = 0.
    inverse : bool
        If True, the kernel l(z, ζ) of the inverse transformation.

    Raises
    ------
    SbcontrolError
        Unknown ``boundary0``.

    Examples
    --------
    >>> k = ParabolicKernel(2.0, "dirichlet")
    >>> float(k(1.0, 1.0))              # 2 k(z, z) = -r z
    -1.0
    """

    def __init__(self, r, boundary0, inverse=False):
        if boundary0 not in ("dirichlet", "neumann"):
            raise SbcontrolError(f"boundary0 must be 'dirichlet' or 'neumann', got {boundary0!r}")
        self.r = float(r)
        self.boundary0 = boundary0
        self.inverse = bool(inverse)
        self._s = -self.r if inverse else self.r   # argument scale of g

    def __call__(self, z, zeta):
        """k(z, ζ) for 0 <= ζ <= z <= 1 (broadcasting)."""
        z, zeta = np.broadcast_arrays(np.asarray(z, float), np.asarray(zeta, float))
        g = bessel_g(self._s * (z * z - zeta * zeta))
        front = zeta if self.boundary0 == "dirichlet" else z
        return -self.r * front * g                       # (A.21b) / (3.11b)

    def dz(self, z, zeta):
        """∂k/∂z (z, ζ).

        Parameters
        ----------
        z, zeta : float or array_like
            0 <= ζ <= z <= 1, broadcast together.

        Returns
        -------
        float ndarray
        """
        z, zeta = np.broadcast_arrays(np.asarray(z, float), np.asarray(zeta, float))
        a = self._s * (z * z - zeta * zeta)
        gp = bessel_g_prime(a) * 2.0 * self._s * z
        if self.boundary0 == "dirichlet":
            return -self.r * zeta * gp
        return -self.r * (bessel_g(a) + z * gp)

    def dzeta(self, z, zeta):
        """∂k/∂ζ (z, ζ).

        Parameters
        ----------
        z, zeta : float or array_like
            0 <= ζ <= z <= 1, broadcast together.

        Returns
        -------
        float ndarray
        """
        z, zeta = np.broadcast_arrays(np.asarray(z, float), np.asarray(zeta, float))
        a = self._s * (z * z - zeta * zeta)
        gp = bessel_g_prime(a) * (-2.0 * self._s * zeta)
        if self.boundary0 == "dirichlet":
            return -self.r * (bessel_g(a) + zeta * gp)
        return -self.r * z * gp

    def series(self, z, zeta, terms=60):
        """The kernel as the series (A.9)/(A.22) of a_k (A.8a)/(A.20a) (for checks).

        Parameters
        ----------
        z, zeta : float or array_like
            Broadcast together.
        terms : int
            Number of series terms summed.

        Returns
        -------
        float ndarray
        """
        z, zeta = np.broadcast_arrays(np.asarray(z, float), np.asarray(zeta, float))
        q = self._s * (z * z - zeta * zeta) / 4.0
        total = np.zeros_like(z)
        term = np.full_like(z, 0.5)            # (q^k) / (2 k! (k+1)!) at k = 0
        for k in range(terms):
            total = total + term
            term = term * q / ((k + 1) * (k + 2))
        front = zeta if self.boundary0 == "dirichlet" else z
        return -self.r * front * total


def volterra_integral(kernel, x, z, order=48):
    """∫_0^z kernel(z, ζ) x(ζ) dζ for a callable ``x`` by Gauss–Legendre (per z).

    Parameters
    ----------
    kernel : callable
        ``kernel(z, zeta)`` broadcasting, e.g. a :class:`ParabolicKernel`.
    x : callable
        Vectorised profile x(ζ).
    z : float or array_like
        Upper limits.
    order : int
        Gauss–Legendre points per integral.

    Returns
    -------
    (n_z,) float ndarray
        One integral per entry of ``z`` (a scalar z gives shape (1,)).
    """
    z = np.atleast_1d(np.asarray(z, dtype=float))
    nodes, weights = np.polynomial.legendre.leggauss(order)
    zeta = 0.5 * z[:, None] * (nodes[None, :] + 1.0)
    vals = kernel(z[:, None], zeta) * x(zeta)
    return 0.5 * z * (vals @ weights)


Kernel = ParabolicKernel     # the former name (one release)
