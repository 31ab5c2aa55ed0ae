"""Observer from the collocated measurement eta = x_+(1) (Automatica 2023, Section 4; the
lost equations (32)-(43) are reconstructed in ``docs/automatica2023_observer.md``).

* :class:`PDEObserver` -- PDE observer (32) with the injection gain P(z) (35) of the
  observer kernel (38) (:mod:`.observer_kernel`), simulated by the method of
  characteristics of :class:`HyperbolicPlant` (same grids, second order).
* :class:`LinearReferenceObserver` -- Luenberger reference observer (5).
* :class:`RetardedObserver` -- retarded ODE observer (43) with the output injections C_1 (50),
  C_2 (53), the prediction (55)/(56) with S_o (B.7) and the buffers of Fig. 5.
* :func:`observer_gain` -- L with eig(A + L C) = poles (the example's L_0 of (67)).
"""
from __future__ import annotations

import numpy as np
from numba import njit
from scipy.signal import place_poles

from ..base import SbcontrolError, is_finite_array, as_finite_vector, check_finite, check_positive
from .plant import HyperbolicPlant
from .specialise import borrow as _borrow
from .system import HyperbolicSystem

__all__ = ["PDEObserver", "LinearReferenceObserver", "RetardedObserver", "observer_gain", "make_retarded"]


def observer_gain(A, C, poles):
    """Observer gain L such that A + L C has the eigenvalues ``poles``.

    Parameters
    ----------
    A : (n, n) array_like
    C : (p, n) array_like
    poles : (n,) array_like
        Eigenvalues of the error dynamics e' = (A + L C) e (real or conjugate pairs).

    Returns
    -------
    L : (n, p) ndarray

    Raises
    ------
    SbcontrolError
        Non-finite A or C.
    """
    A = check_finite("A", A)
    C = check_finite("C", C)
    res = place_poles(A.T, C.T, np.asarray(poles, float))
    return -res.gain_matrix.T


def _zero_f(w, xm0, d):
    return np.zeros(0)


