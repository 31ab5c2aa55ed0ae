"""State-feedback regulator of the Automatica 2023 paper (Theorem 12, control law (31)).

Regulator equations (20)-(22) for the signal model (4) (:mod:`.signal_model`):

    d_v gamma(v) s(v) = f(gamma(v), k(gamma(v)) + q~(v), p(v)),  gamma(0) = 0     (21)
    0 = G (q~(v) + k(gamma(v))) + g(gamma(v), p(v)) - q(v)                        (22)

so that on the invariant manifold w = gamma(v) the boundary value is
x_-(0) = k(gamma) + q~ = G^{-1} (q(v) - g(gamma, p(v))) and (21) does not involve k.
:func:`solve_centre_manifold` computes gamma as a polynomial of chosen degree by
collocation (nonlinear least squares on the monomial coefficients over points in a ball):
for a linear s(v) = S v and polynomial f, g, q, p (the paper's example) the exact solution
is a polynomial and is found to rounding; otherwise it is a least-squares polynomial
approximation and the residual of (21) (reported) says how good it is.

The Cauchy problem (20) is never solved on a grid: its solution pi enters the regulator only
through P_-[v] (26b) at the tau nodes, which together with M_- (26a) is exactly the cascaded
predictor of :mod:`.predictor` with the boundary value kappa = k(w_p) + q~(v_p) and the
disturbance p(v_p) at every node:

    M_-,i + P_-,i (psi_i(tau)) = (k_i(w_p) + q~_i(v_p))(tau)
                                 - int_0^tau a0_i^T(psi_i(tau - s)) (k(w_p) + q~(v_p))(s) ds
                                 - int_0^tau h_i^T(psi_i(tau - s)) c(w_p(s), p(v_p(s))) ds

(theta = A0 q~ in (26b)), and the predicted boundary value (29) x_-(0) = eps~_-(0) + k + q~
with (30).  The signal prediction (27a) v_p(tau; t) = phi_s(tau, v(t)) is computed first
(closed form for a linear model), then q~ and p at the nodes (one jitted loop), then the
GNVIDE (27b), (29), (30) for w_p, and finally (31).

:class:`OutputFeedbackRegulator` is (59)/(60): the same regulator evaluated on the estimates
of the observers of :mod:`.observer` (Fig. 5), reading only eta = x_+(1) and r.
"""
from __future__ import annotations

import itertools

import numpy as np
from numba import njit
from scipy.optimize import least_squares

from ..base import Controller, SbcontrolError, as_finite_vector, check_finite, check_positive
from ..linalg import matvec
from .controller import SolutionBasedController
from .specialise import borrow as _borrow
from .specialise import borrow_python as _identity
from .specialise import compile_specialised

__all__ = ["PolynomialMap", "solve_centre_manifold", "make_qtilde", "StateFeedbackRegulator",
           "OutputFeedbackRegulator"]


