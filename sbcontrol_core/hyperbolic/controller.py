"""Solution-based (tracking) state feedback for class (2.1), thesis Sec. 2.2-2.3.

    u(t) = chi~_-(1, t) - Q1 x_+(1, t) + int_0^1 E_-^T K(1, z) x(z, t) dz        (2.21)

with chi~_-(1, t) from (2.25), obtained by solving the prediction problem (2.33) online
(:mod:`.predictor`).  Everything that is linear in the sampled PDE state -- the backstepping
transformation (2.9) evaluated at the predictor's tau nodes z = psi_i(tau_k), the kernel
integral of (2.21) and Q1 x_+(1) -- is one dense matrix precomputed at construction.

Anti-aliasing: the predictor does not point-sample x~_-,i at psi_i(tau_k); it averages
x~_-,i(psi_i(.), t) over the tau-cell around tau_k (Gauss-Legendre).  Point sampling a state
that is resolved more finely than the tau grid lets an oscillation of period dtau (in
travel time) alias to a constant and destabilises the loop; the average removes it while
keeping second order (the cell average differs from the point value by O(dtau^2)).
The same aliasing happens one level earlier if the M+1 samples the controller receives
are *point* samples of a plant resolved more finely than 1/M: then no controller-side
averaging can help (measured: automatica2023 with M = 30 point samples diverges).  The
samples must either resolve the plant (M >= its grid) or be cell averages over the sample
cells, as delivered by ``HyperbolicPlant(..., sensor_average=True)`` (default in the
automatica2023 example; stable and accurate down to M = 30).
"""
from __future__ import annotations

import numpy as np

from ..base import (Controller, SbcontrolError, as_finite_vector, check_finite, check_positive,
                    flush_tiny)
from ..linalg import matvec
from .predictor import make_predictor, tau_grid

__all__ = ["HyperbolicController", "SolutionBasedController", "pl_hat_weights"]


def pl_hat_weights(b, v, M):
    """Weights w_m = int K(zeta) l_m(zeta) dzeta for a piecewise-linear K and hats l_m.

    Parameters
    ----------
    b : (L,) ascending breakpoints of K (a repeated breakpoint is a jump)
    v : (L,) values of K at the breakpoints (one-sided at a jump)
    M : int
        Hats l_m on the sample grid z_m = m/M, m = 0..M.

    Returns
    -------
    (M+1,) array; the integral runs over [b[0], b[-1]] (exact: Simpson on every
    sub-interval where both factors are linear).
    """
    b = np.asarray(b, float)
    v = np.asarray(v, float)
    w = np.zeros(M + 1)
    if b.size < 2 or b[-1] <= b[0]:
        return w
    grid = np.arange(M + 1) / M
    inner = grid[(grid > b[0]) & (grid < b[-1])]
    pts = np.unique(np.concatenate([b, inner]))
    a, e = pts[:-1], pts[1:]
    keep = e > a
    a, e = a[keep], e[keep]
    mid = 0.5 * (a + e)
    s = np.clip(np.searchsorted(b, mid, side="right") - 1, 0, b.size - 2)
    bl, br, vl, vr = b[s], b[s + 1], v[s], v[s + 1]
    slope = (vr - vl) / (br - bl)
    Ka, Km, Ke = vl + slope * (a - bl), vl + slope * (mid - bl), vl + slope * (e - bl)
    m0 = np.clip(np.floor(mid * M).astype(int), 0, M - 1)
    la = a * M - m0
    lm = mid * M - m0
    le = e * M - m0
    L = (e - a) / 6.0
    np.add.at(w, m0, L * (Ka * (1 - la) + 4 * Km * (1 - lm) + Ke * (1 - le)))
    np.add.at(w, m0 + 1, L * (Ka * la + 4 * Km * lm + Ke * le))
    return w


