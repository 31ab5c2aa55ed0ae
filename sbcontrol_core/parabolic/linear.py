"""The linear case w' = F w + b y, κ = kᵀ w: explicit backstepping formulas.

Solution of the Cauchy problem (CSL (25)-(26); thesis (3.24)-(3.26)):

    Dirichlet at z = 0:  χ(z) = nᵀ(z) w + ∫_0^z nᵀ(z-ζ) b x̄(ζ) dζ,
                         n'' = nF, n(0) = 0, n'(0) = kᵀ                 (26)
    Neumann   at z = 0:  χ(z) = nᵀ(z) w + ∫_0^z mᵀ(z-ζ) b x̄(ζ) dζ,
                         n'' = nF, n(0) = kᵀ, n'(0) = 0, m = ∫n         (3.25)-(3.26)

and the inverse transformation (thesis (3.28)-(3.30); the Dirichlet analogue
with odd initial data):

    x̄(z) = x̌(z) + ñᵀ(z) w + ∫_0^z p̃ᵀ(z-ζ) b x̌(ζ) dζ,   ñ'' = ñ F̃,  F̃ = F + b kᵀ,

with p̃ = ñ (Dirichlet) or m̃ = ∫ñ (Neumann).  n, n', m are computed exactly
from one matrix exponential of the first-order system d/dz [m; n; n'] =
[[0, I, 0], [0, 0, I], [0, Fᵀ, 0]] [m; n; n'].
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ..base import DEFAULT_M, Controller, SbcontrolError, as_finite_vector, check_finite
from .controller import SampledTransformation
from .system import ParabolicSystem

__all__ = ["gain_profiles", "LinearBacksteppingController", "LinearTransformation"]


def gain_profiles(F, k, boundary0, z):
    """n(z), n'(z), m(z) (each (len(z), n_w)) of (26) / (3.25)-(3.26).

    Parameters
    ----------
    F : (n_w, n_w) array_like
        ODE matrix of w' = F w + b y.
    k : (n_w,) array_like
        ODE feedback gain, κ = kᵀ w.
    boundary0 : {'dirichlet', 'neumann'}
        Boundary condition at z = 0 (any other value is taken as Neumann).
    z : float or array_like
        Points (one matrix exponential each).

    Returns
    -------
    n, dn, m : (len(z), n_w) float ndarray
        n(z), n'(z) and m(z) = ∫_0^z n.

    Raises
    ------
    SbcontrolError
        F is not n_w x n_w with n_w = len(k).
    """
    F = np.atleast_2d(np.asarray(F, dtype=float))
    k = np.asarray(k, dtype=float).reshape(-1)
    n = k.size
    if F.shape != (n, n):
        raise SbcontrolError(f"F must be {n}x{n} to match k, got {F.shape}")
    A = np.zeros((3 * n, 3 * n))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, 2 * n:] = np.eye(n)
    A[2 * n:, n:2 * n] = F.T
    X0 = np.zeros(3 * n)
    if boundary0 == "dirichlet":
        X0[2 * n:] = k          # n(0) = 0, n'(0) = k
    else:
        X0[n:2 * n] = k         # n(0) = k, n'(0) = 0
    z = np.atleast_1d(np.asarray(z, dtype=float))
    X = np.array([expm(A * zz) @ X0 for zz in z])
    return X[:, n:2 * n], X[:, 2 * n:], X[:, :n]


def _check_linear(system, F, b, k):
    F = np.atleast_2d(np.asarray(F, dtype=float))
    b = as_finite_vector("b", b, system.n_w)
    k = as_finite_vector("k", k, system.n_w)
    if F.shape != (system.n_w, system.n_w) or not np.all(np.isfinite(F)):
        raise SbcontrolError(f"F must be a finite {system.n_w}x{system.n_w} matrix, got {F.shape}")
    return F, b, k


class LinearBacksteppingController(Controller):
    """Explicit backstepping controller of the linear cascade, from samples.

    u = ∫_0^1 k(1,ζ) x dζ + nᵀ(1) w + ∫_0^1 p(1-ζ) x̄(ζ) dζ  (Dirichlet actuation),
    with p = nᵀb (Dirichlet at z = 0) or mᵀb (Neumann).  For Neumann actuation
    the Robin target law (3.15) is used as in :class:`ParabolicController`.
    A static feedback: u = K_w w + K_x x with precomputed gains.

    Parameters
    ----------
    system : ParabolicSystem
        Its f must be the linear w' = F w + b y (not checked).
    F : (n_w, n_w) array_like
    b, k : (n_w,) array_like
        Input vector of the ODE and feedback gain κ = kᵀ w.
    M : int
        The controller sees the PDE at z_j = j/M.
    gamma : float
        Robin coefficient of the target law (Neumann actuation only).

    Raises
    ------
    SbcontrolError
        ``system`` not a ParabolicSystem, or F, b, k of the wrong shape or not finite.
    """

    def __init__(self, system, F, b, k, M=DEFAULT_M, gamma=1.0):
        if not isinstance(system, ParabolicSystem):
            raise SbcontrolError("system must be a ParabolicSystem")
        F, b, k = _check_linear(system, F, b, k)
        self.system, self.M, self.n_u, self.gamma = system, int(M), 1, float(gamma)
        self._state_attrs = ()
        tr = SampledTransformation(system.r, system.boundary0, self.M)
        n1, dn1, _ = gain_profiles(F, k, system.boundary0, [1.0])

        def p(s, derivative=False):
            nn, dn, mm = gain_profiles(F, k, system.boundary0, np.ravel(s))
            if system.boundary0 == "dirichlet":
                prof = dn if derivative else nn
            else:
                prof = nn if derivative else mm
            return (prof @ b).reshape(np.shape(s))

        chi_x = tr.quadrature.weights(lambda zeta: p(1.0 - zeta)) @ tr.T       # ∫ p(1-ζ) x̄
        if system.actuation == "dirichlet":
            self.K_w = n1[0]
            self.K_x = tr.integral + chi_x
        else:
            # χ_z(1) = n'(1) w + ∫ p'(1-ζ) x̄ dζ + p(0) x̄(1)
            p0 = float(p(np.array([0.0]))[0])
            dchi_x = tr.quadrature.weights(lambda zeta: p(1.0 - zeta, True)) @ tr.T \
                + p0 * tr.T[-1]
            boundary = tr.integral_dz + tr.k11 * np.eye(self.M + 1)[-1]
            self.K_w = dn1[0] + self.gamma * n1[0]
            self.K_x = boundary + dchi_x - self.gamma * (tr.T[-1] - chi_x)

    def control(self, t, w, x):
        """u = K_w w + K_x x.

        Parameters
        ----------
        t : float
            Sample instant (s); unused (static feedback).
        w : (n_w,) array_like
        x : (M + 1,) or (1, M + 1) array_like
            PDE samples at z_j = j/M.

        Returns
        -------
        (1,) float ndarray

        Raises
        ------
        SbcontrolError
            Wrong sizes or non-finite values.
        """
        w = as_finite_vector("w", w, self.system.n_w)
        x = check_finite("x", x).reshape(-1)
        if x.size != self.M + 1:
            raise SbcontrolError(f"x must hold the M+1={self.M + 1} samples, got {x.size}")
        return np.array([self.K_w @ w + self.K_x @ x])


class LinearTransformation:
    """Forward (3.27)/(27) and inverse (3.28)-(3.30) transformations, x̄ <-> x̌.

    Acts on callables of z (exact quadrature by Gauss–Legendre); with the
    preliminary kernel this gives the full maps x <-> x̌.

    Parameters
    ----------
    system : ParabolicSystem
    F : (n_w, n_w) array_like
    b, k : (n_w,) array_like
    order : int
        Gauss–Legendre points per integral.

    Raises
    ------
    SbcontrolError
        F, b, k of the wrong shape or not finite.
    """

    def __init__(self, system, F, b, k, order=64):
        F, b, k = _check_linear(system, F, b, k)
        self.system, self.F, self.b, self.k = system, F, b, k
        self.order = order
        self.Ft = F + np.outer(b, k)

    def _profile(self, F, s, which):
        nn, dn, mm = gain_profiles(F, self.k, self.system.boundary0, np.ravel(s))
        if which == "n":
            return nn
        return nn if self.system.boundary0 == "dirichlet" else mm

    def _apply(self, F, sign, w, xfun, z):
        z = np.atleast_1d(np.asarray(z, dtype=float))
        nodes, weights = np.polynomial.legendre.leggauss(self.order)
        out = np.empty_like(z)
        for i, zz in enumerate(z):
            zeta = 0.5 * zz * (nodes + 1.0)
            prof = self._profile(F, zz - zeta, "p") @ self.b
            integral = 0.5 * zz * np.sum(weights * prof * xfun(zeta))
            nz = self._profile(F, [zz], "n")[0]
            out[i] = xfun(np.array([zz]))[0] + sign * (nz @ w + integral)
        return out

    def forward(self, w, xbar, z):
        """x̌(z) = x̄(z) - nᵀ(z) w - ∫_0^z pᵀ(z-ζ) b x̄(ζ) dζ  (27)/(3.27).

        Parameters
        ----------
        w : (n_w,) array_like
        xbar : callable
            Vectorised x̄(ζ).
        z : float or array_like

        Returns
        -------
        (n_z,) float ndarray
        """
        return self._apply(self.F, -1.0, np.asarray(w, float), xbar, z)

    def inverse(self, w, xcheck, z):
        """x̄(z) = x̌(z) + ñᵀ(z) w + ∫_0^z p̃ᵀ(z-ζ) b x̌(ζ) dζ  (3.28)-(3.30).

        Parameters
        ----------
        w : (n_w,) array_like
        xcheck : callable
            Vectorised x̌(ζ).
        z : float or array_like

        Returns
        -------
        (n_z,) float ndarray
        """
        return self._apply(self.Ft, +1.0, np.asarray(w, float), xcheck, z)