class PolynomialMap:
    """A polynomial map v -> sum_m coef[m] * prod_l v_l^expo[m, l] (no constant term).

    Parameters
    ----------
    expo : (n_mon, n_v) array_like of int
        Exponents, one monomial per row (e.g. :meth:`monomials`).
    coef : (n_mon, n_out) array_like
        Coefficients.
    residual : float, optional
        Max |residual| of the defining equation at check points (if solved).

    Attributes
    ----------
    expo, coef, residual
        As given (contiguous int64 / float64 arrays).
    """

    def __init__(self, expo, coef, residual=float("nan")):
        self.expo = np.ascontiguousarray(np.asarray(expo, dtype=np.int64))
        self.coef = np.ascontiguousarray(check_finite("coef", coef))
        self.residual = float(residual)

    @staticmethod
    def monomials(n_v, degree):
        """Exponents of all monomials of total degree 1..degree in n_v variables.

        Parameters
        ----------
        n_v : int
            Number of variables.
        degree : int
            Highest total degree.

        Returns
        -------
        (n_mon, n_v) int64 ndarray
            One row of exponents per monomial, by degree.

        Examples
        --------
        >>> PolynomialMap.monomials(2, 2).tolist()
        [[1, 0], [0, 1], [2, 0], [1, 1], [0, 2]]
        """
        rows = []
        for deg in range(1, int(degree) + 1):
            for combo in itertools.combinations_with_replacement(range(n_v), deg):
                e = np.zeros(n_v, dtype=np.int64)
                for l in combo:
                    e[l] += 1
                rows.append(e)
        return np.array(rows, dtype=np.int64).reshape(-1, n_v)

    def basis(self, V):
        """Monomial values at the points V.

        Parameters
        ----------
        V : (m, n_v) or (n_v,) array_like

        Returns
        -------
        (m, n_mon) ndarray
        """
        V = np.atleast_2d(np.asarray(V, float))
        return np.prod(V[:, None, :] ** self.expo[None, :, :], axis=2)

    def basis_derivative(self, V, Sv):
        """Directional derivatives d_v m(V) . Sv of every monomial.

        Parameters
        ----------
        V, Sv : (m, n_v) array_like
            Points and directions (e.g. s(v) of the signal model).

        Returns
        -------
        (m, n_mon) ndarray
        """
        V = np.atleast_2d(np.asarray(V, float))
        out = np.zeros((V.shape[0], self.expo.shape[0]))
        for l in range(V.shape[1]):
            e = self.expo.copy()
            a = e[:, l].astype(float)
            e[:, l] = np.maximum(e[:, l] - 1, 0)
            out += a[None, :] * np.prod(V[:, None, :] ** e[None, :, :], axis=2) * Sv[:, l:l + 1]
        return out

    def __call__(self, v):
        v = np.asarray(v, float)
        val = self.basis(v) @ self.coef
        return val[0] if v.ndim == 1 else val


def _manifold_residual(gamma, system, signal, V):
    """Residual of (21) with (22) at the points V (m, n_v), shape (m, n_w)."""
    Sv = np.array([np.asarray(signal.s(v), float) for v in V])
    W = gamma.basis(V) @ gamma.coef
    lhs = gamma.basis_derivative(V, Sv) @ gamma.coef
    Ginv = np.linalg.inv(system.G)
    R = np.empty_like(lhs)
    for m, v in enumerate(V):
        d = np.atleast_1d(np.asarray(signal.p(v), float))
        y = np.atleast_1d(np.asarray(signal.q(v), float))
        if system.g is not None:
            y = y - np.asarray(system.g(W[m], d), float)
        xm = Ginv @ y                                      # k(gamma) + q~ from (22)
        R[m] = lhs[m] - np.asarray(system.f(W[m], xm, d), float)
    return R


def _ball(rng, n, n_v, radius):
    X = rng.normal(size=(n, n_v))
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    return radius * X * rng.uniform(0, 1, size=(n, 1)) ** (1.0 / n_v)


def solve_centre_manifold(system, signal, degree=3, radius=1.0, n_points=None, seed=0):
    """Polynomial solution gamma(v) of the regulator equations (21), (22).

    Parameters
    ----------
    system : HyperbolicSystem
        Needs G (det G != 0) and optionally g (paper (2e)).
    signal : SignalModel
    degree : int
        Highest total degree of the polynomial ansatz (the example needs 3: gamma_1 is
        linear, gamma_2, gamma_3 are linear plus the cubic term from (1 + gamma_1^2) v_1).
    radius : float
        Radius of the ball of v on which the collocation points lie (and the residual is
        checked); irrelevant when the exact solution is a polynomial of the given degree.
    n_points : int, optional
        Number of collocation points (default 4 x the number of monomials, >= 40).

    Returns
    -------
    PolynomialMap
        gamma with ``residual`` = max |(21)| at 500 fresh points in the ball.
    """
    if system.G is None:
        raise SbcontrolError("the regulator needs the output matrix G (paper (2e))")
    nm = system.n_minus
    if system.G.shape != (nm, nm) or abs(np.linalg.det(system.G)) < 1e-12:
        raise SbcontrolError("the regulator needs a square invertible G (det G != 0, paper Sec. 2)")
    degree = int(degree)
    if degree < 1:
        raise SbcontrolError("degree must be >= 1")
    radius = check_positive("radius", radius)
    expo = PolynomialMap.monomials(signal.n_v, degree)
    nmon, nw = expo.shape[0], system.n_w
    n_points = int(n_points or max(40, 4 * nmon))
    rng = np.random.default_rng(seed)
    V = _ball(rng, n_points, signal.n_v, radius)
    gam = PolynomialMap(expo, np.zeros((nmon, nw)))
    scale = radius ** expo.sum(axis=1).astype(float)       # coefficient scaling

    def res(c):
        gam.coef = (c.reshape(nmon, nw) / scale[:, None])
        return _manifold_residual(gam, system, signal, V).ravel()

    sol = least_squares(res, np.zeros(nmon * nw), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=200 * nmon * nw)
    coef = sol.x.reshape(nmon, nw) / scale[:, None]
    gam = PolynomialMap(expo, coef)
    Vc = _ball(np.random.default_rng(seed + 1), 500, signal.n_v, radius)
    gam.residual = float(np.abs(_manifold_residual(gam, system, signal, Vc)).max())
    return gam