def _hat_matrix(z, M):
    """Linear interpolation matrix from samples at m/M to the points z, shape (len(z), M+1)."""
    z = np.clip(np.asarray(z, float), 0.0, 1.0)
    m0 = np.clip(np.floor(z * M).astype(int), 0, M - 1)
    t = z * M - m0
    H = np.zeros((z.size, M + 1))
    H[np.arange(z.size), m0] = 1 - t
    H[np.arange(z.size), m0 + 1] += t
    return H


def _c_reads_xm0(system):
    """Whether the predictor must treat c as a function of x_-(0): the system says so, or
    c(w, x_-(0), d) changes with x_-(0) at a probe point although it says not."""
    if system.c_depends_on_xm0:
        return True
    w = np.full(system.n_w, 0.1)
    d = np.zeros(system.n_d)
    try:
        a = np.asarray(system.c(w, np.zeros(system.n_minus), d), dtype=float)
        b = np.asarray(system.c(w, np.full(system.n_minus, 0.37), d), dtype=float)
    except Exception:  # noqa: BLE001 - the general path then reports nothing new
        return True
    return not np.array_equal(a, b)


class HyperbolicController(Controller):
    """Minimum-time (thesis) or cascaded (paper) solution-based controller.

    Parameters
    ----------
    system : HyperbolicSystem
    kappa : callable
        ``kappa(t, w)`` -> (n_-,), the (tracking) feedback of Assumption 2.2.
    M : int
        The controller receives x at z_j = j/M, j = 0..M (shape (n, M+1)).
    kernel : BacksteppingKernel, optional
        Rows 1..n_- of the kernel (2.10) of ``system``; default
        ``load_or_solve_kernel(system, KERNEL_N)`` (disk cache, else a solve of ~1.5 s).
    dtau : float
        Nominal predictor step (s); the tau grid has a node at every Delta_i^-.
    cascaded : bool
        Paper variant (Automatica 2023 (15), convergence after sum_i Delta_i^-) instead of
        the thesis' minimum-time variant (Remark 2.3, convergence after Delta_{n-}^-).
    average : bool
        Cell-average the state over the tau cells (anti-aliasing, default) or point-sample.
    tag : str, optional
        Unique name enabling numba's disk cache of the compiled predictor.
    d : array_like (n_d,), optional
        Constant disturbance used in the prediction (default zero).
    n_gauss : int
        Gauss-Legendre points per tau cell for the averaging.
    scheme : {"heun", "euler"}
        Predictor discretisation: Heun + trapezoid (second order, default) or the paper's
        explicit Euler + rectangle rule (first order, for comparison).

    Raises
    ------
    SbcontrolError
        kappa not callable, M < 2, dtau not positive, the cascaded variant for a c
        depending on x_-(0), a kernel of other dimensions, an unknown scheme or d of the
        wrong size.
    KernelError
        No kernel given and its solve failed.
    """

    _state_attrs = ()

    def __init__(self, system, kappa, M, kernel=None, dtau=2e-3, cascaded=False, average=True,
                 tag=None, d=None, n_gauss=6, scheme="heun"):
        if not callable(kappa):
            raise SbcontrolError("kappa must be a callable kappa(t, w) -> (n_-,)")
        if kernel is None:
            from .kernel import KERNEL_N, load_or_solve_kernel
            kernel = load_or_solve_kernel(system, KERNEL_N)
        self.system = system
        self.kernel = kernel
        self.M = int(M)
        if self.M < 2:
            raise SbcontrolError(f"M must be >= 2, got {M}")
        self.n_u = system.n_minus
        self.dtau = check_positive("dtau", dtau)
        self.cascaded = bool(cascaded)
        if self.cascaded and system.c_depends_on_xm0:
            raise SbcontrolError("the cascaded variant needs c independent of x_-(0) (paper class); "
                                 "construct the system with c_depends_on_xm0=False")
        if kernel.n != system.n or kernel.n_minus != system.n_minus:
            raise SbcontrolError("kernel does not match the system dimensions")
        self.average = bool(average)
        if scheme not in ("heun", "euler"):
            raise SbcontrolError(f"scheme must be 'heun' or 'euler', got {scheme!r}")
        self.scheme = scheme
        self._euler = scheme == "euler"
        self.kappa = kappa
        self.d = np.zeros(system.n_d) if d is None else as_finite_vector("d", d, system.n_d)
        self.taus, self.kI = tau_grid(system.Delta_minus, self.dtau)
        # the held disturbance and a zero kappa offset on the tau nodes (predictor arguments)
        self._D = np.ascontiguousarray(np.tile(self.d, (self.taus.size, 1)))
        self._QT = np.zeros((self.taus.size, system.n_minus))
        self._predict = make_predictor(system.f, system.c, kappa, tag,
                                       c_uses_xm0=_c_reads_xm0(system))
        self._build_linear_maps(n_gauss)
        self._build_coupling()
        # compile / load the numba predictor now, not inside the first control step
        try:
            self.control(0.0, np.zeros(system.n_w), np.zeros((system.n, self.M + 1)))
        except SbcontrolError:
            pass

    # ------------------------------------------------------------------ precomputation
    def _build_linear_maps(self, n_gauss):
        s, ker, M = self.system, self.kernel, self.M
        n, nm, N = s.n, s.n_minus, ker.N
        nc = n * (M + 1)
        # integral part of (2.9) on the kernel grid: I[i, p] . X = int_0^{z_p} K_i.(z_p, .) x
        I = np.zeros((nm, N + 1, nc))
        for i in range(nm):
            for p in range(1, N + 1):
                for j in range(n):
                    b, v = ker.column_pieces(s, p, i, j)
                    I[i, p, j * (M + 1):(j + 1) * (M + 1)] = pl_hat_weights(b, v, M)
        self._I_grid = I
        T = self.taus.size - 1
        Sin = np.zeros((nm, T + 1, nc))
        xg, wg = np.polynomial.legendre.leggauss(n_gauss)
        for i in range(nm):
            kk = self.kI[i]
            for k in range(kk + 1):
                tk = self.taus[k]
                if self.average and 0 < k < kk:
                    hw = 0.5 * min(tk - self.taus[k - 1], self.taus[k + 1] - tk)
                    tq = tk + hw * xg
                    wq = 0.5 * wg
                else:
                    tq = np.array([tk])
                    wq = np.ones(1)
                zq = np.clip(s.psi(i, tq), 0.0, 1.0)
                if k == 0:
                    zq[:] = 0.0
                if k == kk:
                    zq[:] = 1.0
                # x~_i(z) = x_i(z) - int_0^z K_i. x  (2.9), averaged with weights wq
                row = np.zeros(nc)
                row[i * (M + 1):(i + 1) * (M + 1)] = wq @ _hat_matrix(zq, M)
                Pz = np.zeros((zq.size, N + 1))
                pos = np.clip(np.floor(zq * N).astype(int), 0, N - 1)
                tt = zq * N - pos
                Pz[np.arange(zq.size), pos] = 1 - tt
                Pz[np.arange(zq.size), pos + 1] += tt
                row -= (wq @ Pz) @ I[i]
                Sin[i, k] = row
        self._Sin = np.ascontiguousarray(Sin.reshape(nm * (T + 1), nc))
        # (2.21): -Q1 x_+(1) + int_0^1 E_-^T K(1, z) x(z) dz
        R = I[:, N, :].copy()
        for i in range(nm):
            for l in range(s.n_plus):
                R[i, (nm + l) * (M + 1) + M] -= s.Q1[i, l]
        self._R = np.ascontiguousarray(R)

    def _build_coupling(self):
        s, ker = self.system, self.kernel
        nm, npl, N = s.n_minus, s.n_plus, ker.N
        T = self.taus.size - 1
        zg = np.arange(N + 1) / N
        A0P = np.zeros((nm, T + 1, T + 1, nm))
        HP = np.zeros((nm, T + 1, T + 1, npl))
        diff = self.taus[:, None] - self.taus[None, :]          # tau_k - tau_m
        for i in range(nm):
            arg = np.clip(diff, 0.0, s.Delta_minus[i])
            z = np.clip(s.psi(i, arg), 0.0, 1.0)
            z[diff < 0] = 0.0
            for j in range(nm):
                A0P[i, :, :, j] = np.interp(z, zg, ker.A0[:, i, j])
            for j in range(npl):
                HP[i, :, :, j] = np.interp(z, zg, ker.H[:, i, j])
            lower = np.tril(np.ones((T + 1, T + 1), bool))
            A0P[i][~lower] = 0.0
            HP[i][~lower] = 0.0
        self._A0P = A0P
        self._HP = HP

    # ------------------------------------------------------------------ evaluation
    def control(self, t, w, x):
        """u(t) of (2.21): the predicted chi~_-(1, t), -Q1 x_+(1, t) and the kernel integral.

        Parameters
        ----------
        t : float
            Sample instant (s), finite.
        w : (n_w,) array_like
            ODE state.
        x : (n, M + 1) array_like
            PDE samples at z_j = j/M.

        Returns
        -------
        (n_-,) float ndarray

        Raises
        ------
        SbcontrolError
            t not finite, w or x of the wrong shape or not finite.
        """
        s = self.system
        t = float(t)
        if not np.isfinite(t):
            raise SbcontrolError(f"t must be finite, got {t}")
        w = as_finite_vector("w", w, s.n_w)
        x = check_finite("x", x)
        if x.shape != (s.n, self.M + 1):
            raise SbcontrolError(f"x must have shape (n, M+1) = {(s.n, self.M + 1)}, got {x.shape}")
        X = flush_tiny(np.array(x, dtype=float).ravel())
        w = flush_tiny(w.copy())
        xin = matvec(self._Sin, X).reshape(s.n_minus, -1)
        chi1, _, _ = self._predict(t, w, xin, self.taus, self.kI, self._A0P, self._HP, self._D,
                                   self._QT, self.cascaded, self._euler)
        return chi1 + matvec(self._R, X)

    def prediction(self, t, w, x):
        """Predicted (w_p(tau_k; t), x~_-(0, t + tau_k)) on the tau nodes (for diagnostics).

        Parameters
        ----------
        t : float
            Sample instant (s).
        w : (n_w,) array_like
        x : (n, M + 1) array_like
            PDE samples at z_j = j/M.

        Returns
        -------
        taus : (T + 1,) float ndarray
            tau nodes (s), a copy.
        W : (T + 1, n_w) float ndarray
            w_p(tau_k; t).
        XL : (T + 1, n_-) float ndarray
            x~_-(0, t + tau_k) (left limits at the branch switches).

        Raises
        ------
        SbcontrolError
            w or x not finite or w of the wrong size.
        """
        X = np.ascontiguousarray(check_finite("x", x)).ravel()
        xin = matvec(self._Sin, X).reshape(self.system.n_minus, -1)
        _, W, XL = self._predict(float(t), as_finite_vector("w", w, self.system.n_w), xin, self.taus,
                                 self.kI, self._A0P, self._HP, self._D, self._QT, self.cascaded,
                                 self._euler)
        return self.taus.copy(), W, XL

    def transform(self, x):
        """x~_- = T_b[x]_- (2.9) on the kernel grid z_p = p/N from samples x (n, M+1).

        Parameters
        ----------
        x : (n, M + 1) array_like
            PDE samples at z_j = j/M.

        Returns
        -------
        (n_-, N + 1) float ndarray

        Raises
        ------
        SbcontrolError
            x not finite.
        """
        X = check_finite("x", x).ravel()
        s, N, M = self.system, self.kernel.N, self.M
        zg = np.arange(N + 1) / N
        out = np.empty((s.n_minus, N + 1))
        for i in range(s.n_minus):
            out[i] = _hat_matrix(zg, M) @ x[i] - self._I_grid[i] @ X
        return out


SolutionBasedController = HyperbolicController  # the former name (one release)