class PDEObserver(HyperbolicPlant):
    """PDE observer (32) for the PDE part of ``system``:

        d_t xh = Lambda d_z xh + A xh + P(z) e_eta,   e_eta = eta - xh_+(1)      (32a)
        xh_+(0) = Q0 xh_-(0) + c_o(wh_o)                                        (32b)
        xh_-(1) = Q1 eta + u                                                    (32c)

    Parameters
    ----------
    system : HyperbolicSystem
    kernel : ObserverKernel
        Supplies P(z) (35).
    h : float
        Sub-step (s); :meth:`update` needs dt = integer * h.
    x0 : callable, optional
        Initial estimate z -> (n, m) (default zero).
    sensor_average : bool
        Sampling of :meth:`outputs` (as the plant's).

    Notes
    -----
    An update over [t_k, t_k + dt] is taken once eta(t_k + dt) is known (the sample that
    arrives at the end of the interval), so that eta is linear in time over it, u is the
    held input (exact for a zero-order hold), c_o(wh_o) is linear between its values at
    the two ends, and the injection e_eta = eta - xh_+(1) of (32a) is evaluated at the
    state in Heun's two stages: second order in dt (the paper holds eta, c_o and e_eta
    over the sample: first order).  The inflow value (32b) at t_k + dt is set again by
    :meth:`set_inflow` once c_o(wh_o(t_k + dt)) is known.
    """

    _state_attrs = ("t", "X", "w", "_held")

    def __init__(self, system, kernel, h, x0=None, sensor_average=True):
        n, nm = system.n, system.n_minus
        pde = HyperbolicSystem(nm, system.n_plus, system.lam, system.A, system.Q0, system.Q1,
                               _zero_f, lambda w, x, d: np.zeros(system.n_plus), n_w=0, n_d=0,
                               c_depends_on_xm0=False, name=system.name + "-observer")
        x0 = x0 if x0 is not None else (lambda z: np.zeros((n, np.size(z))))
        npl = system.n_plus
        # the update interval: (t_a, t_b, eta(t_a), eta(t_b), u, c_o(t_a), c_o(t_b))
        self._held = (0.0, 1.0, np.zeros(npl), np.zeros(npl), np.zeros(nm), np.zeros(npl),
                      np.zeros(npl))
        super().__init__(pde, w0=np.zeros(0), x0=x0, h=h, sensor_average=sensor_average)
        self.plant_system = system
        # injection gain at every node of the characteristic grids: (L, n_+)
        self._Pn = np.zeros((self.L, system.n_plus))
        for k in range(n):
            Pk = kernel.gain(self.z_nodes[k])          # (m, n, n_+)
            self._Pn[self.off[k]:self.off[k + 1]] = Pk[:, k, :]

    def _inputs_at(self, t):
        """eta(t), u, c_o(t) on the update interval (linear in time between its ends)."""
        t_a, t_b, eta_a, eta_b, u, c_a, c_b = self._held
        s = min(max((t - t_a) / (t_b - t_a), 0.0), 1.0)
        return eta_a + s * (eta_b - eta_a), u, c_a + s * (c_b - c_a)

    def _source(self, X, t):
        eta = self._inputs_at(t)[0]
        e_eta = eta - X[self.i_out[self.system.n_minus:]]          # (32a) at the state
        return super()._source(X, t) + self._Pn @ e_eta

    def _set_boundary(self, X, w, u, t):
        nm = self.system.n_minus
        eta, uu, ch = self._inputs_at(t)
        X[self.i_bnd[nm:]] = self.system.Q0 @ X[self.i_out[:nm]] + ch         # (32b)
        X[self.i_bnd[:nm]] = self.system.Q1 @ eta + uu                          # (32c)

    def update(self, eta, u, c_hat, dt, eta_end=None, c_end=None):
        """Advance the estimate from t over ``dt`` with u (n_-,) held.

        Parameters
        ----------
        eta : (n_+,) array_like
            eta(t), the measurement at the start.
        u : (n_-,) array_like
            The input applied over the update (zero-order hold).
        c_hat : (n_+,) array_like
            c_o(wh_o(t)) at the start.
        dt : float
            Update length (s), an integer multiple of the sub-step h.
        eta_end, c_end : (n_+,) array_like, optional
            eta(t + dt) and c_o at t + dt (an extrapolation is fine: :meth:`set_inflow`
            corrects the inflow value once the estimate is known).  Default: held.

        Returns
        -------
        e_eta : (n_+,) ndarray
            e_eta(t) = eta(t) - xh_+(1, t) at the start (the injection of (32a) there).

        Raises
        ------
        SbcontrolError
            Wrong shapes, non-finite values, dt no multiple of h, or a non-finite estimate.
        """
        dt = check_positive("dt", dt)
        npl, nm = self.system.n_plus, self.system.n_minus
        eta = as_finite_vector("eta", eta, npl)
        u = as_finite_vector("u", u, nm)
        c_hat = as_finite_vector("c_hat", c_hat, npl)
        eta_end = eta if eta_end is None else as_finite_vector("eta_end", eta_end, npl)
        c_end = c_hat if c_end is None else as_finite_vector("c_end", c_end, npl)
        nsub = int(round(dt / self.h))
        if nsub < 1 or abs(nsub * self.h - dt) > 1e-9 * dt + 1e-13:
            raise SbcontrolError(f"dt={dt} must be a positive integer multiple of h={self.h}")
        e_eta = eta - self.X[self.i_out[nm:]]
        t0 = self.t
        self._held = (t0, t0 + dt, eta, eta_end, u, c_hat, c_end)
        self.X[self.i_bnd[:nm]] = self.system.Q1 @ eta + u        # right limit at t
        for _ in range(nsub):
            self._substep(u)
        self.t = t0 + dt
        if not np.all(np.isfinite(self.X)):
            raise SbcontrolError(f"PDE observer state became non-finite at t={self.t}")
        return e_eta

    def set_inflow(self, c_hat):
        """Set the inflow value (32b) xh_+(0, t) = Q0 xh_-(0, t) + c_o(wh_o(t)) of the
        current time (it does not change xh_+(1, t)).

        Parameters
        ----------
        c_hat : (n_+,) array_like
            c_o(wh_o(t)), the estimate of the ODE's boundary output at t.

        Raises
        ------
        SbcontrolError
            Wrong shape or non-finite values.
        """
        npl, nm = self.system.n_plus, self.system.n_minus
        c_hat = as_finite_vector("c_hat", c_hat, npl)
        self.X[self.i_bnd[nm:]] = self.system.Q0 @ self.X[self.i_out[:nm]] + c_hat

    def eta_hat(self):
        """The estimated measurement.

        Returns
        -------
        (n_+,) ndarray
            xh_+(1, t).
        """
        return self.X[self.i_out[self.system.n_minus:]].copy()

    def xm0_hat(self):
        """The estimated ODE input.

        Returns
        -------
        (n_-,) ndarray
            xh_-(0, t).
        """
        return self.X[self.i_out[:self.system.n_minus]].copy()


