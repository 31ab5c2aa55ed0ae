"""Signal model (4) of the Automatica 2023 paper: reference and disturbance generator.

    v'(t) = s(v(t)),   d(t) = p(v(t)),   r(t) = q(v(t)),   v = col(v_r, v_d)      (4)

with v_r (n_vr,) the reference part (observed from r by the reference observer (5)) and
v_d (n_vd,) the disturbance part (estimated together with w by the ODE observer (6)).

:class:`SignalModel` holds s, p, q and the flow phi_s(sigma, v) (closed form expm(S sigma) v
for a linear model s(v) = S v, classical RK4 otherwise); :class:`SignalSource` is one
realisation v(t) on t >= 0 from v(0), optionally with steps of v_d at given instants (a
piecewise-constant disturbance: the signal model holds between the steps).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ..base import SbcontrolError, as_finite_vector, check_finite

__all__ = ["SignalModel", "SignalSource"]


class SignalModel:
    """Joint reference and disturbance model (4).

    Parameters
    ----------
    s : callable or None
        ``s(v)`` -> (n_v,), vector field (4a); None with ``S`` given means s(v) = S v.
    p : callable
        ``p(v)`` -> (n_d,), disturbance (4b).
    q : callable
        ``q(v)`` -> (n_r,), reference (4c).
    n_vr, n_vd : int
        Sizes of the reference part v_r and the disturbance part v_d, v = col(v_r, v_d).
    S : array_like (n_v, n_v), optional
        Matrix of a linear model s(v) = S v (closed-form flow, exact polynomial centre
        manifold for polynomial f, see :mod:`.regulator`).
    rk4_step : float
        Step (s) of the RK4 flow of a nonlinear model.

    Raises
    ------
    SbcontrolError
        Bad sizes, S of the wrong shape or not finite, neither s nor S, p or q not
        callable, or s, p, q not finite at v = 0 (s of the wrong shape).

    Examples
    --------
    A harmonic reference r = v_1 (v_1'' = -v_1) and a constant disturbance d = v_3:

    >>> S = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    >>> model = SignalModel(None, lambda v: v[2:], lambda v: v[:1], n_vr=2, n_vd=1, S=S)
    >>> np.round(model.advance([1.0, 0.0, 0.5], np.pi), 12) + 0.0     # half a period
    array([-1. ,  0. ,  0.5])
    """

    def __init__(self, s, p, q, n_vr, n_vd, S=None, rk4_step=1e-3):
        self.n_vr, self.n_vd = int(n_vr), int(n_vd)
        self.n_v = self.n_vr + self.n_vd
        if self.n_vr < 0 or self.n_vd < 0 or self.n_v < 1:
            raise SbcontrolError("need n_vr, n_vd >= 0 and n_vr + n_vd >= 1")
        self.S = None if S is None else check_finite("S", S)
        if self.S is not None and self.S.shape != (self.n_v, self.n_v):
            raise SbcontrolError(f"S must have shape {(self.n_v, self.n_v)}, got {self.S.shape}")
        if s is None and self.S is None:
            raise SbcontrolError("give s(v) or the matrix S of a linear model")
        Sm = self.S
        self.s = s if s is not None else (lambda v: Sm @ v)
        if not (callable(p) and callable(q)):
            raise SbcontrolError("p and q must be callables of v")
        self.p, self.q = p, q
        self.rk4_step = float(rk4_step)
        self._eig = None
        if self.S is not None:
            # expm(S sigma) = V diag(e^{lambda sigma}) V^-1 when S is well diagonalisable
            # (~10 us instead of a Pade expm per evaluation); else scipy's expm
            lam, V = np.linalg.eig(self.S)
            if np.linalg.cond(V) < 1e6:
                self._eig = (lam, V, np.linalg.inv(V))
        v0 = np.zeros(self.n_v)
        self.n_d = np.atleast_1d(check_finite("p(0)", p(v0))).size
        self.n_r = np.atleast_1d(check_finite("q(0)", q(v0))).size
        if np.atleast_1d(check_finite("s(0)", self.s(v0))).shape != (self.n_v,):
            raise SbcontrolError(f"s must return shape ({self.n_v},)")

    @property
    def linear(self):
        """True for a linear model s(v) = S v (S given)."""
        return self.S is not None

    def _expm(self, sigma):
        if self._eig is not None:
            lam, V, Vi = self._eig
            return ((V * np.exp(lam * sigma)) @ Vi).real
        return expm(self.S * sigma)

    def flow_matrices(self, taus):
        """expm(S tau_k) for a linear model.

        Parameters
        ----------
        taus : (T + 1,) array_like
            Times (s).

        Returns
        -------
        (T + 1, n_v, n_v) float ndarray

        Raises
        ------
        SbcontrolError
            The model is not linear.
        """
        if not self.linear:
            raise SbcontrolError("flow matrices need a linear signal model (S given)")
        return np.ascontiguousarray(np.array([self._expm(float(tk)) for tk in np.asarray(taus)]))

    def flow(self, v, taus):
        """phi_s(tau_k, v) for ascending taus >= 0 starting at taus[0] = 0.

        Parameters
        ----------
        v : (n_v,) array_like
            Start value v at tau = 0.
        taus : (T + 1,) array_like
            Ascending times (s), taus[0] = 0.

        Returns
        -------
        (T + 1, n_v) float ndarray

        Raises
        ------
        SbcontrolError
            v of the wrong size or not finite.
        """
        v = as_finite_vector("v", v, self.n_v)
        taus = np.asarray(taus, float)
        if self.linear:
            return np.einsum("kab,b->ka", self.flow_matrices(taus), v)
        out = np.empty((taus.size, self.n_v))
        out[0] = v
        cur, tc = v.copy(), float(taus[0])
        for k in range(1, taus.size):
            cur = self._rk4(cur, taus[k] - tc)
            tc = taus[k]
            out[k] = cur
        return out

    def _rk4(self, v, span):
        if span <= 0.0:
            return v
        m = max(1, int(np.ceil(span / self.rk4_step - 1e-9)))
        h = span / m
        s = self.s
        for _ in range(m):
            k1 = np.asarray(s(v), float)
            k2 = np.asarray(s(v + 0.5 * h * k1), float)
            k3 = np.asarray(s(v + 0.5 * h * k2), float)
            k4 = np.asarray(s(v + h * k3), float)
            v = v + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return v

    def advance(self, v, sigma):
        """phi_s(sigma, v), sigma >= 0 (s).

        Parameters
        ----------
        v : (n_v,) array_like
        sigma : float
            Time span (s), >= 0 (a nonlinear model returns v for sigma <= 0).

        Returns
        -------
        (n_v,) float ndarray

        Raises
        ------
        SbcontrolError
            v of the wrong size or not finite.
        """
        v = as_finite_vector("v", v, self.n_v)
        if self.linear:
            return self._expm(float(sigma)) @ v
        return self._rk4(v, float(sigma))


class SignalSource:
    """One realisation v(t), t >= 0, of a :class:`SignalModel` with optional v_d steps.

    Parameters
    ----------
    model : SignalModel
    v0 : array_like (n_v,)
        v(0) (paper (68b): (2/5, 0, 1/4)).
    steps : sequence of (t_s, v_d_new), optional
        At t_s (s, > 0) the disturbance part v_d is replaced by ``v_d_new`` (n_vd,)
        (right-continuous: v(t_s) already has the new value); between steps v follows (4a).

    Raises
    ------
    SbcontrolError
        v0 or a step value of the wrong size or not finite, or a step time that is not
        finite or not > 0.
    """

    def __init__(self, model, v0, steps=()):
        self.model = model
        self.v0 = as_finite_vector("v0", v0, model.n_v)
        steps = sorted(((float(ts), as_finite_vector("v_d step", vd, model.n_vd)) for ts, vd in steps),
                       key=lambda a: a[0])
        if any(ts <= 0.0 or not np.isfinite(ts) for ts, _ in steps):
            raise SbcontrolError("step times must be finite and > 0")
        self.steps = steps
        # state at every segment start
        self._t0 = [0.0]
        self._v0 = [self.v0.copy()]
        for ts, vd in steps:
            vs = model.advance(self._v0[-1], ts - self._t0[-1])
            vs[model.n_vr:] = vd
            self._t0.append(ts)
            self._v0.append(vs)

    def v(self, t):
        """v(t).

        Parameters
        ----------
        t : float
            Time (s), finite and >= 0.

        Returns
        -------
        (n_v,) float ndarray

        Raises
        ------
        SbcontrolError
            t not finite or negative.
        """
        t = float(t)
        if not np.isfinite(t) or t < 0.0:
            raise SbcontrolError(f"t must be finite and >= 0, got {t}")
        j = int(np.searchsorted(self._t0, t, side="right")) - 1
        return self.model.advance(self._v0[j], t - self._t0[j])

    def d(self, t):
        """d(t) = p(v(t)).

        Parameters
        ----------
        t : float
            Time (s), finite and >= 0.

        Returns
        -------
        (n_d,) float ndarray
        """
        return np.atleast_1d(np.asarray(self.model.p(self.v(t)), float))

    def r(self, t):
        """r(t) = q(v(t)).

        Parameters
        ----------
        t : float
            As :meth:`v`.

        Returns
        -------
        (n_r,) float ndarray
        """
        return np.atleast_1d(np.asarray(self.model.q(self.v(t)), float))
