"""Gevrey-class references for flatness-based tracking (thesis 3.1, footnote 3).

The feedforward series (3.3) Σ z^{2k}/(2k)! y_r^(k) converges for references of
Gevrey order α < 2 (Fliess et al. 1998, Laroche et al. 1998).  The usual
rest-to-rest transition (Laroche, Martin & Rouchon 2000; Meurer 2013) is

    y_r(t) = y_a + (y_b - y_a) Φ((t - t_0) / T),
    Φ(τ) = ∫_0^τ h(s) ds / ∫_0^1 h(s) ds,   h(τ) = exp(-(τ (1 - τ))^{-σ}),

Φ = 0 for τ <= 0 and 1 for τ >= 1, of Gevrey order α = 1 + 1/σ (so σ > 1).
Its Taylor coefficients at any t come from the Taylor arithmetic of
``parabolic.taylor`` applied to h (exact to round-off), Φ(τ) itself from
Gauss–Legendre quadrature; :class:`GevreyStep` is a
:class:`~sbcontrol_core.parabolic.taylor.Signal`, so it can be used inside a
traced ``kappa(t, w)`` (with its derivatives ``.derivative(m)``).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import quad

from ..base import SbcontrolError
from .taylor import Signal, TaylorODE

__all__ = ["GevreyStep"]

_LOG_TINY = 700.0        # (τ(1-τ))^-σ beyond this: h and all its used coefficients underflow


class GevreyStep(Signal):
    """Rest-to-rest transition from ``y_a`` to ``y_b`` over [t0, t0 + T].

    Parameters
    ----------
    y_a, y_b : float
        Initial and final value.
    T : float
        Transition time (s), > 0.
    sigma : float
        Gevrey parameter σ > 1 (order α = 1 + 1/σ < 2: the series (3.3) converges).
    t0 : float
        Start of the transition (s).

    Raises
    ------
    SbcontrolError
        A parameter not finite, T <= 0 or sigma <= 1.

    Examples
    --------
    >>> y_r = GevreyStep(0.0, 1.0, T=2.0)
    >>> y_r(-1.0), round(y_r(1.0), 12), y_r(3.0)    # at rest, half-way, at rest
    (0.0, 0.5, 1.0)
    """

    def __init__(self, y_a=0.0, y_b=1.0, T=1.0, sigma=1.1, t0=0.0):
        vals = [float(v) for v in (y_a, y_b, T, sigma, t0)]
        if not all(math.isfinite(v) for v in vals):
            raise SbcontrolError(f"GevreyStep parameters must be finite, got {vals}")
        self.y_a, self.y_b, self.T, self.sigma, self.t0 = vals
        if self.T <= 0:
            raise SbcontrolError(f"transition time T must be > 0, got {T!r}")
        if self.sigma <= 1.0:
            raise SbcontrolError(f"sigma must be > 1 (Gevrey order 1 + 1/sigma < 2), got {sigma!r}")
        s = self.sigma
        self._h = lambda tau: np.exp(-(tau * (1.0 - tau)) ** (-s))
        self._norm = quad(self._scalar_h, 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200)[0]
        self._gl = np.polynomial.legendre.leggauss(80)
        self._engines = {}
        self._cache = (None, np.zeros(0))

    def _scalar_h(self, tau):
        if tau <= 0.0 or tau >= 1.0:
            return 0.0
        a = (tau * (1.0 - tau)) ** (-self.sigma)
        return math.exp(-a) if a < 745.0 else 0.0

    def _Phi(self, tau):
        """Φ(τ) by 80-point Gauss–Legendre on the shorter side (Φ(τ) = 1 - Φ(1 - τ))."""
        if tau <= 0.0:
            return 0.0
        if tau >= 1.0:
            return 1.0
        flip = tau > 0.5
        b = 1.0 - tau if flip else tau
        x, wts = self._gl
        s = 0.5 * b * (x + 1.0)
        with np.errstate(over="ignore", under="ignore"):
            val = 0.5 * b * float(wts @ self._h(s)) / self._norm
        return 1.0 - val if flip else val

    def _engine(self, order):
        eng = self._engines.get(order)
        if eng is None:
            h = self._h
            eng = self._engines[order] = TaylorODE(None, lambda t, w: h(t), 0, order)
        return eng

    def taylor(self, t, order):
        """Taylor coefficients of y_r(t + s) up to s^order.

        Parameters
        ----------
        t : float
            Expansion point (s).
        order : int

        Returns
        -------
        (order + 1,) float ndarray
            Exact zeros beyond c_0 outside (t0, t0 + T) and where h underflows.
        """
        order = int(order)
        key, cached = self._cache
        if key == t and cached.size > order:
            return cached[: order + 1].copy()
        tau = (t - self.t0) / self.T
        c = np.zeros(order + 1)
        c[0] = self.y_a + (self.y_b - self.y_a) * self._Phi(tau)
        if 0.0 < tau < 1.0 and order >= 1 and (tau * (1 - tau)) ** (-self.sigma) < _LOG_TINY:
            hc = self._engine(order - 1).coefficients(np.zeros(0), np.zeros(1), tau)
            j = np.arange(1, order + 1)
            # Φ_j = h_{j-1} / (j ∫h) in τ;  d/dt = (1/T) d/dτ
            c[1:] = (self.y_b - self.y_a) * hc / (j * self._norm) * self.T ** (-j.astype(float))
        self._cache = (t, c)
        return c.copy()