class LinearReferenceObserver:
    """Luenberger reference observer (5) for v_r' = S_r v_r, r = C_r v_r:

        vh_r' = S_r vh_r + L_r (r - C_r vh_r)

    advanced exactly over a step for an input r that is held (``hold="zoh"``) or
    extrapolated linearly from the last two samples (``hold="foh"``, default: the lag of a
    held harmonic reference, O(dt), becomes O(dt^2); the paper uses explicit Euler).

    Parameters
    ----------
    S_r : (n_vr, n_vr); C_r : (n_r, n_vr); poles : eigenvalues of S_r - L_r C_r
    """

    _state_attrs = ("v", "r_prev")

    def __init__(self, S_r, C_r, poles, v0=None, hold="foh"):
        from scipy.linalg import expm
        self.S = check_finite("S_r", S_r)
        self.C = check_finite("C_r", C_r)
        nv = self.S.shape[0]
        if self.S.shape != (nv, nv) or self.C.ndim != 2 or self.C.shape[1] != nv:
            raise SbcontrolError("S_r must be square and C_r have n_vr columns")
        if hold not in ("zoh", "foh"):
            raise SbcontrolError(f"hold must be 'zoh' or 'foh', got {hold!r}")
        self.hold = hold
        res = place_poles(self.S.T, self.C.T, np.asarray(poles, float))
        self.L = res.gain_matrix.T                    # eig(S_r - L_r C_r) = poles
        self.F = self.S - self.L @ self.C
        self._expm = expm
        self._cache = {}
        self._v0 = np.zeros(nv) if v0 is None else as_finite_vector("v0", v0, nv)
        self.reset()

    def reset(self):
        self.v = self._v0.copy()
        self.r_prev = None

    def _matrices(self, dt):
        """e^{F dt}, int_0^dt e^{F(dt-s)} ds, int_0^dt e^{F(dt-s)} s ds (cached)."""
        key = round(dt, 15)
        if key not in self._cache:
            nv = self.S.shape[0]
            Mbig = np.zeros((3 * nv, 3 * nv))
            Mbig[:nv, :nv] = self.F
            Mbig[:nv, nv:2 * nv] = np.eye(nv)
            Mbig[nv:2 * nv, 2 * nv:] = np.eye(nv)
            E = self._expm(Mbig * dt)
            self._cache[key] = (E[:nv, :nv], E[:nv, nv:2 * nv], E[:nv, 2 * nv:])
        return self._cache[key]

    def step(self, r, dt):
        """Advance vh_r over one step from the sample r(t).

        Parameters
        ----------
        r : (n_r,) array_like
            The reference sampled at the start of the step.
        dt : float
            Step (s) (the matrices are cached per dt).

        Returns
        -------
        (n_vr,) ndarray
            The new estimate vh_r(t + dt).

        Raises
        ------
        SbcontrolError
            Wrong shape, non-finite r or a non-positive dt.
        """
        r = as_finite_vector("r", r, self.C.shape[0])
        dt = check_positive("dt", dt)
        Phi, Gam, Gam1 = self._matrices(dt)
        v = Phi @ self.v + Gam @ (self.L @ r)
        if self.hold == "foh" and self.r_prev is not None:
            v = v + Gam1 @ (self.L @ ((r - self.r_prev) / dt))
        self.v, self.r_prev = v, r
        return self.v.copy()

    def get_state(self):
        """The estimate and the last reference sample.

        Returns
        -------
        dict
            ``{"v": (n_vr,), "r_prev": (n_r,) or None}`` (copies).
        """
        return {"v": self.v.copy(), "r_prev": None if self.r_prev is None else self.r_prev.copy()}

    def state_template(self, state=None):
        """The layout a state must have (:mod:`sbcontrol_core.state`).

        Parameters
        ----------
        state : dict, optional
            Unused (the layout does not depend on it).

        Returns
        -------
        dict
        """
        from ..state import Optional
        return {"v": self.v, "r_prev": Optional(np.zeros(self.C.shape[0]))}

    def set_state(self, state):
        """Restore :meth:`get_state`.

        Parameters
        ----------
        state : dict
            As returned by :meth:`get_state` of an observer of the same sizes.

        Raises
        ------
        SbcontrolError
            ``state`` does not match this observer (nothing changed).
        """
        from ..state import check_object_state
        check_object_state(self, state)
        self.v = as_finite_vector("v", state["v"], self.S.shape[0])
        self.r_prev = None if state["r_prev"] is None else np.array(state["r_prev"], float)


