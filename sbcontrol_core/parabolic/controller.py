"""Solution-based controller for the parabolic PDE-ODE cascade (CSL (3), thesis (3.47)).

    u(t) = χ(1, t) + ∫_0^1 k(1, ζ) x(ζ, t) dζ                      (3)

with χ the solution of the Cauchy problem (5) (Dirichlet at z = 0) or (3.35)
(Neumann) driven by the ODE controller κ(t, w):

    χ(z, t) = Σ_k z^{2k+1}/(2k+1)! d^k/dt^k κ(t, w(t))      (15)   Dirichlet
    χ(z, t) = Σ_k z^{2k}/(2k)!     d^k/dt^k κ(t, w(t))      (3.39) Neumann

Without an ODE (n_w = 0, thesis 3.1 and A.1.2) κ(t) = y_r(t) is the reference
of the flat output y (x(0, t) for Neumann, ∂z x(0, t) for Dirichlet at z = 0):
χ = Σ z^{2k}/(2k)! y_r^(k) + ∫_0^z k(z, ζ) x dζ solves the Cauchy problem (3.7)
(superposition, thesis 3.1.2), the series is the flatness-based feedforward
(3.3) of the heat equation (Laroche et al. 1998), convergent for y_r of Gevrey
class < 2, and the error x̃ = x̄ - χ obeys the target heat equation (3.8).
Truncation: the series stops at k = n_series (default 60; y_r^(k) from Taylor
arithmetic, exact to round-off); for the Gevrey steps of the examples
(σ = 1.1, T >= 0.5 s) the omitted tail is below 1e-13 of the sum (tested).

The time derivatives are those along the intermediate system (7)/(3.33), i.e.
along w' = f(w, y_0(t)) with the flat output y_0 of x̄ = x - ∫k x, whose
derivatives are the flat coordinates y_k (16)/(3.43).  Per sample:

1. one matrix-vector product maps the M + 1 samples to the flat coordinates
   (preliminary transformation (6) composed with the least-squares fit) and
   to the backstepping integral ∫_0^1 k(1, ζ) x dζ;
2. Taylor arithmetic (``parabolic.taylor``) gives the Taylor coefficients
   c_k of κ(t + s, w(t + s)) exactly, so d^k/dt^k κ = k! c_k (18);
3. χ(1, t) = Σ_k c_k k!/(2k+1)! (odd) or Σ_k c_k k!/(2k)! (even) up to
   k = n_series (33).

With Neumann actuation x_z(1) = u (thesis Remark 3.2) the target boundary
condition is x̌_z(1) + γ x̌(1) = 0:

    u = k(1,1) x(1) + ∫_0^1 k_z(1, ζ) x dζ + χ_z(1) - γ (x̄(1) - χ(1))   (cf. (3.15))

Input polynomial over a sample period (``control_hold``; n_w = 0, Dirichlet
actuation): a zero-order hold leaves x̃(1, t) = u_k - χ(1, t) = O(dt u̇), an
O(dt) error no feedback can remove.  For the linear loop the continuous-time
closed loop is known exactly: x̃ = x̄ - χ_r solves the heat equation with
homogeneous data (3.8), x̃(t + s) = Σ_n e^{-λ_n s} b_n φ_n, and
u = x(1) = T⁻¹[x̃ + χ_r](1) (l the inverse kernel).  ``control_hold`` returns
the derivatives at s = 0 of the degree-p polynomial that interpolates this
predicted input at p + 1 Chebyshev–Lobatto points of [0, dt] (modal part) plus
the exact Taylor polynomial of the feedforward T⁻¹[χ_r](1) (reference part); a
plant that applies it as FMI 2 input derivatives follows the continuous loop
up to the interpolation error O((λ dt)^{p+1}) of its slow modes.  (Taylor
derivatives u^(m) = ∫ l ∂^{2m} x̄ instead would be an explicit scheme for the
fast modes and diverge.)  Modes n <= M/2 (resolved by the samples) are used.
Measured on rd-dirichlet (M = 30, p = 3), spectral radius of the sampled loop:
e^{-π² dt} to 4e-9 at dt = 0.01 s, 0.98 at dt = 0.05 s, 2.3 at dt = 0.1 s
(unstable; the zero-order hold is unstable already at 0.05 s: 5.0).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..base import (DEFAULT_M, Controller, SbcontrolError, is_finite_array, as_finite_vector,
                    check_finite)
from ..linalg import _matvec, all_finite, matvec
from . import taylor_code
from .taylor import TaylorODE, taylor_recurrence
from .flat import FlatCoordinateFit, SampleQuadrature, sample_grid
from .kernel import ParabolicKernel, volterra_integral
from .system import ParabolicSystem

__all__ = ["ParabolicController", "SolutionBasedController", "SampledTransformation",
           "series_weights"]

_F64 = np.dtype(np.float64)
# ints of the compiled call: n_w, N (highest Taylor coefficient), kappa slot, n_fit,
# Neumann actuation (0/1), Taylor arithmetic (0: no κ, c = 0), two unused, the row length
# of the generated recurrence's workspace (``taylor_code``, which reads 1, 3, 4 and 8)
_NW, _N, _KAPPA, _NFIT, _NEUMANN, _TAYLOR, _P = 0, 1, 2, 3, 4, 5, 8


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
def _control_kernel(L, x, w, code, cs, f_slots, S, sig, omega, ints, t0, gamma, lin, c):
    """The whole evaluation (module docstring, steps 1-3) in one compiled call.

    lin = L x (flat coordinates, backstepping integrals), c = Taylor coefficients of
    κ(t0 + s, w(t0 + s)) (zero without κ), returns u ((3) / (3.47), or the Robin law
    (3.15) for Neumann actuation); NaN if x or w is not finite (the caller then
    names the bad input).  omega (2, n_series + 1): the series weights of χ(1) and
    χ_z(1).  Sums reassociated (vectorised): equal to the program-order reference
    :meth:`ParabolicController.control_reference` to round-off.
    """
    if not (all_finite(x) and all_finite(w)):
        return math.nan
    _matvec(L, x, lin)                          # the reference's own product: same bits
    n_fit = ints[_NFIT]
    if ints[_TAYLOR]:
        taylor_recurrence(code, cs, ints[_NW], w, lin[:n_fit], ints[_N], f_slots,
                          ints[_KAPPA], S, t0, sig, c)
    else:
        c[:] = 0.0
    K = omega.shape[1]
    chi1 = 0.0
    chi1_z = 0.0
    for k in range(K):
        chi1 += omega[0, k] * c[k]
        chi1_z += omega[1, k] * c[k]
    if ints[_NEUMANN]:
        return lin[n_fit + 2] + chi1_z - gamma * (lin[n_fit + 1] - chi1)    # (3.15)
    return chi1 + lin[n_fit]                                               # (3), (3.47)


def series_weights(n_series, odd, derivative=False):
    """Weights ω_k with χ(1) = Σ ω_k c_k (or χ_z(1) if ``derivative``).

    c_k are Taylor coefficients (d^k/dt^k κ = k! c_k); (33) gives
    ω_k = k!/(2k+1)! (odd), k!/(2k)! (even); derivatives lower the factorial.

    Parameters
    ----------
    n_series : int
        Highest k.
    odd : bool
        Odd powers (Dirichlet at z = 0) or even (Neumann).
    derivative : bool
        Weights of χ_z(1) instead of χ(1) (ω_0 = 0 for even powers).

    Returns
    -------
    (n_series + 1,) float ndarray

    Examples
    --------
    >>> series_weights(2, odd=True)                 # 0!/1!, 1!/3!, 2!/5!
    array([1.        , 0.16666667, 0.01666667])
    """
    w = np.zeros(n_series + 1)
    for k in range(n_series + 1):
        power = 2 * k + (1 if odd else 0)
        if derivative:
            if power == 0:
                continue
            power -= 1
        w[k] = math.exp(math.lgamma(k + 1) - math.lgamma(power + 1))
    return w


class SampledTransformation:
    """The preliminary backstepping transformation (6)/(3.12) on M + 1 samples.

    Attributes
    ----------
    T : (M+1, M+1)   x̄(z_j) ≈ (T x)_j
    integral : (M+1,) ∫_0^1 k(1, ζ) x(ζ) dζ ≈ integral @ x
    integral_dz : (M+1,) ∫_0^1 k_z(1, ζ) x(ζ) dζ ≈ integral_dz @ x
    k11 : float  k(1, 1) = -r/2

    Parameters
    ----------
    r : float
        Reaction coefficient.
    boundary0 : {'dirichlet', 'neumann'}
    M : int
        Samples at z_j = j/M.
    quadrature : SampleQuadrature, optional
        Default: ``SampleQuadrature(M)``.

    Raises
    ------
    SbcontrolError
        Unknown ``boundary0`` or M not an integer >= 2.
    """

    def __init__(self, r, boundary0, M, quadrature=None):
        self.M = int(M)
        self.kernel = ParabolicKernel(r, boundary0)
        self.quadrature = quadrature or SampleQuadrature(self.M)
        self.T = np.eye(self.M + 1) - self.quadrature.volterra_matrix(self.kernel)
        self.integral = self.quadrature.weights(lambda zeta: self.kernel(1.0, zeta))
        self.integral_dz = self.quadrature.weights(lambda zeta: self.kernel.dz(1.0, zeta))
        self.k11 = float(self.kernel(1.0, 1.0))


class ParabolicController(Controller):
    """u = χ(1, t) + ∫_0^1 k(1, ζ) x(ζ, t) dζ from samples of x at z_j = j / M.

    Parameters
    ----------
    system : ParabolicSystem
    kappa : callable or None
        ODE controller κ(t, w) -> scalar (Assumption 1; time first, a tracking
        controller may depend on t), analytic, numpy functions and
        :class:`~sbcontrol_core.parabolic.taylor.Signal` references of t.  For
        n_w = 0, κ(t, w) = y_r(t) is the reference of the flat output (w is
        empty); None means y_r = 0 (pure stabilisation, no Taylor arithmetic).
    M : int
        The controller sees x(z_j), z_j = j / M, j = 0..M.
    n_fit : int
        Number of fitted flat coordinates (default 12).
    n_series : int
        Highest time derivative of κ(w(t)) in the series (33) (default 60).
        Keep n_series >= 4 n_fit (see README: shorter series diverge).
    gamma : float
        Robin gain γ > 0 of the target system for Neumann actuation (3.15).
    hold_order : int
        Degree p of the input polynomial of :meth:`control_hold` (n_w = 0 and
        Dirichlet actuation only; default 0: zero-order hold).
    generate : bool
        Write the Taylor recurrence of κ out as straight-line code for its tape
        (:mod:`~sbcontrol_core.parabolic.taylor_code`, default); False: the interpreted
        recurrence (what a tape the generator cannot write falls back to).

    Attributes
    ----------
    generated : bool
        Whether :meth:`control` runs the generated recurrence.

    Raises
    ------
    SbcontrolError
        ``system`` not a ParabolicSystem; kappa missing (n_w > 0), not callable, raising
        or not scalar at (0, 0); n_series or hold_order not an integer of their range;
        hold_order > 0 without n_w = 0 and Dirichlet actuation; gamma not > 0 (Neumann
        actuation); M or n_fit rejected by the sample fit.
    """

    max_hold_order = 8      # the plant's max_input_derivative_order

    def __init__(self, system, kappa, M=DEFAULT_M, n_fit=12, n_series=60, gamma=1.0, hold_order=0,
                 generate=True):
        if not isinstance(system, ParabolicSystem):
            raise SbcontrolError("system must be a ParabolicSystem")
        if kappa is None and system.n_w:
            raise SbcontrolError("kappa(t, w) is required when the system has an ODE")
        if kappa is not None and not callable(kappa):
            raise SbcontrolError("kappa must be callable kappa(t, w)")
        if int(n_series) != n_series or n_series < 1:
            raise SbcontrolError(f"n_series must be a positive integer, got {n_series!r}")
        if int(hold_order) != hold_order or hold_order < 0:
            raise SbcontrolError(f"hold_order must be a non-negative integer, got {hold_order!r}")
        if hold_order and (system.actuation != "dirichlet" or system.n_w):
            raise SbcontrolError("an input polynomial (hold_order > 0) needs n_w = 0 and "
                                 "Dirichlet actuation")
        gamma = float(gamma)
        if system.actuation == "neumann" and not (np.isfinite(gamma) and gamma > 0):
            raise SbcontrolError(f"gamma must be finite and > 0, got {gamma!r}")
        self.system, self.kappa, self.gamma = system, kappa, gamma
        self.M, self.n_u = int(M), 1
        self.z = sample_grid(self.M)
        self.n_fit, self.n_series = int(n_fit), int(n_series)
        self.hold_order = int(hold_order)
        self.transformation = SampledTransformation(system.r, system.boundary0, self.M)
        self.fit = FlatCoordinateFit(self.M, self.n_fit, odd=system.odd)
        self.taylor = None if kappa is None else TaylorODE(
            system.f, kappa, system.n_w, self.n_series + self.hold_order)
        tr = self.transformation
        rows = [self.fit.matrix @ tr.T, tr.integral[None, :]]
        if system.actuation == "neumann":
            rows += [tr.T[-1:], (tr.integral_dz + tr.k11 * np.eye(self.M + 1)[-1])[None, :]]
        self._L = np.ascontiguousarray(np.vstack(rows))     # all linear work in one matrix
        self._omega = series_weights(self.n_series, system.odd)
        self._omega_dz = series_weights(self.n_series, system.odd, derivative=True)
        self._state_attrs = ()
        if kappa is not None:
            self._check_kappa()
        self._hold_cache = {}
        self._modal = self._modal_data() if self.hold_order else None
        self._compiled_call(bool(generate))

    def _check_kappa(self):
        w = np.zeros(self.system.n_w)
        try:
            val = np.asarray(self.kappa(0.0, w), dtype=float)
        except Exception as exc:  # noqa: BLE001
            raise SbcontrolError(f"kappa(t, w) raised {type(exc).__name__}: {exc}") from exc
        if val.size != 1:
            raise SbcontrolError(f"kappa(t, w) must return a scalar, got shape {val.shape}")

    def _modal_data(self):
        """dt-independent data of the input polynomial (module docstring).

        μ_n, g_n = T⁻¹[φ_n](1), rows Q_n (b_n = Q_n x, b_n = 2∫φ_n x̄ by the sample
        quadrature), and for a reference α_k (T⁻¹[z^{2k+1}/(2k+1)!](1) k!) and β_{n,k}
        (modal coefficients of χ_r per Taylor coefficient c_k).
        """
        sysm, tr = self.system, self.transformation
        n_modes = max(2, min(self.M // 2, 40))        # resolved by the M + 1 samples
        n = np.arange(1, n_modes + 1)
        mu = n * np.pi if sysm.odd else (n - 0.5) * np.pi         # φ_n = sin(μz) / cos(μz)
        phi = (lambda zz, m: np.sin(m * zz)) if sysm.odd else (lambda zz, m: np.cos(m * zz))
        inverse = ParabolicKernel(sysm.r, sysm.boundary0, inverse=True)
        xg, wg = np.polynomial.legendre.leggauss(96)
        zg = 0.5 * (xg + 1.0)
        l1 = inverse(np.ones_like(zg), zg) * 0.5 * wg              # ∫_0^1 l(1, ζ) · dζ
        g = phi(zg[None, :], mu[:, None]) @ l1                     # φ_n(1) = 0
        Q = 2.0 * np.array([tr.quadrature.weights(lambda zz, m=m: phi(zz, m)) for m in mu]) @ tr.T
        alpha = beta = None
        if self.taylor is not None:
            K = self.n_series + 1
            powers = 2 * np.arange(K) + (1 if sysm.odd else 0)
            lf = np.exp([math.lgamma(k + 1) - math.lgamma(pw + 1) for k, pw in enumerate(powers)])
            zp = zg[:, None] ** powers[None, :]                    # (96, K)
            alpha = lf * (1.0 + l1 @ zp)                           # z^pw(1) = 1
            beta = 2.0 * (0.5 * wg * phi(zg[None, :], mu[:, None])) @ zp * lf[None, :]
        return mu, g, Q, alpha, beta

    def _hold_data(self, dt):
        """(D_x, D_c): [u, u', .., u^(p)] - [u_k, 0, ..] = D_x x + D_c c for the period dt."""
        data = self._hold_cache.get(dt)
        if data is not None:
            return data
        p = self.hold_order
        mu, g, Q, alpha, beta = self._modal
        fact = np.array([math.factorial(j) for j in range(p + 1)], dtype=float)
        # interpolation of e^{-λ s} - 1 at Chebyshev–Lobatto points s_i of [0, dt]
        s_nodes = 0.5 * dt * (1.0 - np.cos(np.pi * np.arange(p + 1) / p))
        V = np.vander(s_nodes, p + 1, increasing=True)
        E = np.linalg.solve(V, np.exp(-np.outer(s_nodes, mu ** 2)) - 1.0)   # (p+1, n_modes)
        E[0] = 0.0                                 # s = 0 is a node: u_k itself
        D_x = (fact[:, None] * E) @ (g[:, None] * Q)                        # (p+1, M+1)
        D_c = np.zeros((p + 1, self.n_series + p + 1))
        if alpha is not None:
            K = alpha.size
            for j in range(1, p + 1):
                # Taylor coefficient j of Σ_k α_k/k! y_r^(k)(t + s): Σ_k α_k C(k+j, j) c_{k+j}
                for k in range(K):
                    D_c[j, k + j] += fact[j] * alpha[k] * math.comb(k + j, j)
            D_c[:, :K] -= (fact[:, None] * E) @ (g[:, None] * beta)
        if len(self._hold_cache) > 16:
            self._hold_cache.clear()
        data = self._hold_cache[dt] = (np.ascontiguousarray(D_x), D_c)
        return data

    # ------------------------------------------------------------------
    def _compiled_call(self, generate):
        """Arguments of :func:`_control_kernel` (buffers reused by every call)."""
        N = self.n_series + self.hold_order
        tay = self.taylor
        if tay is not None:
            code, cs = tay._arrays
            f_slots, S, sig = tay.f_slots, tay._work, tay._sig
            kappa_slot = tay.kappa_slot
        else:
            code, cs = np.zeros((0, 5), dtype=np.int64), np.zeros(0)
            f_slots, S, sig = np.zeros(0, dtype=np.int64), np.zeros((1, 1)), np.zeros((0, 1))
            kappa_slot = 0
        ints = np.array([self.system.n_w, N, kappa_slot, self.n_fit,
                         int(self.system.actuation == "neumann"), int(tay is not None), 0, 0,
                         taylor_code.row_length(N)], dtype=np.int64)
        omega = np.ascontiguousarray(np.vstack([self._omega, self._omega_dz]))
        self._lin, self._c = np.empty(self._L.shape[0]), np.zeros(N + 1)
        self._signals = () if tay is None else tay.signals
        self._sig = sig
        self._n_w = self.system.n_w
        self._kernel, self._kernel_args = _control_kernel, (code, cs, f_slots, S, sig, omega, ints)
        self.generated = False
        if tay is not None and generate:
            try:
                src, n_rows = taylor_code.generate(code, cs, self._n_w, f_slots, kappa_slot)
                W = np.zeros(n_rows * ints[_P])
                self._kernel, self._kernel_args = taylor_code.load(src).control, \
                    (W, sig, omega, ints)
                self.generated = True
            except ValueError:          # an entry the generator does not write out
                pass
        # compile / load now, not inside the first control step
        self._kernel(self._L, np.zeros(self.M + 1), np.zeros(self._n_w), *self._kernel_args,
                     0.0, self.gamma, self._lin, self._c)

    def _inputs(self, w, x):
        w = as_finite_vector("w", w, self.system.n_w)
        x = check_finite("x", x).reshape(-1)
        if x.size != self.M + 1:
            raise SbcontrolError(f"x must hold the M+1={self.M + 1} samples, got {x.size}")
        return w, x

    def _evaluate(self, t, w, x):
        """u at t from one compiled call (fills ``self._lin``, ``self._c``).

        The hot path checks only types and sizes in Python (a few attribute reads);
        finiteness is checked inside the compiled call, which returns NaN on a bad
        sample, and only then are the inputs inspected for the error message."""
        if not (type(x) is np.ndarray and x.dtype is _F64 and x.size == self.M + 1
                and type(w) is np.ndarray and w.dtype is _F64 and w.ndim == 1
                and w.size == self._n_w):
            w, x = self._inputs(w, x)
        t = float(t)
        if self._signals:
            sig = self._sig
            for i, signal in enumerate(self._signals):
                sig[i] = signal.taylor(t, sig.shape[1] - 1)
        u = self._kernel(self._L, x.reshape(-1), w, *self._kernel_args, t, self.gamma,
                         self._lin, self._c)
        if not math.isfinite(u):
            self._inputs(w, x)              # names a non-finite sample
            raise SbcontrolError(
                f"controller output is not finite at t={t} (series diverged: increase "
                f"n_series relative to n_fit={self.n_fit})")
        return u

    def kappa_taylor(self, t, w, x):
        """Taylor coefficients c_0..c_N of κ(t+s, w(t+s)) and the linear terms L x.

        N = n_series + hold_order; c is zero if there is no κ (n_w = 0, y_r = 0).

        Parameters
        ----------
        t, w, x
            As :meth:`control`.

        Returns
        -------
        c : (N + 1,) float ndarray
        lin : (n_fit + 1,) or (n_fit + 3,) float ndarray
            Flat coordinates' Taylor coefficients, ∫k(1, ζ)x, and for Neumann actuation
            x̄(1) and the boundary term.

        Raises
        ------
        SbcontrolError
            Bad inputs, or a non-finite output (series diverged).
        """
        self._evaluate(t, w, x)
        return self._c.copy(), self._lin.copy()

    def control(self, t, w, x):
        """u = χ(1, t) + ∫_0^1 k(1, ζ) x(ζ, t) dζ (Dirichlet actuation; the Robin law
        (3.15) for Neumann) from one compiled call.

        Parameters
        ----------
        t : float
            Sample instant (s).
        w : (n_w,) array_like
            ODE state.
        x : (M + 1,) or (1, M + 1) array_like
            PDE samples at z_j = j/M.

        Returns
        -------
        (1,) float ndarray

        Raises
        ------
        SbcontrolError
            Wrong sizes, non-finite samples, or a non-finite output (series diverged:
            increase n_series relative to n_fit).
        """
        return np.array([self._evaluate(t, w, x)])

    def kappa_taylor_reference(self, t, w, x):
        """:meth:`kappa_taylor` step by step (numpy, the Taylor kernel with its sums in
        program order): the reference the one compiled call is tested against.

        Parameters
        ----------
        t, w, x
            As :meth:`control`.

        Returns
        -------
        c, lin : float ndarray
            As :meth:`kappa_taylor`.
        """
        w, x = self._inputs(w, x)
        lin = matvec(self._L, x)
        if self.taylor is None:
            return np.zeros(self.n_series + self.hold_order + 1), lin
        return self.taylor.coefficients(w, lin[: self.n_fit], float(t)), lin

    def control_reference(self, t, w, x):
        """:meth:`control` by the step-by-step reference path (for tests).

        Parameters
        ----------
        t, w, x
            As :meth:`control`.

        Returns
        -------
        (1,) float ndarray
        """
        c, lin = self.kappa_taylor_reference(t, w, x)
        return np.array([self._u(t, c, lin)])

    def control_hold(self, t, w, x, dt):
        """(p + 1,) [u, u', ..., u^(p)] at t of the input polynomial over [t, t + dt].

        u is :meth:`control`'s value; the derivatives describe the input the
        continuous-time closed loop applies over the next sample period (module
        docstring); pass them to ``ParabolicPlant.step(u, dt, derivatives)``.

        Parameters
        ----------
        t, w, x
            As :meth:`control`.
        dt : float
            Sample period (s), > 0.

        Returns
        -------
        (hold_order + 1,) float ndarray

        Raises
        ------
        SbcontrolError
            hold_order 0, dt not positive, bad inputs or a non-finite result.
        """
        if not self.hold_order:
            raise SbcontrolError("control_hold needs hold_order > 0")
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise SbcontrolError(f"dt must be finite and positive, got {dt!r}")
        u = self._evaluate(t, w, x)
        return self._hold_polynomial(t, x, dt, u, self._c)

    def control_hold_reference(self, t, w, x, dt):
        """:meth:`control_hold` by the step-by-step reference path (for tests).

        Parameters
        ----------
        t, w, x
            As :meth:`control`.
        dt : float
            Sample period (s).

        Returns
        -------
        (hold_order + 1,) float ndarray
        """
        c, lin = self.kappa_taylor_reference(t, w, x)
        return self._hold_polynomial(t, x, float(dt), self._u(t, c, lin), c)

    def _hold_polynomial(self, t, x, dt, u, c):
        if not self.hold_order:
            raise SbcontrolError("control_hold needs hold_order > 0")
        D_x, D_c = self._hold_data(dt)
        out = matvec(D_x, np.asarray(x, dtype=float).reshape(-1)) + D_c @ c
        out[0] += u
        if not is_finite_array(out):
            raise SbcontrolError(f"input polynomial is not finite at t={t}")
        return out

    def _u(self, t, c, lin):
        c = c[: self.n_series + 1]
        chi1 = float(self._omega @ c)
        if self.system.actuation == "dirichlet":
            u = chi1 + lin[self.n_fit]                                  # (3), (3.47)
        else:
            xbar1, boundary = lin[self.n_fit + 1], lin[self.n_fit + 2]
            u = boundary + float(self._omega_dz @ c) - self.gamma * (xbar1 - chi1)
        if not math.isfinite(u):
            raise SbcontrolError(
                f"controller output is not finite at t={t} (series diverged: increase "
                f"n_series relative to n_fit={self.n_fit})")
        return u


SolutionBasedController = ParabolicController   # the former name (one release)