def _qtilde_core(t, taus, VP, EXPO, COEF, GINV, has_g):
    """q~(v_p(tau_k)) of (22) and p(v_p(tau_k)) at the tau nodes.

    ``_P, _Q, _G, _KAP`` (globals bound by :func:`make_qtilde`) are p(v), q(v), g(w, d),
    kappa(t, w).  Returns QT (T+1, n_-) and D (T+1, n_d).
    """
    T1 = VP.shape[0]
    nmon, nw = COEF.shape
    nv = VP.shape[1]
    nm = GINV.shape[0]
    d0 = _P(VP[0])
    D = np.zeros((T1, d0.shape[0]))
    QT = np.zeros((T1, nm))
    gam = np.zeros(nw)
    vk = np.zeros(nv)                 # VP[k] as a buffer, passed borrowed (specialise.borrow)
    for k in range(T1):
        for j in range(nw):
            gam[j] = 0.0
        for m in range(nmon):
            mon = 1.0
            for l in range(nv):
                for _ in range(EXPO[m, l]):
                    mon *= VP[k, l]
            for j in range(nw):
                gam[j] += COEF[m, j] * mon
        for l in range(nv):
            vk[l] = VP[k, l]
        d = _P(_borrow(vk))
        r = _Q(_borrow(vk))
        if has_g:
            r = r - _G(_borrow(gam), _borrow(d))
        kg = _KAP(t + taus[k], _borrow(gam))
        for i in range(nm):
            s = 0.0
            for j in range(nm):
                s += GINV[i, j] * r[j]
            QT[k, i] = s - kg[i]
        for j in range(d.shape[0]):
            D[k, j] = d[j]
    return QT, D


@njit(cache=True)
def _no_g(w, d):
    return np.zeros(0)


def make_qtilde(p, q, g, kappa, tag=None):
    """Bind p, q, g, kappa into :func:`_qtilde_core` (:mod:`.specialise`).

    Parameters
    ----------
    p, q : callables
        The signal model's disturbance p(v) and reference q(v).
    g : callable or None
        g(w, d) of the output (paper (2e)); None: no g.
    kappa : callable
        kappa(t, w), the stabilising feedback k(w).
    tag : str, optional
        Unique name enabling numba's disk cache.

    Returns
    -------
    callable
        ``qtilde(t, taus, VP, EXPO, COEF, GINV, has_g) -> (QT, D)``, compiled by numba when
        all functions are jitted.
    """
    g = _no_g if g is None else g
    return compile_specialised(_qtilde_core, "qtilde", tag,
                               {"_P": p, "_Q": q, "_G": g, "_KAP": kappa},
                               python_bound={"_borrow": _identity})