# ----------------------------------------------------------------------------- retarded observer
@njit(cache=True, inline="always")
def _buf_interp(B, lag, j):
    """B[m, j] is the value at t - m dt; linear interpolation at t - lag dt (lag >= 0)."""
    if lag < 0.0:
        lag = 0.0
    m0 = int(lag)
    if m0 > B.shape[0] - 2:
        m0 = B.shape[0] - 2
    w = lag - m0
    if w > 1.0:
        w = 1.0
    return (1.0 - w) * B[m0, j] + w * B[m0 + 1, j]


@njit(cache=True, inline="always", fastmath={"reassoc", "contract"})
def _conv(Wc, i, j, E, idx):
    """sum_d Wc[i, j, d] E[j, idx - d]: a quadrature over zeta of e_eta,j(s - phi_j^+(zeta))
    with the linear interpolation in time folded into the weights (see :class:`RetardedObserver`)."""
    s = 0.0
    for d in range(Wc.shape[2]):
        s += Wc[i, j, d] * E[j, idx - d]
    return s


@njit(cache=True, inline="always", fastmath={"reassoc", "contract"})
def _conv_past(Wc, i, j, E, idx):
    """:func:`_conv` without its newest term d = 0 (the one the prediction writes)."""
    s = 0.0
    for d in range(1, Wc.shape[2]):
        s += Wc[i, j, d] * E[j, idx - d]
    return s


