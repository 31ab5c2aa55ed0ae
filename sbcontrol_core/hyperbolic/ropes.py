"""Rigid rod carried by two heavy ropes (thesis Sec. 4.3): the model of ``docs/ropes.md``.

Rope i = 1, 2 (arc length zeta in [0, L] from the load to the tricopter), tension
T_i(zeta) = g (m_i + rho zeta) = rho g s(zeta), s = m_i/rho + zeta, wave speed
c = sqrt(g s), impedance Z = rho c.  Per rope and direction (x, y), with velocity v = q_t
and horizontal force sigma = T q_zeta, the scaled Riemann variables

    x_- = s^{1/4} (v + sigma/Z),   x_+ = s^{1/4} (v - sigma/Z),   z = zeta / L

obey (2.1c) with Lambda = diag(c/L, -c/L), A = [[0, -g/(4c)], [g/(4c), 0]].  Stacked:
x_- = (rope 1 x, rope 1 y, rope 2 x, rope 2 y), x_+ likewise (block b = components b, 4+b).
Rod state w = (x_m, y_m, theta, x_m', y_m', theta') (2.1a); load boundary (2.1b)
x_+(0) = -x_-(0) + 2 s0^{1/4} p'(w); actuated end (2.1d) x_-(1) = -x_+(1) + u with
u = 2 sL^{1/4} r' (r' the tricopter velocity, the plant input of :class:`RopePlant`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..base import Controller, SbcontrolError, as_finite_vector, check_positive
from ..generated import load_generated
from .plant import HyperbolicPlant
from .system import HyperbolicSystem

__all__ = ["RopeParameters", "RopeModel", "RopePlant", "RopeController",
           "NominalInputController", "smoothstep9", "rope_block_system", "clamped_rope_mode"]


@dataclass(frozen=True)
class RopeParameters:
    """Physical data (SI units).

    Attributes
    ----------
    L : rope length (m); rho : linear density (kg/m); m : rod mass (kg), carried half by
    each rope; l : rod length (m); g : gravity (m/s^2).

    Raises
    ------
    SbcontrolError
        A value not finite and positive.

    Examples
    --------
    >>> P = RopeParameters()
    >>> P.s0, P.sL, round(float(P.Delta), 6)     # m_i / rho, s0 + L, travel time (s)
    (2.5, 4.5, 0.344933)
    """

    L: float = 2.0
    rho: float = 0.2
    m: float = 1.0
    l: float = 1.0
    g: float = 9.81

    def __post_init__(self):
        for name in ("L", "rho", "m", "l", "g"):
            check_positive(name, getattr(self, name))

    @property
    def m_i(self):
        """Mass share of each rope (kg): m/2 by statics (ends symmetric about the centre)."""
        return 0.5 * self.m

    @property
    def J(self):
        """Moment of inertia of the rod about its centre (kg m^2)."""
        return self.m * self.l ** 2 / 12.0

    @property
    def s0(self):
        """Effective length m_i/rho at the load (m): T(0) = rho g s0."""
        return self.m_i / self.rho

    @property
    def sL(self):
        """Effective length s0 + L at the tricopter (m)."""
        return self.s0 + self.L

    @property
    def Z0(self):
        """Rope impedance rho c(0) at the load (kg/s)."""
        return self.rho * np.sqrt(self.g * self.s0)

    @property
    def Delta(self):
        """Travel time int_0^L dzeta / c (s) = 2 (sqrt(sL) - sqrt(s0)) / sqrt(g)."""
        return 2.0 * (np.sqrt(self.sL) - np.sqrt(self.s0)) / np.sqrt(self.g)

    def s(self, z):
        """s(L z) = s0 + L z (m).

        Parameters
        ----------
        z : float or array_like
            Scaled arc length in [0, 1].

        Returns
        -------
        float ndarray
        """
        return self.s0 + self.L * np.asarray(z, dtype=float)

    def speed(self, z):
        """c(L z) = sqrt(g s) (m/s).

        Parameters
        ----------
        z : float or array_like
            As :meth:`s`.

        Returns
        -------
        float ndarray
        """
        return np.sqrt(self.g * self.s(z))


def rope_block_system(P, f=None, c=None, n_w=0, name="heavy-rope"):
    """The 2x2 system (2.1c) of one rope direction (Q0 = Q1 = -1); default without ODE and
    with c = 0 (the load held fixed: q(0, t) = 0).

    Parameters
    ----------
    P : RopeParameters
    f, c : callable, optional
        ``f(w, xm0, d)`` -> (n_w,) and ``c(w, xm0, d)`` -> (1,) of (2.1a), (2.1b); c must
        not depend on xm0 (the system is built with ``c_depends_on_xm0=False``).
    n_w : int
    name : str

    Returns
    -------
    HyperbolicSystem
        n_- = n_+ = 1, Lambda = diag(c/L, -c/L), A = [[0, -g/(4c)], [g/(4c), 0]].
    """
    lam = lambda z: np.array([P.speed(z) / P.L, -P.speed(z) / P.L])

    def A(z):
        z = np.atleast_1d(np.asarray(z, dtype=float))
        a = np.zeros((2, 2, z.size))
        k = P.g / (4.0 * P.speed(z))
        a[0, 1], a[1, 0] = -k, k
        return a

    f = f or (lambda w, xm0, d: np.zeros(0))
    c = c or (lambda w, xm0, d: np.zeros(1))
    return HyperbolicSystem(1, 1, lam, A, [[-1.0]], [[-1.0]], f, c, n_w=n_w,
                            c_depends_on_xm0=False, name=name)


def clamped_rope_mode(P, n=1):
    """n-th mode of one rope with both ends fixed (load held, tricopter at rest).

    g (s X')' + omega^2 X = 0 on [s0, sL], X(s0) = X(sL) = 0 (from (R1) with q = X cos wt);
    with a(s) = 2 omega sqrt(s/g): X = Y0(a0) J0(a) - J0(a0) Y0(a), the frequency the n-th
    root of Y0(a0) J0(aL) - J0(a0) Y0(aL).

    Parameters
    ----------
    P : RopeParameters
    n : int
        Mode number, >= 1 (roots are bracketed on a grid up to 50 n pi / Delta rad/s).

    Returns
    -------
    omega : float (rad/s)
    X, dX : callables s -> X(s), X'(s)
    """
    from scipy.optimize import brentq
    from scipy.special import j0, j1, y0, y1

    s0, sL, g = P.s0, P.sL, P.g
    a = lambda om, s: 2.0 * om * np.sqrt(s / g)
    D = lambda om: y0(a(om, s0)) * j0(a(om, sL)) - j0(a(om, s0)) * y0(a(om, sL))
    grid = np.linspace(1e-3, 50.0 * n * np.pi / P.Delta, 20000 * n)
    vals = D(grid)
    roots = [brentq(D, grid[k], grid[k + 1], xtol=1e-15, rtol=1e-15)
             for k in np.flatnonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)]
    om = roots[n - 1]
    A0, B0 = y0(a(om, s0)), -j0(a(om, s0))
    X = lambda s: A0 * j0(a(om, s)) + B0 * y0(a(om, s))
    dX = lambda s: -(om / np.sqrt(g * s)) * (A0 * j1(a(om, s)) + B0 * y1(a(om, s)))
    return om, X, dX


@njit(cache=True)
def smoothstep9(tau):
    """phi(tau) = tau^5 (126 - 420 tau + 540 tau^2 - 315 tau^3 + 70 tau^4) on [0, 1] and its
    first two derivatives (phi' .. phi'''' vanish at both ends; clamped outside).

    Parameters
    ----------
    tau : float

    Returns
    -------
    p, dp, ddp : float
        phi(tau), phi'(tau), phi''(tau) (0 or 1 and zeros outside (0, 1)).
    """
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    p = t2 * t2 * tau * (126.0 - 420.0 * tau + 540.0 * t2 - 315.0 * t2 * tau + 70.0 * t2 * t2)
    dp = 630.0 * t2 * t2 * (1.0 - tau) ** 4
    ddp = 2520.0 * t2 * tau * (1.0 - tau) ** 3 * (1.0 - 2.0 * tau)
    return p, dp, ddp


_MODEL_SOURCE = '''"""Generated by sbcontrol_core.hyperbolic.ropes.RopeModel (one parameter set)."""
import numpy as np
from numba import njit
from sbcontrol_core.hyperbolic.ropes import smoothstep9

l2, m, J, l, Z0, a0 = {l2}, {m}, {J}, {l}, {Z0}, {a0}
pa0, pa1, pa2, pb0, pb1, pb2 = {pa0}, {pa1}, {pa2}, {pb0}, {pb1}, {pb2}
t0, T, k0, k1 = {t0}, {T}, {k0}, {k1}
ia0 = 1.0 / a0


@njit(cache=True)
def pdot(w):
    """Attachment-point velocities (p1x, p1y, p2x, p2y)'."""
    st, ct, om = np.sin(w[2]), np.cos(w[2]), w[5]
    out = np.empty(4)
    out[0] = w[3] - l2 * st * om
    out[1] = w[4] + l2 * ct * om
    out[2] = w[3] + l2 * st * om
    out[3] = w[4] - l2 * ct * om
    return out


@njit(cache=True)
def f(w, xm0, d):
    """Rod (R2) with the rope forces F_i = Z0 (s0^(-1/4) x_-,i(0) - p_i'(w))."""
    F = Z0 * (ia0 * xm0 - pdot(w))
    st, ct = np.sin(w[2]), np.cos(w[2])
    out = np.empty(6)
    out[0], out[1], out[2] = w[3], w[4], w[5]
    out[3] = (F[0] + F[2]) / m
    out[4] = (F[1] + F[3]) / m
    out[5] = l2 * (ct * (F[1] - F[3]) - st * (F[0] - F[2])) / J
    return out


@njit(cache=True)
def c(w, xm0, d):
    """(2.1b): x_+(0) = -x_-(0) + 2 s0^(1/4) p'(w)."""
    return 2.0 * a0 * pdot(w)


@njit(cache=True)
def pose_reference(t):
    """Rest-to-rest pose reference: (pos, vel, acc), each (3,)."""
    p, dp, ddp = smoothstep9((t - t0) / T)
    pos = np.empty(3)
    vel = np.empty(3)
    acc = np.empty(3)
    for k, (a, b) in enumerate(((pa0, pb0), (pa1, pb1), (pa2, pb2))):
        pos[k] = a + (b - a) * p
        vel[k] = (b - a) * dp / T
        acc[k] = (b - a) * ddp / T ** 2
    return pos, vel, acc


@njit(cache=True)
def kappa(t, w):
    """Assumption 2.2: e'' + k1 e' + k0 e = 0 per pose coordinate, minimum-norm force
    allocation F_(1,2) = m a/2 +- (J a_theta / l)(-sin, cos)."""
    pos, vel, acc = pose_reference(t)
    a = np.empty(3)
    for k in range(3):
        a[k] = acc[k] - k1 * (w[3 + k] - vel[k]) - k0 * (w[k] - pos[k])
    st, ct = np.sin(w[2]), np.cos(w[2])
    tq = J * a[2] / l
    F = np.empty(4)
    F[0] = 0.5 * m * a[0] - tq * st
    F[1] = 0.5 * m * a[1] + tq * ct
    F[2] = 0.5 * m * a[0] + tq * st
    F[3] = 0.5 * m * a[1] - tq * ct
    return a0 * (F / Z0 + pdot(w))
'''


class RopeModel:
    """Rod + two heavy ropes: the stacked system (2.1), kappa (Assumption 2.2), reference.

    Parameters
    ----------
    P : RopeParameters
    pose_a, pose_b : (3,) rest poses (x_m, y_m, theta) before and after the transition
        (m, m, rad).
    t0, t1 : float
        Transition interval (s).
    k0, k1 : float
        Assigned pose error dynamics e'' + k1 e' + k0 e = 0 (1/s^2, 1/s).

    Attributes
    ----------
    f, c, kappa : numba functions f(w, xm0, d), c(w, xm0, d), kappa(t, w)
    pdot : numba function w -> (4,) attachment-point velocities (p1x, p1y, p2x, p2y)'
    pose_reference : numba function t -> (pos (3,), vel (3,), acc (3,))

    Raises
    ------
    SbcontrolError
        A pose of the wrong size or not finite, t0 >= t1 (or not finite), k0 or k1 not
        positive.
    """

    def __init__(self, P=None, pose_a=(0.0, 0.0, 0.0), pose_b=(1.0, 2.0, -np.pi / 2),
                 t0=2.0, t1=8.0, k0=4.0, k1=4.0):
        self.P = P = P or RopeParameters()
        self.pose_a = as_finite_vector("pose_a", pose_a, 3)
        self.pose_b = as_finite_vector("pose_b", pose_b, 3)
        self.t0, self.t1 = float(t0), float(t1)
        if not (np.isfinite(self.t0) and np.isfinite(self.t1) and self.t1 > self.t0):
            raise SbcontrolError(f"need finite t0 < t1, got t0={t0}, t1={t1}")
        self.k0, self.k1 = check_positive("k0", k0), check_positive("k1", k1)
        self._build()
        self._system = None

    def _build(self):
        """Bind f, c, kappa, pdot, pose_reference for these parameters: the module source
        :data:`_MODEL_SOURCE` with the numbers as literals, written once per parameter set
        to the cache directory and imported, so that numba caches the compiled functions
        (and the predictor, tag :attr:`tag`) on disk keyed by the numbers themselves."""
        P = self.P
        consts = dict(l2=0.5 * P.l, m=P.m, J=P.J, l=P.l, Z0=P.Z0, a0=P.s0 ** 0.25,
                      pa0=self.pose_a[0], pa1=self.pose_a[1], pa2=self.pose_a[2],
                      pb0=self.pose_b[0], pb1=self.pose_b[1], pb2=self.pose_b[2],
                      t0=self.t0, T=self.t1 - self.t0, k0=self.k0, k1=self.k1)
        src = _MODEL_SOURCE.format(**{k: repr(float(v)) for k, v in consts.items()})
        mod = load_generated(src, "sbcontrol_rope_", "ropes")
        self.tag = mod.__name__
        self.pdot, self.f, self.c = mod.pdot, mod.f, mod.c
        self.pose_reference, self.kappa = mod.pose_reference, mod.kappa

    # ------------------------------------------------------------------ the system (2.1)
    def system(self):
        """The stacked 8-component system with blocks (rope, direction), built once.

        Returns
        -------
        HyperbolicSystem
            n_- = n_+ = 4, n_w = 6, block b = components b and 4 + b; the same object on
            every call.
        """
        if self._system is None:
            P = self.P
            lam = lambda z: np.repeat(np.array([P.speed(z) / P.L, -P.speed(z) / P.L]), 4, axis=0)

            def A(z):
                z = np.atleast_1d(np.asarray(z, dtype=float))
                a = np.zeros((8, 8, z.size))
                k = P.g / (4.0 * P.speed(z))
                for b in range(4):
                    a[b, 4 + b], a[4 + b, b] = -k, k
                return a

            self._system = HyperbolicSystem(4, 4, lam, A, -np.eye(4), -np.eye(4), self.f, self.c,
                                            n_w=6, c_depends_on_xm0=False, name="rope-transport",
                                            blocks=np.tile(np.arange(4), 2))
        return self._system

    def w_reference(self, t):
        """w_r(t) = (pose_r, pose_r').

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        (6,) float ndarray
        """
        pos, vel, _ = self.pose_reference(float(t))
        return np.concatenate([pos, vel])

    def attachment_points(self, w):
        """Attachment points p_1, p_2 of pose w (m).

        Parameters
        ----------
        w : array_like
            Rod state; its first three entries (x_m, y_m, theta) are read.

        Returns
        -------
        (2, 2) float ndarray
            Rows p_1 = centre + (l/2)(cos, sin) theta and p_2 = centre - (l/2)(cos, sin).
        """
        x, y, th = float(w[0]), float(w[1]), float(w[2])
        d = 0.5 * self.P.l * np.array([np.cos(th), np.sin(th)])
        return np.array([[x, y] + d, [x, y] - d])

    def input_scale(self):
        """u = input_scale * r' (2.1d): 2 sL^{1/4}.

        Returns
        -------
        float
        """
        return 2.0 * self.P.sL ** 0.25

    def riemann_from_rope(self, slope, velocity=None):
        """x0(z) -> (8, m) from rope slopes q_zeta(L z) and velocities q_t(L z).

        Parameters
        ----------
        slope, velocity : callables z -> (4, m) in the order (1x, 1y, 2x, 2y) (1 and m/s);
            ``velocity`` default zero (rope at rest).

        Returns
        -------
        callable
            ``x0(z)`` for z of shape (m,) returns (8, m), as :class:`RopePlant` takes it.
        """
        P = self.P

        def x0(z):
            z = np.atleast_1d(np.asarray(z, dtype=float))
            qz = np.asarray(slope(z), dtype=float).reshape(4, z.size)
            v = np.zeros_like(qz) if velocity is None else np.asarray(velocity(z), float).reshape(4, z.size)
            a = P.s(z) ** 0.25
            cz = P.speed(z)
            return np.vstack([a * (v + cz * qz), a * (v - cz * qz)])
        return x0

    def half_sine_deflection(self, amplitude):
        """x0 of ropes at rest deflected by q(zeta) - q(0) = a sin(pi zeta/L)(1, 1)/sqrt 2.

        Parameters
        ----------
        amplitude : float
            a (m), the same for both ropes.

        Returns
        -------
        callable
            ``x0(z)`` -> (8, m) (see :meth:`riemann_from_rope`).
        """
        P = self.P
        e = np.array([1.0, 1.0, 1.0, 1.0]) / np.sqrt(2.0)
        return self.riemann_from_rope(
            lambda z: e[:, None] * (amplitude * np.pi / P.L) * np.cos(np.pi * np.atleast_1d(z))[None, :])

    def rope_slope(self, x, z):
        """q_zeta = (alpha - beta)/(2c) at z from Riemann samples x (8, m): (4, m).

        Parameters
        ----------
        x : (8, m) array_like
            Riemann samples (x_- then x_+, each in the order 1x, 1y, 2x, 2y).
        z : (m,) array_like
            Their points in [0, 1].

        Returns
        -------
        (4, m) float ndarray
            Slopes (1) in the order (1x, 1y, 2x, 2y).
        """
        P = self.P
        z = np.asarray(z, dtype=float)
        return P.s(z) ** -0.25 * (x[:4] - x[4:]) / (2.0 * P.speed(z))

    def rope_velocity(self, x, z):
        """q_t = (alpha + beta)/2 at z from Riemann samples x (8, m): (4, m).

        Parameters
        ----------
        x, z
            As :meth:`rope_slope`.

        Returns
        -------
        (4, m) float ndarray
            Velocities (m/s) in the order (1x, 1y, 2x, 2y).
        """
        return self.P.s(np.asarray(z, float)) ** -0.25 * (x[:4] + x[4:]) / 2.0

    def rope_offsets(self, x, z):
        """q(L z) - q(0) = int_0^{L z} q_zeta (trapezoid on the ascending samples z, from 0):
        (4, m) in the order (1x, 1y, 2x, 2y) (m).

        Parameters
        ----------
        x, z
            As :meth:`rope_slope`.

        Returns
        -------
        (4, m) float ndarray

        Raises
        ------
        SbcontrolError
            z not ascending or not starting at 0.
        """
        z = np.asarray(z, dtype=float)
        if z[0] != 0.0 or np.any(np.diff(z) <= 0):
            raise SbcontrolError("rope_offsets needs ascending samples starting at z = 0")
        qz = self.rope_slope(x, z)
        out = np.zeros_like(qz)
        out[:, 1:] = np.cumsum(0.5 * (qz[:, 1:] + qz[:, :-1]) * np.diff(z) * self.P.L, axis=1)
        return out

    def rope_energy(self, x, z):
        """sum over the ropes of (rho L / 4) int_0^1 s^{-1/2} (x_-^2 + x_+^2) dz (J), trapezoid
        on the samples z (m,) of x (8, m) (ascending).

        Parameters
        ----------
        x, z
            As :meth:`rope_slope`.

        Returns
        -------
        float
        """
        P = self.P
        dens = P.s(z) ** -0.5 * np.sum(np.asarray(x) ** 2, axis=0)
        return 0.25 * P.rho * P.L * float(np.sum(0.5 * (dens[1:] + dens[:-1]) * np.diff(z)))

    def rod_energy(self, w):
        """Kinetic energy of the rod (J).

        Parameters
        ----------
        w : (6,) array_like
            Rod state (x_m, y_m, theta, x_m', y_m', theta').

        Returns
        -------
        float
        """
        return 0.5 * self.P.m * (w[3] ** 2 + w[4] ** 2) + 0.5 * self.P.J * w[5] ** 2


class RopePlant(HyperbolicPlant):
    """The rod and its ropes; input: the tricopter velocities r' = (r1x, r1y, r2x, r2y)' (m/s).

    A :class:`HyperbolicPlant` of :meth:`RopeModel.system` (x: scaled Riemann variables)
    with ``u = 2 sL^{1/4} r'`` (2.1d) and the tricopter positions r (4,) as extra state,
    integrated exactly under the held velocity.

    Parameters
    ----------
    model : RopeModel
    w0 : (6,) initial rod state; x0 : callable z -> (8, m) (see :meth:`RopeModel.riemann_from_rope`)
    h : float
        Plant sub-step (s).
    r0 : (4,) initial tricopter positions, default the rope ends q(L, 0) = p(w0) + int q_zeta.
    sensor_average : bool
        As :class:`HyperbolicPlant`.

    Raises
    ------
    SbcontrolError
        As :class:`HyperbolicPlant`, or r0 of the wrong size or not finite.
    """

    _state_attrs = HyperbolicPlant._state_attrs + ("r",)

    def __init__(self, model, w0, x0, h, r0=None, sensor_average=False):
        self.model = model
        self._scale = model.input_scale()
        super().__init__(model.system(), w0, x0, h, sensor_average=sensor_average)
        if r0 is None:
            z = np.linspace(0.0, 1.0, 4001)
            X = np.asarray(x0(z), dtype=float)
            r0 = model.attachment_points(self._w0).ravel() + model.rope_offsets(X, z)[:, -1]
        self._r0 = as_finite_vector("r0", r0, 4)
        self.r = self._r0.copy()

    def reset(self):
        super().reset()
        self.r = getattr(self, "_r0", np.zeros(4)).copy()

    def step(self, u, dt, d=None):
        """Advance by ``dt`` with the tricopter velocities ``u`` (4,) (m/s) held.

        Parameters
        ----------
        u : (4,) array_like
            Tricopter velocities r' (m/s); the PDE input is 2 sL^{1/4} u.
        dt : float
            Step (s), > 0.
        d : array_like, optional
            As :meth:`HyperbolicPlant.step`.

        Raises
        ------
        SbcontrolError
            As :meth:`HyperbolicPlant.step` (state, including r, unchanged).
        """
        v = as_finite_vector("u (tricopter velocities)", u, 4)
        r = self.r + check_positive("dt", dt) * v
        super().step(self._scale * v, dt, d)
        self.r = r

    def fine_state(self, n=2001):
        """(z (n,), x (8, n)) on a uniform fine grid (by :meth:`evaluate`).

        Parameters
        ----------
        n : int
            Number of points of [0, 1].

        Returns
        -------
        z : (n,) float ndarray
        x : (8, n) float ndarray
        """
        z = np.linspace(0.0, 1.0, int(n))
        return z, self.evaluate(z)

    def energy(self, n=4001):
        """Total energy (J) of ropes and rod (conserved with the tricopters at rest).

        The rope part is the trapezoid rule on the characteristic-grid nodes.

        Parameters
        ----------
        n : int
            Unused (kept for the callers' signature).

        Returns
        -------
        float
        """
        out = 0.0
        P = self.model.P
        for k in range(self.n_x):
            zk, vk = self.component(k)
            dens = P.s(zk) ** -0.5 * vk ** 2
            out += 0.25 * P.rho * P.L * float(np.sum(0.5 * (dens[1:] + dens[:-1]) * np.diff(zk)))
        return out + self.model.rod_energy(self.w)

    def closure_defect(self, n=4001):
        """r - p(w) - int_0^L q_zeta (4,) (m): zero for the exact solution (q(L) = r).

        Parameters
        ----------
        n : int
            Points of the fine grid of the integral (:meth:`fine_state`).

        Returns
        -------
        (4,) float ndarray
        """
        z, x = self.fine_state(n)
        return (self.r - self.model.attachment_points(self.w).ravel()
                - self.model.rope_offsets(x, z)[:, -1])


class RopeController(Controller):
    """Solution-based controller (thesis Ch. 2) of the rod and ropes; output: the tricopter
    velocities r' = u / (2 sL^{1/4}) (m/s), u from (2.21) with the block-diagonal kernel.

    Parameters
    ----------
    model : RopeModel
    M : int
        Samples x(z_j), z_j = j/M, of the eight Riemann components.
    kernel : BacksteppingKernel, optional
        Default :func:`~sbcontrol_core.hyperbolic.blocks.load_or_solve_block_kernel` (N=100).
    **options
        ``dtau``, ``cascaded``, ``average``, ``scheme`` of :class:`HyperbolicController`.

    Raises
    ------
    SbcontrolError
        As :class:`HyperbolicController`.
    KernelError
        No kernel given and its solve failed.
    """

    _state_attrs = ()

    def __init__(self, model, M, kernel=None, **options):
        from .blocks import load_or_solve_block_kernel
        from .controller import SolutionBasedController
        system = model.system()
        kernel = kernel if kernel is not None else load_or_solve_block_kernel(system, 100)
        self.model, self.M, self.n_u = model, int(M), 4
        self._scale = model.input_scale()
        self.inner = SolutionBasedController(system, model.kappa, M, kernel=kernel,
                                             tag=model.tag, **options)

    def control(self, t, w, x):
        """Tricopter velocities r' = u / (2 sL^{1/4}) with u of (2.21).

        Parameters
        ----------
        t : float
            Sample instant (s).
        w : (6,) array_like
            Rod state.
        x : (8, M + 1) array_like
            Riemann samples at z_j = j/M.

        Returns
        -------
        (4,) float ndarray
            m/s.

        Raises
        ------
        SbcontrolError
            As :meth:`HyperbolicController.control`.
        """
        return self.inner.control(t, w, x) / self._scale


class NominalInputController(Controller):
    """Open loop: the nominal input for zero initial errors (``--set loop=open``).

    Runs the closed loop of :class:`RopeController` on an internal nominal plant started on
    the reference (w(0) = w_r(0), ropes at rest, tricopters above the attachment points) and
    returns its input at the requested instants, ignoring the measurements.  The nominal
    loop is advanced to each requested t with its last input held (the same sampling as the
    caller's); a t before the last one restarts it from t = 0.

    Parameters
    ----------
    model : RopeModel
    M, kernel, options : as :class:`RopeController`
    h : float
        Sub-step of the nominal plant (s).
    """

    def __init__(self, model, M, kernel=None, h=5e-3, **options):
        self.model, self.M, self.n_u = model, int(M), 4
        self.feedback = RopeController(model, M, kernel, **options)
        w0 = model.w_reference(0.0)
        self.nominal = RopePlant(model, w0, lambda z: np.zeros((8, np.size(z))), h)
        self.reset()

    def reset(self):
        self.nominal.reset()
        self._t, self._u = 0.0, None

    def get_state(self):
        """The nominal loop's state.

        Returns
        -------
        dict
            ``t`` (time of the nominal plant), ``u`` (its held input or None) and
            ``plant`` (the nominal plant's :meth:`~HyperbolicPlant.get_state`).
        """
        return {"t": self._t, "u": None if self._u is None else self._u.copy(),
                "plant": self.nominal.get_state()}

    def set_state(self, state):
        """Restore a state of :meth:`get_state`.

        Parameters
        ----------
        state : dict
            Only ``state["plant"]`` is checked (by the nominal plant's ``set_state``); a
            missing key raises KeyError.

        Raises
        ------
        SbcontrolError
            The plant state does not match.
        """
        self.nominal.set_state(state["plant"])
        self._t, self._u = state["t"], None if state["u"] is None else np.array(state["u"])

    def control(self, t, w, x):
        """The nominal input at ``t`` (the measurements are ignored).

        Parameters
        ----------
        t : float
            Sample instant (s), finite and >= 0; an earlier t than the last restarts the
            nominal loop from 0.
        w, x : array_like
            Ignored.

        Returns
        -------
        (4,) float ndarray
            Tricopter velocities (m/s).

        Raises
        ------
        SbcontrolError
            t not finite or negative.
        """
        t = float(t)
        if not np.isfinite(t) or t < 0.0:
            raise SbcontrolError(f"t must be finite and >= 0, got {t}")
        if self._u is None or t < self._t - 1e-12:
            self.reset()
            self._u = self._evaluate(0.0)
        if t > self._t + 1e-12:
            self.nominal.step(self._u, t - self._t)
            self._t = t
            self._u = self._evaluate(t)
        return self._u.copy()

    def _evaluate(self, t):
        out = self.nominal.outputs(self.M)
        return np.asarray(self.feedback.control(t, out.w, out.x), dtype=float)