class StateFeedbackRegulator(SolutionBasedController):
    """State-feedback regulator (31) of Theorem 12 for the system (2) and signal model (4).

    u(t) = M_-[w_p, v_p](1, t) + P_-[v_p](1, t) + int_0^1 E_-^T K(1, z) x(z, t) dz - Q1 x_+(1, t)

    Parameters
    ----------
    system : HyperbolicSystem
        With G invertible (and g); d of (2) is p(v).
    kernel : BacksteppingKernel
    kappa : callable
        ``kappa(t, w)``: the stabilising feedback k(w) of Assumption 1.
    signal : SignalModel
    gamma : PolynomialMap
        Solution of (21) (:func:`solve_centre_manifold`).
    M : int
        Samples x(z_j), z_j = j/M, j = 0..M.
    dtau : float
        Predictor step (s).
    cascaded : bool
        The paper's cascaded decoupling (26a)/(30) (default) or the thesis' minimum-time
        variant (the same regulator with kappa(t, w) = k(w) + q~(v(t))).
    v_of_t : callable, optional
        ``v_of_t(t)`` -> (n_v,), the signal model state used when :meth:`control` is called
        without ``v`` (e.g. :meth:`SignalSource.v`).
    tag : str, optional
        Unique name enabling numba's disk cache.
    average, n_gauss, scheme : see :class:`SolutionBasedController`.
    """

    def __init__(self, system, kernel, kappa, signal, gamma, M, dtau, cascaded=True, v_of_t=None,
                 tag=None, average=True, n_gauss=6, scheme="heun"):
        if system.G is None or system.G.shape != (system.n_minus, system.n_minus):
            raise SbcontrolError("the regulator needs a square output matrix G")
        if gamma.coef.shape[1] != system.n_w or gamma.expo.shape[1] != signal.n_v:
            raise SbcontrolError("gamma does not match n_v -> n_w")
        if signal.n_d != system.n_d:
            raise SbcontrolError(f"p(v) has {signal.n_d} entries but the system has n_d = {system.n_d}")
        if signal.n_r != system.G.shape[0]:
            raise SbcontrolError("q(v) must have as many entries as y")
        self.signal, self.gamma = signal, gamma
        self.v_of_t = v_of_t
        self._Ginv = np.ascontiguousarray(np.linalg.inv(system.G))
        self._has_g = system.g is not None
        self._qtilde = make_qtilde(signal.p, signal.q, system.g, kappa,
                                   None if tag is None else tag + "_qt")
        self._Eflow = None
        super().__init__(system, kappa, M, kernel=kernel, dtau=dtau, cascaded=cascaded,
                         average=average, tag=tag, d=None, n_gauss=n_gauss, scheme=scheme)

    def _nodes(self, t, v):
        """v_p (27a), q~(v_p) (22) and p(v_p) at the tau nodes."""
        if self.signal.linear:
            if self._Eflow is None:
                self._Eflow = self.signal.flow_matrices(self.taus)
            VP = np.ascontiguousarray(np.einsum("kab,b->ka", self._Eflow, v))
        else:
            VP = self.signal.flow(v, self.taus)
        QT, D = self._qtilde(t, self.taus, VP, self.gamma.expo, self.gamma.coef, self._Ginv, self._has_g)
        return VP, QT, D

    def _v(self, t, v):
        if v is None:
            v = self.v_of_t(t) if self.v_of_t is not None else np.zeros(self.signal.n_v)
        return as_finite_vector("v", v, self.signal.n_v)

    def control(self, t, w, x, v=None):
        """u(t) of (31) from w(t), the samples x(z_j, t) and the signal state v(t).

        Parameters
        ----------
        t : float
            Time (s).
        w : (n_w,) array_like
            ODE state w(t).
        x : (n, M + 1) array_like
            PDE samples x(z_j, t), z_j = j/M.
        v : (n_v,) array_like, optional
            Signal model state v(t) (default: ``v_of_t(t)``, else zero).

        Returns
        -------
        (n_-,) ndarray
            The input u(t).

        Raises
        ------
        SbcontrolError
            Wrong shapes or non-finite values.
        """
        s = self.system
        t = float(t)
        if not np.isfinite(t):
            raise SbcontrolError(f"t must be finite, got {t}")
        w = as_finite_vector("w", w, s.n_w)
        v = self._v(t, v)
        x = check_finite("x", x)
        if x.shape != (s.n, self.M + 1):
            raise SbcontrolError(f"x must have shape (n, M+1) = {(s.n, self.M + 1)}, got {x.shape}")
        X = np.ascontiguousarray(x).ravel()
        xin = matvec(self._Sin, X).reshape(s.n_minus, -1)
        _, QT, D = self._nodes(t, v)
        chi1, _, _ = self._predict(t, w, xin, self.taus, self.kI, self._A0P, self._HP, D, QT,
                                   self.cascaded, self._euler)
        return chi1 + matvec(self._R, X)

    def prediction(self, t, w, x, v=None):
        """The predicted trajectories on the tau nodes (diagnostics, Corollary 11).

        Parameters
        ----------
        t, w, x, v
            As for :meth:`control`.

        Returns
        -------
        taus : (T+1,) ndarray
        v_p : (T+1, n_v) ndarray
        w_p : (T+1, n_w) ndarray
        x_m0 : (T+1, n_-) ndarray
            x_-(0, t + tau_k) (left limits).
        """
        X = np.ascontiguousarray(check_finite("x", x)).ravel()
        xin = matvec(self._Sin, X).reshape(self.system.n_minus, -1)
        VP, QT, D = self._nodes(float(t), self._v(t, v))
        _, W, XL = self._predict(float(t), as_finite_vector("w", w, self.system.n_w), xin, self.taus,
                                 self.kI, self._A0P, self._HP, D, QT, self.cascaded, self._euler)
        return self.taus.copy(), VP, W, XL

    def q_tilde(self, t, v):
        """q~(v) of (22).

        Parameters
        ----------
        t : float
            Time (s) (for a time-varying kappa).
        v : (n_v,) array_like

        Returns
        -------
        (n_-,) ndarray
        """
        V = np.atleast_2d(as_finite_vector("v", v, self.signal.n_v))
        QT, _ = self._qtilde(float(t), np.zeros(1), np.ascontiguousarray(V), self.gamma.expo,
                             self.gamma.coef, self._Ginv, self._has_g)
        return QT[0]


