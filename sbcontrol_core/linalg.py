"""Hot-path linear algebra that does not go through BLAS.

``matvec`` is one compiled loop: single-threaded, with a summation order fixed
at compile time.  Both properties matter inside a controller step evaluated
thousands of times per second:

* OpenBLAS threads a large ``A @ x``; on a loaded 2-core machine its spinning
  threads made one hyperbolic controller evaluation ~10x slower (6.7 ms instead
  of 0.6 ms) unless ``OPENBLAS_NUM_THREADS=1`` was set before numpy was imported;
* BLAS kernels may round differently with the memory alignment of the operands,
  so two identical evaluations (in-process vs inside an FMU) could differ in the
  last bits, which an ill-conditioned series (parabolic, t = 0) amplifies.

(Reassociation is allowed so that LLVM vectorises the dot products; the order it
picks is part of the compiled code, hence the same for every call.)
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["matvec", "all_finite", "RowBands", "row_bands"]


@njit(cache=True, fastmath={"reassoc", "contract"})
def _matvec(A, x, out):
    n, m = A.shape
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit(cache=True, fastmath={"reassoc", "contract"})
def _matvec_bands(A, lo, hi, x, out):
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(lo[i], hi[i]):
            s += A[i, j] * x[j]
        out[i] = s
    return out


class RowBands:
    """A matrix whose rows are zero outside one contiguous column range each (a sampling
    matrix: every sample reads a few neighbouring nodes), for :func:`matvec`.

    Attributes
    ----------
    A : (n, m) C-contiguous float64 array (the full matrix)
    lo, hi : (n,) int64 arrays, row i is zero outside columns lo[i]:hi[i]
    shape : (n, m)

    Parameters
    ----------
    A : (n, m) array_like
        Copied to a C-contiguous float64 array when it is not one; a row of zeros gets
        the empty band 0:0.

    Examples
    --------
    >>> B = RowBands([[1.0, 2.0, 0.0], [0.0, 0.0, 3.0]])
    >>> B.lo, B.hi, B.fill
    (array([0, 2]), array([2, 3]), 0.5)
    """

    def __init__(self, A):
        A = np.ascontiguousarray(A, dtype=float)
        nz = A != 0.0
        rows = nz.any(axis=1)
        self.lo = np.where(rows, np.argmax(nz, axis=1), 0).astype(np.int64)
        self.hi = np.where(rows, A.shape[1] - np.argmax(nz[:, ::-1], axis=1), 0).astype(np.int64)
        self.A, self.shape = A, A.shape

    @property
    def fill(self):
        """Fraction of the entries inside the bands."""
        return float((self.hi - self.lo).sum()) / max(1, self.A.size)

    def toarray(self):
        """The full matrix.

        Returns
        -------
        (n, m) float64 ndarray
            :attr:`A` itself (not a copy).
        """
        return self.A


def row_bands(A, max_fill=0.25):
    """``RowBands(A)`` when its bands hold at most ``max_fill`` of the entries (so that
    :func:`matvec` skips the rest), else ``A`` itself (C-contiguous).

    Parameters
    ----------
    A : (n, m) array_like
    max_fill : float
        Largest fraction of the entries inside the bands for which the bands pay.

    Returns
    -------
    RowBands or (n, m) float64 ndarray
    """
    B = RowBands(A)
    return B if B.fill <= max_fill else B.A


def matvec(A, x):
    """A @ x for a C-contiguous float64 matrix A (n, m) or :class:`RowBands`, and a
    float64 vector x (m,); shape (n,).

    Parameters
    ----------
    A : (n, m) float64 ndarray or RowBands
        C-contiguous; not checked (numba's dispatch rejects other dtypes and ranks).  A
        :class:`RowBands` sums only the columns inside each row's band.
    x : (m,) float64 ndarray

    Returns
    -------
    (n,) float64 ndarray
        Summation order fixed at compile time: the same for every call (no BLAS).

    Examples
    --------
    >>> matvec(np.eye(2), np.array([1.0, 2.0]))
    array([1., 2.])
    """
    if isinstance(A, RowBands):
        return _matvec_bands(A.A, A.lo, A.hi, x, np.empty(A.shape[0]))
    return _matvec(A, x, np.empty(A.shape[0]))


@njit(cache=True)
def all_finite(x):
    """``np.isfinite(x).all()`` for a float64 array in one compiled call (~4x cheaper for
    the few values an FMU call checks at every step).

    Parameters
    ----------
    x : float64 ndarray

    Returns
    -------
    bool
    """
    for v in x.flat:
        if not np.isfinite(v):
            return False
    return True
