"""Linear maps on the M + 1 samples x(z_j), z_j = j / M, seen by the controller.

* :class:`SampleQuadrature` — weights for ∫_a^b K(ζ) x(ζ) dζ from the samples:
  x is replaced by its interpolating spline (degree 5, O(h^6)) and the product
  integrated by Gauss–Legendre on each cell.  Everything is computed offline;
  online the integral is one dot product.
* :class:`FlatCoordinateFit` — the flat coordinates (CSL (16), thesis (3.43)):
  x̄(z) ≈ Σ_{k<K} z^{2k+1}/(2k+1)! y_k (Dirichlet at z = 0, odd powers) or
  Σ z^{2k}/(2k)! y_k (Neumann, even powers).

  The paper's recipe (35)–(36) interpolates with N = M terms through the
  odd Vandermonde matrix; its condition number is ~1e17 already at N = 20 and
  the Cauchy problem then amplifies the plant's own discretisation error to
  |u| ~ 1e13.  Instead we fit K << M terms by least squares in the odd (even)
  Chebyshev basis T_{2k+1}(z) (T_{2k}(z)) on [0, 1] — the restriction of an
  odd (even) basis on [-1, 1], condition ~ 1–10 — and convert the fitted
  polynomial to monomial coefficients exactly.  See README for the measured
  accuracy / stability trade-off of K against the series length.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import chebyshev as C
from scipy.interpolate import make_interp_spline

from ..base import SbcontrolError

__all__ = ["SampleQuadrature", "FlatCoordinateFit", "sample_grid"]


def sample_grid(M):
    """z_j = j / M, j = 0..M.

    Parameters
    ----------
    M : int
        Sample count, >= 2.

    Returns
    -------
    (M + 1,) float ndarray

    Raises
    ------
    SbcontrolError
        M not an integer >= 2.

    Examples
    --------
    >>> sample_grid(4)
    array([0.  , 0.25, 0.5 , 0.75, 1.  ])
    """
    if int(M) != M or M < 2:
        raise SbcontrolError(f"M must be an integer >= 2, got {M!r}")
    return np.arange(int(M) + 1) / int(M)


class SampleQuadrature:
    """Quadrature weights acting on uniform samples.

    Parameters
    ----------
    M : int
        Samples at z_j = j / M.
    degree : int
        Spline degree of the interpolant of the samples (odd, <= M).
    gauss : int
        Gauss–Legendre points per cell.

    Raises
    ------
    SbcontrolError
        M not an integer >= 2.

    Examples
    --------
    >>> q = SampleQuadrature(10)
    >>> round(float(q.weights(lambda zeta: 1.0 + 0 * zeta) @ q.z ** 2), 12)   # ∫_0^1 z² dz
    0.333333333333
    """

    def __init__(self, M, degree=5, gauss=8):
        self.z = sample_grid(M)
        self.M = int(M)
        degree = min(int(degree), self.M - (1 - self.M % 2))
        if degree % 2 == 0:
            degree -= 1
        nodes, weights = np.polynomial.legendre.leggauss(gauss)
        h = 1.0 / self.M
        # Gauss points of every cell [z_i, z_{i+1}]
        self._zeta = (self.z[:-1, None] + 0.5 * h * (nodes[None, :] + 1.0))   # (M, gauss)
        self._w = np.broadcast_to(0.5 * h * weights, self._zeta.shape)
        spline = make_interp_spline(self.z, np.eye(self.M + 1), k=degree)
        # basis[c, g, :] = value at Gauss point g of cell c of the spline through e_l
        self._basis = spline(self._zeta.ravel()).reshape(self.M, gauss, self.M + 1)

    def weights(self, K, upper_index=None):
        """Row q with q @ x ≈ ∫_0^{z_upper} K(ζ) x(ζ) dζ; K a callable of ζ.

        Parameters
        ----------
        K : callable
            Vectorised K(ζ), called on an array of Gauss points.
        upper_index : int, optional
            Index of the upper limit z_upper (default M: z = 1).

        Returns
        -------
        (M + 1,) float ndarray
        """
        upper = self.M if upper_index is None else int(upper_index)
        if upper == 0:
            return np.zeros(self.M + 1)
        zeta = self._zeta[:upper]
        kw = np.asarray(K(zeta), dtype=float) * self._w[:upper]          # (upper, gauss)
        return np.einsum("cg,cgl->l", kw, self._basis[:upper])

    def volterra_matrix(self, kernel):
        """V with (V x)_j ≈ ∫_0^{z_j} kernel(z_j, ζ) x(ζ) dζ for every node j.

        Row j is :meth:`weights` of ``kernel(z_j, .)`` up to z_j, computed for blocks of
        rows as one matrix product (kernel values at the Gauss points of the cells below
        z_j, times the quadrature weights) @ (spline basis at those points), each block
        using only the cells below its last row: the O(M³) setup runs in BLAS (M = 1000:
        2.1-2.4x faster than row by row, measured side by side).  ``kernel`` broadcasts;
        its values above the diagonal are not used.

        Parameters
        ----------
        kernel : callable
            ``kernel(z, zeta)``, broadcasting (z a column, ζ a row).

        Returns
        -------
        (M + 1, M + 1) float ndarray
            Row 0 is zero.
        """
        M, G = self._zeta.shape
        zeta, w = self._zeta.reshape(-1), self._w.reshape(-1)            # (M G,)
        basis = self._basis.reshape(M * G, M + 1)
        cell = np.arange(M * G) // G
        V = np.zeros((M + 1, M + 1))
        for j0 in range(1, M + 1, 64):
            rows = np.arange(j0, min(j0 + 64, M + 1))
            n = rows[-1] * G                                             # cells < last row
            with np.errstate(all="ignore"):
                vals = np.asarray(kernel(self.z[rows, None], zeta[None, :n]), dtype=float)
            kw = np.where(cell[None, :n] < rows[:, None], vals, 0.0) * w[:n]
            V[rows] = kw @ basis[:n]
        return V


class FlatCoordinateFit:
    """Least-squares flat coordinates from samples of x̄ (CSL (16), thesis (3.43)).

    Parameters
    ----------
    M : int
        Samples at z_j = j / M.
    n_fit : int
        Number K of fitted flat coordinates y_0..y_{K-1}.
    odd : bool
        Odd powers (Dirichlet at z = 0) or even powers (Neumann).

    Attributes
    ----------
    matrix : (n_fit, M + 1)
        Maps the samples to the Taylor coefficients Y_k = y_k / k! of the flat
        output (y_k = d^k/dt^k of the flat output, thesis (3.41)).
    condition : float
        Condition number of the Chebyshev least-squares problem.

    Raises
    ------
    SbcontrolError
        M not an integer >= 2, ``n_fit`` not a positive integer or larger than the
        usable samples (M + 1, or M when odd).
    """

    def __init__(self, M, n_fit, odd=True):
        self.z = sample_grid(M)
        if int(n_fit) != n_fit or n_fit < 1:
            raise SbcontrolError(f"n_fit must be a positive integer, got {n_fit!r}")
        self.n_fit = int(n_fit)
        self.odd = bool(odd)
        n_eq = self.z.size - (1 if self.odd else 0)   # z = 0 carries no equation if odd
        if self.n_fit > n_eq:
            raise SbcontrolError(f"n_fit={n_fit} exceeds the {n_eq} usable samples of M={M}")
        degrees = 2 * np.arange(self.n_fit) + (1 if self.odd else 0)
        self.degrees = degrees
        V = np.stack([C.chebval(self.z, np.eye(d + 1)[d]) for d in degrees], axis=1)
        self.condition = float(np.linalg.cond(V))
        pinv = np.linalg.pinv(V)                                 # (n_fit, M+1)
        # Chebyshev -> monomial coefficients, keep the powers used
        T2P = np.zeros((self.n_fit, self.n_fit))
        for col, d in enumerate(degrees):
            mono = np.zeros(degrees[-1] + 1)
            mono[: d + 1] = C.cheb2poly(np.eye(d + 1)[d])
            T2P[:, col] = mono[degrees]
        mono_matrix = T2P @ pinv                                 # monomial coefficients a_k
        # a_k = y_k / (2k+1)!  (odd) or y_k / (2k)! (even);  Y_k = y_k / k!
        scale = np.array([math.factorial(int(d)) / math.factorial(k)
                          for k, d in enumerate(degrees)])
        self.matrix = scale[:, None] * mono_matrix
        self.monomial_matrix = mono_matrix

    def flat_coordinates(self, xbar):
        """Flat coordinates y_k (time derivatives of the flat output) from samples.

        Parameters
        ----------
        xbar : (M + 1,) array_like
            Samples of x̄ at z_j = j/M.

        Returns
        -------
        (n_fit,) float ndarray
            y_0..y_{n_fit - 1}.
        """
        Y = self.matrix @ np.asarray(xbar, dtype=float)
        return Y * np.array([math.factorial(k) for k in range(self.n_fit)], dtype=float)

    def evaluate(self, xbar, z):
        """The fitted polynomial at ``z`` (for checks).

        Parameters
        ----------
        xbar : (M + 1,) array_like
            Samples of x̄ at z_j = j/M.
        z : float or array_like

        Returns
        -------
        float or ndarray
            Of the shape of ``z``.
        """
        a = self.monomial_matrix @ np.asarray(xbar, dtype=float)
        z = np.asarray(z, dtype=float)
        return sum(a[k] * z ** d for k, d in enumerate(self.degrees))