class OutputFeedbackRegulator(Controller):
    """Output-feedback regulator (59), (60) (Theorem 16): the state-feedback regulator (31)
    fed with the estimates of the reference observer (5), the PDE observer (32) and the
    retarded ODE observer (43) with its predictor (55), (56) (Fig. 5).

    It reads only the measurement eta(t) = x_+(1, t) and the reference r(t).

    Parameters
    ----------
    regulator : StateFeedbackRegulator
        Evaluated on (wh(t), xh samples, vh(t) = col(vh_r, vh_d)); its M sets the samples.
    pde_observer : PDEObserver
    ref_observer : object with ``step(r, dt)`` and attribute ``v`` (vh_r), e.g.
        :class:`~.observer.LinearReferenceObserver`
    ode_observer : RetardedObserver
        w_o = col(v_d, w).
    c_o : callable
        c_o(w_o) -> (n_+,) for the PDE observer's boundary (32b).
    r_of_t : callable, optional
        ``r_of_t(t)``, used by :meth:`control` (the in-process loop hands the controller
        (t, w, x) only: eta is read from x[n_-:, M], the point samples at z = 1, and w is
        ignored).

    Notes
    -----
    The observers run on their own sample grid (the sample time dt of ``ode_observer``);
    see :meth:`control_measured` for calls at other instants.  At a sample instant t_k
    the observers are first advanced over [t_(k-1), t_k] with eta(t_k) already known
    (eta linear over the interval, u held: second order, docs/sampling.md §4), then
    sampled at t_k, and only then is u(t_k) computed: the paper's explicit Euler with the
    samples of t_(k-1) held is first order (e_y 6e-3 at dt = 2 ms against 7e-5 now).
    """

    _state_keys = ("t0", "m", "u", "eta", "r", "c_hat", "c_hat_prev", "w_o_hat", "e_eta")
    # a call within this fraction of dt of a grid instant is at that instant (a master's
    # time may carry rounding of its own; the grid itself is never accumulated)
    GRID_TOLERANCE = 1e-6

    def __init__(self, regulator, pde_observer, ref_observer, ode_observer, c_o, r_of_t=None):
        self.reg, self.pde, self.ref, self.ode = regulator, pde_observer, ref_observer, ode_observer
        self.system = regulator.system
        self.M, self.n_u = regulator.M, regulator.n_u
        self.c_o = c_o
        self.r_of_t = r_of_t
        self.dt = ode_observer.dt
        sig = regulator.signal
        if ode_observer.n_o != sig.n_vd + self.system.n_w:
            raise SbcontrolError("w_o = col(v_d, w) must have n_vd + n_w entries")
        self.reset()

    def reset(self):
        self.pde.reset()
        self.ode.reset()
        self.ref.reset()
        self.t0, self.m = None, 0   # first call, index of the last sample instant
        self.u = np.zeros(self.n_u)
        self.eta = np.zeros(self.system.n_plus)
        self.r = np.zeros(self.reg.signal.n_r)
        self.c_hat = np.zeros(self.system.n_plus)
        self.c_hat_prev = np.zeros(self.system.n_plus)
        self.w_o_hat = np.zeros(self.ode.n_o)
        self.e_eta = np.zeros(self.system.n_plus)
        self._x_hat = None          # PDE estimate samples of the last control_measured

    def _sample(self, t):
        self.e_eta = self.eta - self.pde.eta_hat()
        self.w_o_hat = self.ode.sample(t, self.e_eta, self.pde.xm0_hat())
        c_new = np.asarray(self.c_o(self.w_o_hat), float)
        self.c_hat_prev = self.c_hat if self.ode.count > 1 else c_new   # for the extrapolation
        self.c_hat = c_new
        self.pde.set_inflow(self.c_hat)                    # (32b) at t with c_o(wh_o(t))

    def _advance(self, eta_end):
        """The observers over [t, t + dt] once eta(t + dt) is known: eta linear, u held,
        c_o extrapolated linearly (its inflow value is set again at the next sample)."""
        self._x_hat = None
        self.pde.update(self.eta, self.u, self.c_hat, self.dt, eta_end=eta_end,
                        c_end=2.0 * self.c_hat - self.c_hat_prev)
        self.ref.step(self.r, self.dt)

    def estimates(self):
        """The current estimates (after the last sample).

        Returns
        -------
        dict
            ``w_o_hat`` (n_o,) = col(vh_d, wh), ``w_hat`` (n_w,), ``v_hat`` (n_v,) =
            col(vh_r, vh_d), ``x_hat`` (n, M + 1) PDE estimate samples, ``e_eta`` (n_+,).
        """
        nvd = self.reg.signal.n_vd
        return {"w_o_hat": self.w_o_hat.copy(), "w_hat": self.w_o_hat[nvd:].copy(),
                "v_hat": np.concatenate([self.ref.v, self.w_o_hat[:nvd]]),
                "x_hat": (self._x_hat if self._x_hat is not None
                          else self.pde.outputs(self.M)["x"]).copy(),
                "e_eta": self.e_eta.copy()}

    def control_measured(self, t, eta, r):
        """u(t) (59) from eta(t) (n_+,) and r(t) (n_r,), for any calling step.

        The observers run on the sample grid t_0 + m dt (t_0: the first call).  A call
        advances them to the last grid instant <= t (eta, r and u held over the skipped
        samples) and samples the measurements there; a call between two grid instants
        returns the held input unchanged (sample and hold), so any master step works.
        The grid instants are t_0 + m dt with an integer m, never a running sum of dt:
        8000 sums of 5e-4 drift by 4e-12, and a clock that drifts past its tolerance
        skips a sample (the late "instability" of the 0.5 ms loop, docs/sampling.md).

        Parameters
        ----------
        t : float
            Time (s), not before the last sample instant.
        eta : (n_+,) array_like
            The measurement eta(t) = x_+(1, t).
        r : (n_r,) array_like
            The reference r(t).

        Returns
        -------
        (n_-,) ndarray
            u(t), held until the next sample instant.

        Raises
        ------
        SbcontrolError
            t before the last sample instant, wrong shapes or non-finite values.
        """
        t = float(t)
        eta = as_finite_vector("eta", eta, self.system.n_plus)
        r = as_finite_vector("r", r, self.reg.signal.n_r)
        if not np.isfinite(t):
            raise SbcontrolError(f"t must be finite, got {t}")
        if self.t is None:
            self.t0, self.m = t, 0
        else:
            pos = (t - self.t0) / self.dt                  # position on the sample grid
            if pos < self.m - self.GRID_TOLERANCE:
                raise SbcontrolError(f"t = {t} is before the last sample instant {self.t}")
            m_new = int(np.floor(pos + self.GRID_TOLERANCE))
            if m_new <= self.m:
                return self.u.copy()
            for m in range(self.m + 1, m_new + 1):
                if m < m_new:                              # eta, r held in between
                    self._advance(self.eta)
                    self._sample(self._instant(m))
                else:
                    self._advance(eta)
            self.m = m_new
            t = self._instant(m_new)
        self.eta, self.r = eta, r
        self._sample(t)
        nvd = self.reg.signal.n_vd
        v_hat = np.concatenate([self.ref.v, self.w_o_hat[:nvd]])
        x_hat = self.pde.outputs(self.M)["x"]
        self._x_hat = x_hat                    # estimates() reuses it until the next advance
        self.u = np.asarray(self.reg.control(t, self.w_o_hat[nvd:], x_hat, v_hat), float)
        return self.u.copy()

    @property
    def t(self):
        """The last sample instant t_0 + m dt (s), None before the first call."""
        return None if self.t0 is None else self._instant(self.m)

    def _instant(self, m):
        """Sample instant t_0 + m dt."""
        return self.t0 + m * self.dt

    def observe(self, t, eta, r, u):
        """Run the observers only, one sample after the other: advance them to ``t`` (one
        sample time after the last call) with the input of the last call held, sample eta(t)
        (n_+,) and r(t) (n_r,) and take ``u`` (n_-,) as the input applied from t on (e.g. by
        another controller driving the plant).

        Parameters
        ----------
        t : float
            The next sample instant (s).
        eta : (n_+,) array_like
        r : (n_r,) array_like
        u : (n_-,) array_like

        Returns
        -------
        dict
            :meth:`estimates`.

        Raises
        ------
        SbcontrolError
            t not one sample time after the last call, wrong shapes or non-finite values.
        """
        t = float(t)
        eta = as_finite_vector("eta", eta, self.system.n_plus)
        r = as_finite_vector("r", r, self.reg.signal.n_r)
        u = as_finite_vector("u", u, self.n_u)
        if self.t is None:
            self.t0, self.m = t, 0
        else:
            if abs(t - self._instant(self.m + 1)) > self.GRID_TOLERANCE * self.dt:
                raise SbcontrolError(f"observe: t = {t} is not one sample time dt = {self.dt} "
                                     f"after the last call at {self.t}")
            self._advance(eta)
            self.m += 1
            t = self._instant(self.m)
        self.eta, self.r = eta, r
        self._sample(t)
        self.u = u.copy()
        return self.estimates()

    def control(self, t, w, x):
        """Loop interface: eta = x[n_-:, M] (point samples at z = 1), r = r_of_t(t).

        Parameters
        ----------
        t : float
            Time (s).
        w : array_like or None
            Unused (the ODE state is estimated).
        x : (n, M + 1) array_like
            Plant samples; only x[n_-:, M] is read.

        Returns
        -------
        (n_-,) ndarray
            :meth:`control_measured` (t, eta, r_of_t(t)).

        Raises
        ------
        SbcontrolError
            No ``r_of_t``, or as :meth:`control_measured`.
        """
        if self.r_of_t is None:
            raise SbcontrolError("control(t, w, x) needs r_of_t; use control_measured(t, eta, r)")
        x = check_finite("x", x)
        return self.control_measured(t, x[self.system.n_minus:, -1], self.r_of_t(float(t)))

    def get_state(self):
        """The regulator's clock and held values and the states of its three observers.

        Returns
        -------
        dict
            ``{"own": {...}, "pde": ..., "ode": ..., "ref": ...}`` (deep copies).
        """
        import copy
        return {"own": {k: copy.deepcopy(getattr(self, k)) for k in self._state_keys},
                "pde": self.pde.get_state(), "ode": self.ode.get_state(),
                "ref": self.ref.get_state()}

    def state_template(self, state=None):
        """The layout a state must have (the observers' layouts nested).

        Parameters
        ----------
        state : dict, optional
            The state to be checked (its parts select the observers' layouts).

        Returns
        -------
        dict
        """
        from ..state import Optional, state_template
        part = (lambda name: state_template(getattr(self, name), state.get(name))
                if isinstance(state, dict) and isinstance(state.get(name), dict)
                else getattr(self, name).get_state())
        template = self.get_state()
        template["own"]["t0"] = Optional(0.0)
        template.update(pde=part("pde"), ode=part("ode"), ref=part("ref"))
        return template

    def set_state(self, state):
        """Restore :meth:`get_state` (checked first; a mismatch changes nothing).

        Parameters
        ----------
        state : dict

        Raises
        ------
        SbcontrolError
            ``state`` does not match this regulator.
        """
        import copy

        from ..state import check_object_state
        check_object_state(self, state)
        for k in self._state_keys:
            setattr(self, k, copy.deepcopy(state["own"][k]))
        self.pde.set_state(state["pde"])
        self.ode.set_state(state["ode"])
        self.ref.set_state(state["ref"])
        self._x_hat = None
