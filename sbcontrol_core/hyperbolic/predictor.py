"""Online predictor: the GNVIDE (2.32)-(2.33) solved on a tau grid every sample.

Unknowns on the nodes tau_0 = 0 < .. < tau_T = Delta_{n-}^- (nodes placed exactly at every
Delta_i^-, where component i switches branch in (2.32)):

    w_p(tau)                       predicted ODE state (2.26), (2.33a)
    xi(tau) = x~_-(0, t + tau)     predicted boundary value (2.33b), with a left and a right
                                   limit at the branch switches tau = Delta_i^-.

Time stepping is Heun's method for (2.33a) and the trapezoidal rule for the Volterra
integrals of (2.33b), both second order; the implicit end-point terms are resolved by two
fixed-point sweeps.  The control uses (2.25) at z = 1:

    chi~_i(1, t) = kappa_i(t + Delta_i, w_p(Delta_i)) - int_0^{Delta_i} c~_i(psi_i(Delta_i - s), w_p(s), xi(s)) ds

(minimum-time variant, thesis Sec. 2.2), or the paper's cascaded decoupling (Automatica 2023,
(15), (26a), (30)) with mu_-(1, t) instead of chi~_-(1, t).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .specialise import borrow as _borrow
from .specialise import borrow_python as _identity
from .specialise import is_jitted as _is_jitted
from .specialise import specialise

__all__ = ["tau_grid", "make_predictor"]


def tau_grid(Delta, dtau):
    """Tau nodes on [0, Delta[-1]] with a node at every Delta_i; steps <= dtau.

    Parameters
    ----------
    Delta : (n_-,) array_like
        Ascending travel times Delta_i^- (s); equal neighbours share a node.
    dtau : float
        Largest step (s); each interval [Delta_{i-1}, Delta_i] is divided evenly.

    Examples
    --------
    >>> taus, kI = tau_grid([0.5, 1.0], 0.3)
    >>> taus, kI
    (array([0.  , 0.25, 0.5 , 0.75, 1.  ]), array([2, 4]))

    Returns
    -------
    taus : (T+1,) array
    kI : (n_-,) int array, index of Delta_i in ``taus``
    """
    nodes = [np.zeros(1)]
    kI = []
    prev = 0.0
    count = 0
    for D in Delta:
        L = D - prev
        if L <= 1e-14:
            kI.append(count)
            continue
        m = max(1, int(np.ceil(L / dtau - 1e-9)))
        nodes.append(prev + L * np.arange(1, m + 1) / m)
        count += m
        kI.append(count)
        prev = D
    taus = np.concatenate(nodes)
    taus[np.array(kI)] = np.asarray(Delta)
    return taus, np.array(kI, dtype=np.int64)


def _core(t, w0, xin, taus, kI, A0P, HP, D, QT, cascaded, euler):
    """Solve the prediction problem (2.33) and return the control part chi~_-(1, t).

    ``_F, _C, _KAP`` (globals bound by :func:`make_predictor`) are f(w, xm0, d),
    c(w, xm0, d) and kappa(t, w); ``_C_XM0`` (bound constant) False when c depends on w and
    d only: it is then evaluated once per stage and node (its value at the stage's w) instead
    of at every fixed-point sweep and limit, which gives the same numbers.

    Parameters
    ----------
    t : float
        Current time (s).
    w0 : (n_w,) ODE state w(t).
    xin : (n_-, T+1) x~_-,i(psi_i(tau_k), t) (cell averaged), used for tau_k <= Delta_i.
    taus : (T+1,) tau nodes; kI : (n_-,) indices of Delta_i.
    A0P, HP : (n_-, T+1, T+1, n_-), (n_-, T+1, T+1, n_+)
        a0_i(psi_i(tau_k - tau_m)) and h_i(psi_i(tau_k - tau_m)) for m <= k (2.31).
    D : (T+1, n_d) disturbance at the tau nodes, d(t + tau_k) (a held d: every row equal;
        the regulator: p(v_p(tau_k; t)), paper (27b)).
    QT : (T+1, n_-) offset added to kappa at the tau nodes (zero for the plain controller;
        the regulator: q~(v_p(tau_k; t)) of (22), so that kappa + QT is the boundary value
        k(w) + q~(v) of (29) and the cascaded branch gives M_- + P_- of (26)).
    cascaded : bool
        Paper variant (15)/(30) instead of the minimum-time variant (2.14)/(2.32).
    euler : bool
        Explicit Euler for (2.33a) and left rectangle rules for the integrals (first order,
        as in the paper's implementation) instead of Heun + trapezoid (second order).

    Returns
    -------
    chi1 : (n_-,) chi~_-(1, t) (or mu_-(1, t) for the cascaded variant)
    W : (T+1, n_w) predicted w_p(tau_k; t)
    XL : (T+1, n_-) predicted x~_-(0, t + tau_k) (left limits)
    """
    T = taus.shape[0] - 1
    nm = xin.shape[0]
    nw = w0.shape[0]
    W = np.zeros((T + 1, nw))
    XL = np.zeros((T + 1, nm))
    XR = np.zeros((T + 1, nm))
    KP = np.zeros((T + 1, nm))       # kappa(t + tau_k, w_p(tau_k))
    W[0] = w0
    for i in range(nm):
        XL[0, i] = xin[i, 0]
        XR[0, i] = xin[i, 0]
    # rows passed to f, c, kappa are copied into these buffers (a view of a row costs two
    # atomic reference-count updates)
    wk = np.zeros(nw)
    xk = np.zeros(nm)
    dk = np.zeros(D.shape[1])
    dk1 = np.zeros(D.shape[1])
    w1 = np.zeros(nw)
    kq = np.zeros(nm)
    _row(D, 0, dk1)
    c0 = _C(w0, _col0(xk, xin), dk1)            # once: plain arguments
    npl = c0.shape[0]
    CL = np.zeros((T + 1, npl))
    CR = np.zeros((T + 1, npl))
    CL[0] = c0
    CR[0] = c0
    _add_row(_KAP(t, w0), QT, 0, kq)
    for i in range(nm):
        KP[0, i] = kq[i]
    # right limits at tau = 0 for components with Delta_i = 0 cannot occur (Delta_i > 0)
    hist = np.zeros(nm)              # known part of the Volterra sums at the new node
    xi_new = np.zeros(nm)
    wst = np.zeros(nw)
    cq = c0
    # trapezoid half-steps right and left of every node
    DR = np.zeros(T + 1)
    DL = np.zeros(T + 1)
    for m in range(T):
        DR[m] = 0.5 * (taus[m + 1] - taus[m])
        DL[m + 1] = 0.5 * (taus[m + 1] - taus[m])
    # SAME[m]: node m has equal left and right limits (x and c, bit for bit), so that the
    # left-limit integrand equals the right one: computed once (all but the switches)
    SAME = np.zeros(T + 1, dtype=np.bool_)
    SAME[0] = True
    for k in range(T):
        k1 = k + 1
        dtk = taus[k1] - taus[k]
        _row(W, k, wk)
        _row(XR, k, xk)
        _row(D, k, dk)
        _row(D, k1, dk1)
        fk = _F(_borrow(wk), _borrow(xk), _borrow(dk))
        # known part of the trapezoid sums at node k1 (m = 0..k), for branch-I components
        for i in range(nm):
            s = 0.0
            if k1 <= kI[i]:
                for m in range(k1):
                    fr = 0.0
                    for j in range(nm):
                        fr += A0P[i, k1, m, j] * XR[m, j]
                    for j in range(npl):
                        fr += HP[i, k1, m, j] * CR[m, j]
                    if euler:
                        s += 2.0 * DR[m] * fr
                    else:
                        fl = fr
                        if not SAME[m]:
                            fl = 0.0
                            for j in range(nm):
                                fl += A0P[i, k1, m, j] * XL[m, j]
                            for j in range(npl):
                                fl += HP[i, k1, m, j] * CL[m, j]
                        s += DR[m] * fr + DL[m] * fl
            hist[i] = s
        for i in range(nw):
            wst[i] = W[k, i] + dtk * fk[i]
        if euler:
            W[k1] = wst
        for stage in range(1 if euler else 2):
            if stage == 1:
                _row(W, k1, w1)
            wq = wst if stage == 0 else w1
            _add_row(_KAP(t + taus[k1], _borrow(wq)), QT, k1, kq)
            # fixed-point sweeps for the implicit end-point term (tau_m = tau_k1)
            for i in range(nm):
                xi_new[i] = XR[k, i]
            for _sweep in range(2):
                if _C_XM0 or _sweep == 0:  # c(w) alone (_C_XM0 False): once per stage
                    cq = _C(_borrow(wq), _borrow(xi_new), _borrow(dk1))
                for i in range(nm):
                    if k1 <= kI[i]:
                        e = 0.0
                        for j in range(nm):
                            e += A0P[i, k1, k1, j] * xi_new[j]
                        for j in range(npl):
                            e += HP[i, k1, k1, j] * cq[j]
                        xi_new[i] = xin[i, k1] + hist[i] + (0.0 if euler else 0.5 * dtk * e)
                    elif cascaded:
                        xi_new[i] = kq[i] + _eps_cascade(i, k1, taus, kI, A0P, XR, KP, xi_new, kq)
                    else:
                        xi_new[i] = kq[i]          # branch (2.30)
            if stage == 0 and not euler:
                fst = _F(_borrow(wst), _borrow(xi_new), _borrow(dk1))
                h = 0.5 * dtk
                for i in range(nw):
                    W[k1, i] = W[k, i] + h * (fk[i] + fst[i])
        for i in range(nm):
            KP[k1, i] = kq[i]
        for i in range(nm):
            XL[k1, i] = xi_new[i]
            XR[k1, i] = xi_new[i]
            if k1 == kI[i]:
                # right limit: branch (2.30) (or the cascaded (30b)) starts after Delta_i
                if cascaded:
                    XR[k1, i] = kq[i] + _eps_cascade(i, k1, taus, kI, A0P, XR, KP, xi_new, kq)
                else:
                    XR[k1, i] = kq[i]
        same_x = _rows_same(XL, XR, k1)
        if not _C_XM0:
            # c(w) alone: the last stage's c(W[k1]) (its wq is W[k1], bit for bit)
            for i in range(npl):
                CL[k1, i] = cq[i]
                CR[k1, i] = cq[i]
        else:
            _row(W, k1, w1)
            _row(XL, k1, xk)
            cl = _C(_borrow(w1), _borrow(xk), _borrow(dk1))
            for i in range(npl):
                CL[k1, i] = cl[i]
                CR[k1, i] = cl[i]
            if not same_x:                     # a branch switch at tau_k1: c of the right limit
                _row(XR, k1, xk)
                cr = _C(_borrow(w1), _borrow(xk), _borrow(dk1))
                for i in range(npl):
                    CR[k1, i] = cr[i]
        SAME[k1] = same_x and _rows_same(CL, CR, k1)
    chi1 = np.zeros(nm)
    for i in range(nm):
        kk = kI[i]
        integral = XL[kk, i] - xin[i, kk]         # int_0^{Delta_i} c~_i ds from (2.32)
        if cascaded:
            # (26a) at tau = Delta_i: mu_-,i(1) = k_i - int a0_i^T k(w) - int h_i^T c
            s = 0.0
            for m in range(kk + 1):
                dr = 0.5 * (taus[m + 1] - taus[m]) if m < kk else 0.0
                dl = 0.5 * (taus[m] - taus[m - 1]) if m > 0 else 0.0
                if euler:
                    dr, dl = 2.0 * dr, 0.0
                fm = 0.0
                for j in range(nm):
                    fm += A0P[i, kk, m, j] * KP[m, j]
                fr = fm
                fl = fm
                for j in range(npl):
                    fr += HP[i, kk, m, j] * CR[m, j]
                    fl += HP[i, kk, m, j] * CL[m, j]
                s += dr * fr + dl * fl
            integral = s
        chi1[i] = KP[kk, i] - integral
    return chi1, W, XL


@njit(cache=True)
def _row(A, k, out):
    """out[:] = A[k] (without a view)."""
    for i in range(out.shape[0]):
        out[i] = A[k, i]


@njit(cache=True)
def _col0(out, xin):
    """out[:] = xin[:, 0]."""
    for i in range(out.shape[0]):
        out[i] = xin[i, 0]
    return out


@njit(cache=True)
def _add_row(a, B, k, out):
    """out[:] = a + B[k] (into a buffer of the core: no new array, no view)."""
    for i in range(out.shape[0]):
        out[i] = a[i] + B[k, i]


@njit(cache=True)
def _rows_same(A, B, k):
    """Whether rows A[k] and B[k] hold the same values bit for bit (0.0 and -0.0 differ,
    NaN never matches)."""
    for i in range(A.shape[1]):
        a, b = A[k, i], B[k, i]
        if a != b or math.copysign(1.0, a) != math.copysign(1.0, b):
            return False
    return True


@njit(cache=True)
def _eps_cascade(i, k1, taus, kI, A0P, XR, KP, xi_new, kq):
    """Paper (30b): eps_i(0, t + tau) = int_0^{Delta_i} sum_{j<i} a0_ij(psi_i(s)) eps_j(t + tau - s) ds.

    Trapezoid on the tau nodes in [tau - Delta_i, tau] (the partial first cell by linear
    interpolation); zero once tau >= sum_{l<=i} Delta_l (30c) or for i = 1.
    """
    if i == 0:
        return 0.0
    Di = taus[kI[i]]
    tau = taus[k1]
    lo = tau - Di
    acc = 0.0
    # nodes m with lo <= tau_m <= tau; a0 argument psi_i(tau - tau_m) = A0P[i, k1, m]
    m = k1
    prev_val = 0.0
    for j in range(i):
        e = (xi_new[j] - kq[j])
        prev_val += A0P[i, k1, k1, j] * e
    while m > 0 and taus[m - 1] >= lo - 1e-15:
        mm = m - 1
        val = 0.0
        for j in range(i):
            val += A0P[i, k1, mm, j] * (XR[mm, j] - KP[mm, j])
        acc += 0.5 * (taus[m] - taus[mm]) * (val + prev_val)
        prev_val = val
        m = mm
    if m > 0 and taus[m] > lo:
        # partial cell [lo, tau_m]: linear interpolation of the integrand to lo
        mm = m - 1
        val = 0.0
        for j in range(i):
            val += A0P[i, k1, mm, j] * (XR[mm, j] - KP[mm, j])
        th = (taus[m] - lo) / (taus[m] - taus[mm])
        vlo = prev_val + th * (val - prev_val)
        acc += 0.5 * (taus[m] - lo) * (prev_val + vlo)
    return acc


_PREDICTORS: dict = {}      # (tag, ids of f, c, kappa) -> (predictor, f, c, kappa)


def _auto_jit(fn):
    """``fn`` itself if jitted, else a lazily compiled numba version of the plain function."""
    return fn if _is_jitted(fn) else njit(fn)


class _FallbackPredictor:
    """The compiled predictor; if numba cannot compile the user's plain functions (an
    unsupported Python construct), the same algorithm runs in Python (slower) with a
    warning, so that nothing requires the user to write numba-compatible code."""

    def __init__(self, compiled, python, names):
        self._fn, self._python, self._names, self._tried = compiled, python, names, False

    def __call__(self, *args):
        if self._tried:
            return self._fn(*args)
        from numba.core.errors import NumbaError
        try:
            out = self._fn(*args)
        except NumbaError as exc:
            import warnings
            warnings.warn(f"numba could not compile {self._names}; the predictor runs in "
                          f"pure Python (~100x slower): {str(exc).splitlines()[0]}",
                          RuntimeWarning, stacklevel=2)
            self._fn = self._python
            out = self._fn(*args)
        self._tried = True
        return out


def make_predictor(f, c, kappa, tag=None, c_uses_xm0=True):
    """Bind f, c, kappa into the predictor and compile it with numba.

    Plain Python functions are compiled by numba too (falling back to the pure-Python
    predictor with a warning if numba cannot compile them).  One predictor is made per
    (tag, f, c, kappa) and process: constructing many controllers (FMU instantiate /
    reset) does not compile or load new machine code each time.

    Parameters
    ----------
    f, c : callables f(w, xm0, d), c(w, xm0, d) -> arrays
    kappa : callable kappa(t, w) -> (n_-,)
    tag : str, optional
        Unique name (e.g. the example name) enabling numba's on-disk cache for this
        specialisation; as with any numba cache, edits of f, c, kappa are not detected
        unless the example module changes name or the cache is cleared.
    c_uses_xm0 : bool
        False if c(w, xm0, d) does not read xm0 (the paper's class): fewer evaluations of c,
        the same numbers.

    Returns
    -------
    callable ``predict(t, w0, xin, taus, kI, A0P, HP, D, QT, cascaded, euler) -> (chi1, W, XL)``
    """
    c_uses_xm0 = bool(c_uses_xm0)
    key = (tag, id(f), id(c), id(kappa), c_uses_xm0)
    hit = _PREDICTORS.get(key)
    if hit is not None and hit[1] is f and hit[2] is c and hit[3] is kappa:
        return hit[0]
    all_jitted = _is_jitted(f) and _is_jitted(c) and _is_jitted(kappa)

    def bind(ff, cc, kk, **python):     # named after the user's f, c, kappa (specialise.py)
        return specialise(_core, "predict" if c_uses_xm0 else "predict_cw", tag,
                          {"_F": ff, "_C": cc, "_KAP": kk, "_C_XM0": c_uses_xm0, **python},
                          hashed=(f, c, kappa))

    compiled = njit(cache=tag is not None and all_jitted)(
        bind(_auto_jit(f), _auto_jit(c), _auto_jit(kappa)))
    predictor = compiled if all_jitted else _FallbackPredictor(
        compiled, bind(f, c, kappa, _borrow=_identity), "f, c, kappa")
    if len(_PREDICTORS) > 64:
        _PREDICTORS.clear()
    _PREDICTORS[key] = (predictor, f, c, kappa)
    return predictor
