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

__all__ = ["matvec", "all_finite"]


@njit(cache=True, fastmath={"reassoc", "contract"})
def _matvec(A, x, out):
    n, m = A.shape
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += A[i, j] * x[j]
        out[i] = s
    return out


def matvec(A, x):
    """A @ x for a C-contiguous float64 matrix A (n, m) and a float64 vector x (m,)."""
    return _matvec(A, x, np.empty(A.shape[0]))


@njit(cache=True)
def all_finite(x):
    """``np.isfinite(x).all()`` for a float64 array in one compiled call (~4x cheaper for
    the few values an FMU call checks at every step)."""
    for v in x.flat:
        if not np.isfinite(v):
            return False
    return True