def _retarded_core(omega, rhs_prev, step43, Bx, Bw, Be, lagD, dlag, Kp, K, rlast, dt, W1, W2,
                   active):
    """The retarded observer (43) stepped to t and the prediction (55)/(56) at t.

    ``_FO, _CO, _FB`` (globals bound by :func:`make_retarded`) are f_o(w_o, xm0), c_o(w_o)
    and fbar_o(wh_o, xm0, co).

    Parameters
    ----------
    omega : (n_o,) retarded estimate wh_o-hat(t - dt) of w_o(t - dt - Delta_1^+) (43)
    rhs_prev : (n_o,) fbar_o of (43) at t - dt;  step43 : integrate (43) from t - dt to t
        (Heun: the inputs of (43) at t are known now, they are past values of the buffers)
    Bx, Bw, Be : (Nb, .) buffers of xh_-(0), wh_o (current-time estimates (55); row 0, the
        one computed here, holds an extrapolation) and e_eta, row m = time t - m dt
    lagD : Delta_1^+ / dt;  dlag : (n_+,) (Delta_1^+ - Delta_j^+) / dt
    Kp, K : past / future extent of the shifted grids (indices); rlast : last partial step (s)
    W1 : (n_+, n_+, D) weights of e_eta,j(s - d dt), d = 0..D-1, in the Ab0_+ integral of
        (50) (strictly lower in i, j)
    W2 : (n_-, n_+, D) the same for the Kb_-+(0, .) integral of (53)

    Returns
    -------
    w_hat : (n_o,) wh_o(t) = wh_o,p(Delta_1^+; t) (55) (zeros when not active)
    rhs : (n_o,) fbar_o of (43) at t (zeros when not active)
    omega : (n_o,) wh_o-hat(t)
    """
    npl = Be.shape[1]
    nm = W2.shape[0]
    no = omega.shape[0]
    o = Kp
    E = np.zeros((npl, Kp + K + 3))
    # past part of every shifted grid: E[j, o + k] = e_eta,j(t - dlag_j dt + k dt)
    for j in range(npl):
        kmax = int(np.floor(dlag[j] + 1e-12))
        for k in range(-Kp, kmax + 1):
            E[j, o + k] = _buf_interp(Be, dlag[j] - k, j)
    w_hat = np.zeros(no)
    rhs = np.zeros(no)
    if not active:
        return w_hat, rhs, omega.copy()
    # ---- inputs of (43) at t (index k = 0, past values only)
    C1 = np.zeros(npl)
    C2 = np.zeros(nm)
    for i in range(npl):
        s = E[i, o]
        for j in range(i):
            s += _conv(W1, i, j, E, o)
        C1[i] = s
    for i in range(nm):
        s = 0.0
        for j in range(npl):
            s += _conv(W2, i, j, E, o)
        C2[i] = s
    wd = np.zeros(no)
    for l in range(no):
        wd[l] = _buf_interp(Bw, lagD, l)
    co_d = _CO(wd)
    xarg = np.zeros(nm)
    for i in range(nm):
        xarg[i] = _buf_interp(Bx, lagD, i) - C2[i]
    carg = C1 + co_d
    om = omega.copy()
    if step43:                 # (43) by Heun over [t - dt, t]
        pred = omega + dt * rhs_prev
        om = omega + 0.5 * dt * (rhs_prev + _FB(pred, xarg, carg))
    rhs = _FB(om, xarg, carg)
    # ---- prediction (56) with S_o (B.7): Heun on tau_k = k dt, k = 0..K, last partial
    # step rlast (explicit Euler); future e_eta from (49) (delta_1 neglected), lower
    # triangular.  One pass evaluates node k at the state X: Heun's predictor (stage 1)
    # or the corrected state (stage 0), which rewrites the future e_eta of the node.  Of
    # the zeta convolutions only the newest term (d = 0) differs between the two passes:
    # the rest (and the buffer values of the node) is computed once per node.
    X = om.copy()
    Wk = om.copy()
    fk = np.zeros(no)
    So = np.zeros(nm)
    R1 = np.zeros((npl, npl))
    R2 = np.zeros((nm, npl))
    bx = np.zeros(nm)
    k = 0
    stage = 0
    new_node = True
    while True:
        if new_node:
            for l in range(no):
                wd[l] = _buf_interp(Bw, lagD - k, l)
            cd = _CO(_borrow(wd))          # buffers passed borrowed (specialise.borrow)
            for i in range(npl):
                for j in range(i):
                    R1[i, j] = _conv_past(W1, i, j, E, o + k)
            for i in range(nm):
                bx[i] = _buf_interp(Bx, lagD - k, i)
                for j in range(npl):
                    R2[i, j] = _conv_past(W2, i, j, E, o + k)
            new_node = False
        cp = _CO(_borrow(X))
        for i in range(npl):
            if k > dlag[i] + 1e-12:
                s = cp[i] - cd[i]
                for j in range(i):
                    s -= R1[i, j] + W1[i, j, 0] * E[j, o + k]
                E[i, o + k] = s
        for i in range(nm):
            s = 0.0
            for j in range(npl):
                s += R2[i, j] + W2[i, j, 0] * E[j, o + k]
            So[i] = bx[i] - s
        fX = _FO(_borrow(X), _borrow(So))
        if stage == 1:                         # corrector of the step k-1 -> k
            for l in range(no):
                X[l] = Wk[l] + 0.5 * dt * (fk[l] + fX[l])
            stage = 0
            continue
        if k == K:
            for l in range(no):
                X[l] += rlast * fX[l]
            return X, rhs, om
        for l in range(no):                    # predictor of the step k -> k+1
            Wk[l] = X[l]
            fk[l] = fX[l]
            X[l] = Wk[l] + dt * fk[l]
        k += 1
        stage = 1
        new_node = True


def make_retarded(f_o, c_o, fbar_o, tag=None):
    """Bind f_o, c_o, fbar_o into :func:`_retarded_core` (:mod:`.specialise`).

    Parameters
    ----------
    f_o, c_o, fbar_o : callables
        The retarded ODE's f_o(w_o, xm0), its output c_o(w_o) and the observer's right-hand
        side fbar_o(wh_o, xm0, co) (6), (67).
    tag : str, optional
        Unique name enabling numba's disk cache.

    Returns
    -------
    callable
        The core, compiled by numba when all three functions are jitted.
    """
    from .specialise import borrow_python, compile_specialised
    return compile_specialised(_retarded_core, "retarded", tag,
                               {"_FO": f_o, "_CO": c_o, "_FB": fbar_o},
                               python_bound={"_borrow": borrow_python})


