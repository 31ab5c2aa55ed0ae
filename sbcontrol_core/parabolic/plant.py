"""Simulator of the parabolic PDE-ODE cascade (thesis (3.31), CSL (1)).

Space: Chebyshev collocation on N + 1 Gauss–Lobatto points of [0, 1]
(spectral, i.e. exponentially convergent for the analytic solutions of this
class).  The boundary values are eliminated algebraically, leaving the linear
time-invariant system  v' = A v + B u  for the interior nodal values.

Time: the input is held over each step (zero-order hold), so the PDE part is
integrated *exactly* by the matrix exponential of the augmented system
[[A, B], [0, 0]] dt — no CFL restriction, any step is stable.  The cascade
structure (the PDE does not see w) lets the ODE w' = f(w, y(t)) be integrated
afterwards by classical RK4 on sub-steps h <= h_max, with the boundary signal
y(t) evaluated exactly at every stage time (4th order in h).

Optionally the input is a polynomial over the step, given by its derivatives at
the step start (as FMI 2's input derivatives): u(t + s) = Σ_m u^(m) s^m / m!.
The input then joins the augmented system as a nilpotent chain, so the step
stays exact.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import BarycentricInterpolator
from scipy.linalg import expm

from ..base import (ContinuousStatePlant, Plant, PlantOutputs, SbcontrolError, is_finite_array,
                    as_finite_vector, check_finite, check_positive, check_sample_count,
                    check_substeps, flush_tiny)
from .system import ParabolicSystem

__all__ = ["ParabolicPlant", "chebyshev_grid", "chebyshev_weights"]


def chebyshev_weights(N):
    """Barycentric weights of the N+1 Gauss–Lobatto points: (-1)^j, halved at the ends.

    Closed form (Berrut & Trefethen 2004): exact and deterministic (scipy would
    otherwise compute them with a random node ordering, changing the last bits
    from one construction to the next).

    Parameters
    ----------
    N : int
        Chebyshev degree.

    Returns
    -------
    (N + 1,) float ndarray

    Examples
    --------
    >>> chebyshev_weights(3)
    array([ 0.5, -1. ,  1. , -0.5])
    """
    w = (-1.0) ** np.arange(N + 1)
    w[[0, -1]] *= 0.5
    return w


def chebyshev_grid(N):
    """Gauss–Lobatto points z_i = (1 - cos(iπ/N))/2 on [0, 1] and d/dz matrix.

    Parameters
    ----------
    N : int
        Chebyshev degree (N + 1 points).

    Returns
    -------
    z : (N + 1,) float ndarray
        Increasing, z_0 = 0, z_N = 1.
    D : (N + 1, N + 1) float ndarray
        Differentiation matrix: ``D @ p(z)`` is p'(z) for polynomials of degree <= N.
    """
    i = np.arange(N + 1)
    xi = np.cos(np.pi * i / N)                     # 1 .. -1
    c = np.where((i == 0) | (i == N), 2.0, 1.0) * (-1.0) ** i
    X = xi[:, None] - xi[None, :]
    D = np.outer(c, 1.0 / c) / (X + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    # reorder to increasing z and scale d/dxi -> d/dz (z = (1 - xi)/2 reversed)
    z = (1.0 - xi) / 2.0
    # z increasing with i already: z_0 = 0, z_N = 1;  dz = -dxi/2 -> d/dz = -2 d/dxi
    return z, -2.0 * D


class ParabolicPlant(Plant, ContinuousStatePlant):
    """Stateful simulator: ``step(u, dt)``, ``outputs(M)``, snapshots.

    Parameters
    ----------
    system : ParabolicSystem
    w0 : (n_w,) array_like
        Initial ODE state (empty or None if n_w = 0).
    x0 : callable or (N+1,) array_like
        Initial PDE profile x0(z) (vectorised callable) or nodal values on the
        Chebyshev grid.  Should satisfy the z = 0 boundary condition.
    N : int
        Chebyshev degree (spatial resolution); 32–48 resolves the examples to
        ~1e-10.
    h_max : float
        Largest RK4 sub-step (s) of the ODE integration.
    u0 : float, optional
        Boundary value assumed before the first step (only used for the outputs
        at t = 0); defaults to the boundary value of x0 (compatible data).

    Raises
    ------
    SbcontrolError
        ``system`` not a ParabolicSystem, N not an integer >= 4, h_max not positive,
        w0/x0 of the wrong size or not finite, or f(w, y) failing on the initial data.
    """

    #: exact for any input polynomial (nilpotent chain, module docstring); bounded so a
    #: step's augmented matrix stays small
    max_input_derivative_order = 8

    def __init__(self, system, w0, x0, N=40, h_max=1e-3, u0=None):
        if not isinstance(system, ParabolicSystem):
            raise SbcontrolError("system must be a ParabolicSystem")
        if int(N) != N or N < 4:
            raise SbcontrolError(f"Chebyshev degree N must be an integer >= 4, got {N!r}")
        self.system = system
        self.N = int(N)
        self.h_max = check_positive("h_max", h_max)
        self.n_u, self.n_w, self.n_x, self.n_y = 1, system.n_w, 1, 1
        z, D = chebyshev_grid(self.N)
        self.z_nodes, self.D = z, D
        D2 = D @ D
        n = self.N + 1
        # boundary rows: value (Dirichlet) or derivative (Neumann)
        e0, e1 = np.eye(n)[0], np.eye(n)[-1]
        row0 = e0 if system.boundary0 == "dirichlet" else D[0]
        row1 = e1 if system.actuation == "dirichlet" else D[-1]
        # solve [row0; row1] v = [0; u] for the boundary values v_0, v_N
        Bb = np.stack([row0[[0, n - 1]], row1[[0, n - 1]]])           # (2, 2)
        Bi = np.stack([row0[1:-1], row1[1:-1]])                         # (2, n-2)
        Binv = np.linalg.inv(Bb)
        E = -Binv @ Bi                                                  # vb = E vi + e u
        e = Binv @ np.array([0.0, 1.0])
        # full nodal vector v = P vi + q u
        P = np.zeros((n, n - 2))
        P[1:-1] = np.eye(n - 2)
        P[[0, n - 1]] = E
        q = np.zeros(n)
        q[[0, n - 1]] = e
        self._P, self._q = P, q
        self.A = (D2 @ P)[1:-1] + system.r * np.eye(n - 2)
        self.B = (D2 @ q)[1:-1]
        # the boundary signal the ODE sees: y = x_z(0) (Dirichlet) or x(0) (Neumann)
        cy = D[0] if system.boundary0 == "dirichlet" else e0
        self._cy_i, self._cy_u = cy @ P, cy @ q
        self._bary = chebyshev_weights(self.N)
        self._dense = self._interpolator(np.eye(n))(np.linspace(0.0, 1.0, 401))
        self._sample_cache = {}
        self._step_cache = {}
        w0 = as_finite_vector("w0", () if w0 is None else w0, self.n_w)
        if callable(x0):
            v0 = check_finite("x0(z)", np.asarray(x0(z), dtype=float).reshape(-1))
            if v0.size != n:
                raise SbcontrolError(f"x0(z) must return {n} values for {n} nodes")
        else:
            v0 = as_finite_vector("x0", x0, n)
        self._initial = (w0.copy(), v0[1:-1].copy(),
                         float(v0[-1] if system.actuation == "dirichlet" else (D[-1] @ v0))
                         if u0 is None else float(u0))
        self._state_attrs = ("t", "w", "v", "u_last")
        self.reset()
        system.rhs(self.w, self.y())   # validate f on the initial data

    # state ---------------------------------------------------------------
    def reset(self):
        self.t = 0.0
        self.w = self._initial[0].copy()
        self.v = self._initial[1].copy()           # interior nodal values
        self.u_last = self._initial[2]

    def nodal_values(self):
        """x at the Chebyshev nodes ``z_nodes`` (boundaries from the held input).

        Returns
        -------
        (N + 1,) float ndarray
        """
        return self._P @ self.v + self._q * self.u_last

    def y(self):
        """Boundary signal driving the ODE: x_z(0, t) (Dirichlet) or x(0, t).

        Returns
        -------
        float
        """
        return float(self._cy_i @ self.v + self._cy_u * self.u_last)

    def _interpolator(self, values):
        return BarycentricInterpolator(self.z_nodes, values, wi=self._bary)

    def evaluate(self, z):
        """x(z, t) at arbitrary points z in [0, 1] (spectral interpolation).

        Parameters
        ----------
        z : float or array_like
            Points in [0, 1].

        Returns
        -------
        float ndarray
            Of the shape of ``z``.
        """
        return self._interpolator(self.nodal_values())(np.asarray(z, float))

    def outputs(self, M):
        """Sampled outputs at z_j = j/M (see :meth:`Plant.outputs`).

        Parameters
        ----------
        M : int
            Sample count, >= 1.

        Returns
        -------
        PlantOutputs
            ``x`` (1, M + 1) interpolated from the nodes, ``y`` (1,), ``x_inf`` the max of
            |x| on 401 equidistant points.

        Raises
        ------
        SbcontrolError
            M not an integer >= 1.
        """
        M = check_sample_count(M)
        S = self._sample_cache.get(M)
        if S is None:
            zj = np.arange(M + 1) / M
            S = self._interpolator(np.eye(self.N + 1))(zj)
            self._sample_cache[M] = S
        v = self.nodal_values()
        return PlantOutputs(w=self.w.copy(), x=(S @ v)[None, :], y=np.array([self.y()]),
                            x_inf=float(np.max(np.abs(self._dense @ v))))

    # continuous-state view (FMI model exchange) ------------------------------
    def continuous_state(self):
        """Continuous state s = [w, interior nodal values v] of the semi-discretisation.

        Returns
        -------
        (n_w + N - 1,) float ndarray
        """
        return np.concatenate([self.w, self.v])

    def set_continuous_state(self, s, u):
        """Set s = [w, v] and the boundary input u (outputs follow them).

        Parameters
        ----------
        s : (n_w + N - 1,) array_like
        u : float or (1,) array_like

        Raises
        ------
        SbcontrolError
            Wrong size or not finite.
        """
        s = check_finite("state", s).reshape(-1)
        if s.size != self.n_w + self.v.size:
            raise SbcontrolError(f"state must have {self.n_w + self.v.size} entries, got {s.size}")
        self.w, self.v = s[: self.n_w].copy(), s[self.n_w:].copy()
        self.u_last = float(as_finite_vector("u", u, 1)[0])

    def state_derivative(self, u):
        """ds/dt = [f(w, y), A v + B u] with y = c·v + c_u u (what ``step`` integrates).

        Parameters
        ----------
        u : float or (1,) array_like
            Boundary input.

        Returns
        -------
        (n_w + N - 1,) float ndarray

        Raises
        ------
        SbcontrolError
            u not finite, or f(w, y) raising or returning a bad value.
        """
        u = float(as_finite_vector("u", u, 1)[0])
        y = float(self._cy_i @ self.v + self._cy_u * u)
        return np.concatenate([self.system.rhs(self.w, y), self.A @ self.v + self.B * u])

    # time stepping ---------------------------------------------------------
    def _step_data(self, dt, p=0):
        key = (float(dt), p)
        data = self._step_cache.get(key)
        if data is not None:
            return data
        if p:
            data = self._poly_step_data(dt, p)
        else:
            n_sub = self._n_sub(dt)
            h = dt / n_sub
            m = self.A.shape[0]
            aug = np.zeros((m + 1, m + 1))
            aug[:m, :m], aug[:m, m] = self.A, self.B
            half = expm(aug * (h / 2))
            # exact state at every RK stage time s = i h / 2, i = 0..2 n_sub
            Ys = np.empty((2 * n_sub + 1, m + 1))
            powv = np.eye(m + 1)
            for i in range(2 * n_sub + 1):
                Ys[i] = np.append(self._cy_i, 0.0) @ powv
                Ys[i, m] += self._cy_u
                powv = half @ powv
            full = np.linalg.matrix_power(half, 2 * n_sub)
            data = (n_sub, h, full[:m, :m], full[:m, m], Ys[:, :m], Ys[:, m])
        if len(self._step_cache) > 16:
            self._step_cache.clear()
        self._step_cache[key] = data
        return data

    def _n_sub(self, dt):
        """RK4 sub-steps of the ODE (none needed without an ODE)."""
        n = max(1, math.ceil(dt / self.h_max - 1e-12)) if self.n_w else 1
        check_substeps(n, dt, self.h_max)        # bounded work and memory per step
        return n

    def _poly_step_data(self, dt, p):
        """Step data for a degree-p input polynomial: chain ξ_i' = ξ_{i+1}, ξ_0 = u."""
        n_sub = self._n_sub(dt)
        h = dt / n_sub
        m = self.A.shape[0]
        aug = np.zeros((m + p + 1, m + p + 1))
        aug[:m, :m], aug[:m, m] = self.A, self.B
        aug[m + np.arange(p), m + 1 + np.arange(p)] = 1.0
        half = expm(aug * (h / 2))
        row = np.concatenate([self._cy_i, [self._cy_u], np.zeros(p)])
        Ys = np.empty((2 * n_sub + 1, m + p + 1))
        powv = np.eye(m + p + 1)
        for i in range(2 * n_sub + 1):
            Ys[i] = row @ powv
            powv = half @ powv
        full = np.linalg.matrix_power(half, 2 * n_sub)
        # (.., Gam (m, p+1), .., end: input value at the step end from ξ(0))
        return (n_sub, h, full[:m, :m], full[:m, m:], Ys[:, :m], Ys[:, m:], full[m, m:])

    def step(self, u, dt, derivatives=None):
        """Advance by ``dt`` with x(1, t) = u (or x_z(1, t) = u) held constant.

        ``derivatives`` (p,), optional: u', u'', ..., u^(p) at the step start; the
        input is then the polynomial u(t + s) = u + Σ_m u^(m) s^m / m! over the step.

        Parameters
        ----------
        u : float or (1,) array_like
            Boundary input.
        dt : float
            Step (s), > 0; the ODE takes ceil(dt / h_max) RK4 sub-steps.
        derivatives : (p,) array_like, optional
            p <= ``max_input_derivative_order`` (8).

        Raises
        ------
        SbcontrolError
            Non-finite input, dt not positive, more than 8 derivatives, or a
            non-finite state after the step (state unchanged).
        StepRejected
            More than MAX_SUBSTEPS sub-steps needed.
        """
        u = float(as_finite_vector("u", u, 1)[0])
        dt = check_positive("dt", dt)
        if derivatives is not None and np.size(derivatives):
            derivatives = as_finite_vector("derivatives", derivatives)
            if derivatives.size > self.max_input_derivative_order:
                raise SbcontrolError(f"{derivatives.size} input derivatives; at most "
                                     f"{self.max_input_derivative_order} are accepted")
            return self._step_poly(u, dt, derivatives)
        n_sub, h, Phi, Gam, Yv, Yu = self._step_data(dt)
        if not self.n_w:                              # no ODE: the PDE step is all
            self._commit(self.w, Phi @ self.v + Gam * u, u, dt)
            return
        ys = Yv @ self.v + Yu * u                     # y at all stage times, exact
        # At s = 0 the input jump u_last -> u has not yet reached z = 0 (the heat kernel
        # is ~exp(-1/4s)); the collocation polynomial would feel it at once through its
        # global stencil (an O(|u - u_last|) artefact lasting ~1/N^4), which costs RK4 an
        # O(h) error.  Use the pre-jump boundary signal there.
        ys[0] += self._cy_u * (self.u_last - u)
        w = self._rk4(ys, n_sub, h)
        v = Phi @ self.v + Gam * u
        self._commit(w, v, u, dt)

    def _step_poly(self, u, dt, derivatives):
        p = derivatives.size
        n_sub, h, Phi, Gam, Yv, Yxi, end = self._step_data(dt, p)
        xi = np.concatenate([[u], derivatives])       # chain state ξ(0) = (u, u', .., u^(p))
        w = self.w
        if self.n_w:
            ys = Yv @ self.v + Yxi @ xi
            ys[0] += self._cy_u * (self.u_last - u)   # pre-jump boundary signal (see step)
            w = self._rk4(ys, n_sub, h)
        v = Phi @ self.v + Gam @ xi
        self._commit(w, v, float(end @ xi), dt)

    def _rk4(self, ys, n_sub, h):
        w = self.w
        rhs = self.system.rhs
        for i in range(n_sub):                        # classical RK4
            y0, y1, y2 = ys[2 * i], ys[2 * i + 1], ys[2 * i + 2]
            k1 = rhs(w, y0)
            k2 = rhs(w + 0.5 * h * k1, y1)
            k3 = rhs(w + 0.5 * h * k2, y1)
            k4 = rhs(w + h * k3, y2)
            w = w + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return w

    def _commit(self, w, v, u_end, dt):
        if not (is_finite_array(w) and is_finite_array(v) and math.isfinite(u_end)):
            raise SbcontrolError(f"state became non-finite in the step from t={self.t}; "
                                 "state left unchanged")
        self.w, self.v, self.u_last = flush_tiny(np.array(w, dtype=float)), flush_tiny(v), u_end
        self.t += dt