class RetardedObserver:
    """Retarded ODE observer (43) with the prediction (55), (56) and the buffers of Fig. 5.

    Per sample instant t_k = t_0 + k dt, :meth:`sample` stores e_eta(t_k) and xh_-(0, t_k),
    integrates (43) from t_(k-1) to t_k and returns the current estimate wh_o(t_k) (zero
    until t_k > Delta_1^+, Section 6.4).  (43) and (56) take Heun steps (the paper: explicit
    Euler): the inputs of (43) at t_k are past values of the buffers, so they are known.

    Parameters
    ----------
    system : HyperbolicSystem
    kernel : ObserverKernel
    f_o, c_o, fbar_o : callables
        f_o(w_o, xm0) -> (n_o,), c_o(w_o) -> (n_+,), fbar_o(wh_o, xm0, co) -> (n_o,) (6), (67).
    n_o : int
        Dimension of w_o = col(v_d, w).
    dt : float
        Sample time (s): the buffers and the predictor run on this grid.
    tag : str, optional
        numba disk-cache name.
    """

    _state_attrs = ("t", "omega", "Bx", "Bw", "Be", "count", "_rhs")

    def __init__(self, system, kernel, f_o, c_o, fbar_o, n_o, dt, tag=None):
        self.system = system
        self.dt = check_positive("dt", dt)
        self.n_o = int(n_o)
        nm, npl = system.n_minus, system.n_plus
        if npl < 1:
            raise SbcontrolError("the collocated observer needs n_+ >= 1")
        D1 = float(system.Delta_plus[0])
        self.Delta1 = D1
        self.lagD = D1 / self.dt
        self.dlag = np.ascontiguousarray((D1 - system.Delta_plus) / self.dt)
        self.K = int(np.floor(self.lagD + 1e-12))
        self.rlast = D1 - self.K * self.dt
        # quadrature over zeta of (50), (53): trapezoid on a zeta grid at least twice as fine
        # as the sample grid in travel time (the kernel linear between its N + 1 nodes), so
        # that e_eta is integrated at its own resolution.  On the kernel's nodes alone a
        # sample time finer than Delta_1^+ / N aliases e_eta's fast content into C_1, C_2
        # (docs/sampling.md: the output-feedback loop then stops converging under refinement)
        N = kernel.N
        Nq = N * max(1, int(np.ceil(2.0 * D1 / (N * self.dt))))
        zq = np.arange(Nq + 1) / Nq
        wq = np.full(Nq + 1, 1.0 / Nq)
        wq[0] = wq[-1] = 0.5 / Nq
        zk = np.arange(N + 1) / N

        def on_zq(T):                                   # (N+1, a, b) -> (a, b, Nq+1)
            T = np.transpose(T, (1, 2, 0))
            return np.apply_along_axis(lambda col: np.interp(zq, zk, col), 2, T)
        off = np.array([-system.phi(nm + j, zq) for j in range(npl)]) / self.dt   # phi_j^+/dt
        cidx = np.ceil(off - 1e-12).astype(np.int64)
        fr = cidx - off
        fr[np.abs(fr) < 1e-12] = 0.0
        D = int(cidx.max()) + 1
        A = on_zq(kernel.Ab0[:, :, nm:]) * wq           # (n_+, n_+, Nq+1)
        B = on_zq(kernel.K0m[:, :, nm:]) * wq           # (n_-, n_+, Nq+1)
        # e_eta,j(s - off dt) = (1 - fr) E[idx - c] + fr E[idx - c + 1]: fold into weights
        self.W1 = np.zeros((npl, npl, D))
        self.W2 = np.zeros((nm, npl, D))
        for j in range(npl):
            for m in range(Nq + 1):
                c, f = cidx[j, m], fr[j, m]
                self.W1[:, j, c] += (1 - f) * A[:, j, m]
                self.W2[:, j, c] += (1 - f) * B[:, j, m]
                if f != 0.0:
                    self.W1[:, j, c - 1] += f * A[:, j, m]
                    self.W2[:, j, c - 1] += f * B[:, j, m]
        self.Kp = D + 2
        self.Nb = self.K + max(self.Kp, 0) + 4
        self._core = make_retarded(f_o, c_o, fbar_o, tag)
        self.reset()

    def reset(self):
        nm, npl = self.system.n_minus, self.system.n_plus
        self.t = None
        self.count = 0
        self.omega = np.zeros(self.n_o)
        self.Bx = np.zeros((self.Nb, nm))
        self.Bw = np.zeros((self.Nb, self.n_o))
        self.Be = np.zeros((self.Nb, npl))
        self._rhs = np.zeros(self.n_o)

    @property
    def active(self):
        return self.t is not None and self.t > self.Delta1 + 1e-12 and self.count > self.lagD + 1

    def sample(self, t, e_eta, xm0_hat):
        """Store the samples at t, integrate (43) from the last sample to t (Heun: its
        inputs at t are past values of the buffers) and predict wh_o(t) (55), (56).

        Parameters
        ----------
        t : float
            The sample instant (s), one sample time after the last.
        e_eta : (n_+,) array_like
            e_eta(t) = eta(t) - xh_+(1, t).
        xm0_hat : (n_-,) array_like
            xh_-(0, t) of the PDE observer.

        Returns
        -------
        (n_o,) ndarray
            The current estimate wh_o(t) (zeros until t > Delta_1^+).

        Raises
        ------
        SbcontrolError
            t not one sample time after the last, wrong shapes, non-finite values or a
            non-finite estimate.
        """
        t = float(t)
        if self.t is not None and abs(t - self.t - self.dt) > 1e-6 * self.dt:
            raise SbcontrolError(f"samples must be dt={self.dt} apart (got t={t} after {self.t})")
        e_eta = as_finite_vector("e_eta", e_eta, self.system.n_plus)
        xm0_hat = as_finite_vector("xm0_hat", xm0_hat, self.system.n_minus)
        for B, val in ((self.Be, e_eta), (self.Bx, xm0_hat)):
            B[1:] = B[:-1].copy()
            B[0] = val
        # row m of every buffer is the value at t - m dt; wh_o(t) is what the core computes,
        # its row holds the linear extrapolation from t - dt, t - 2 dt meanwhile
        self.Bw[1:] = self.Bw[:-1].copy()
        self.Bw[0] = 2.0 * self.Bw[1] - self.Bw[2]
        stepping = self.active          # active at the last sample: (43) runs from there
        self.t = t
        self.count += 1
        w_hat, rhs, omega = self._core(self.omega, self._rhs, stepping, self.Bx, self.Bw,
                                       self.Be, self.lagD, self.dlag, self.Kp, self.K, self.rlast,
                                       self.dt, self.W1, self.W2, self.active)
        if not (is_finite_array(omega) and is_finite_array(w_hat)):
            raise SbcontrolError(f"retarded observer state became non-finite at t={t}")
        self.Bw[0] = w_hat
        self.omega = np.asarray(omega, float)
        self._rhs = np.asarray(rhs, float)
        return np.asarray(w_hat, float).copy()

    def get_state(self):
        """Buffers, estimate and clock.

        Returns
        -------
        dict
            Deep copies of ``t, omega, Bx, Bw, Be, count, _rhs``.
        """
        import copy
        return {a: copy.deepcopy(getattr(self, a)) for a in self._state_attrs}

    def state_template(self, state=None):
        """Buffers, omega and _rhs of exactly this observer's shapes (the numba core
        indexes them by its own sizes), t None before the first sample.

        Parameters
        ----------
        state : dict, optional
            Unused (the layout does not depend on it).

        Returns
        -------
        dict
        """
        from ..state import Optional
        template = self.get_state()
        template["t"] = Optional(0.0)
        return template

    def set_state(self, state):
        """Restore :meth:`get_state` (checked first against this observer's layout).

        Parameters
        ----------
        state : dict

        Raises
        ------
        SbcontrolError
            ``state`` does not match this observer (nothing changed).
        """
        import copy

        from ..state import check_object_state
        check_object_state(self, state)
        for a in self._state_attrs:
            setattr(self, a, copy.deepcopy(state[a]))
