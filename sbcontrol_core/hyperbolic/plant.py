"""Plant simulator for class (2.1): method of characteristics on characteristic grids.

Every PDE component k lives on its own grid in the travel time r to its outflow
boundary (r = phi_k^-(z) for x_-, r = Delta_k^+ - phi_k^+(z) for x_+, see (2.4)),
with nodes r_m = Delta_k - m h, m = 0..K_k (the inflow boundary is node 0, r_K in (0, h])
plus the outflow node r = 0.  Over one sub-step h the transport is an *exact* shift by
one node and the boundary values (2.1b)/(2.1d) enter exactly at the sub-step instants;
only the outflow node is interpolated (cubic Lagrange).  The source
A(z) x (2.1c) is integrated along the characteristic by Heun's method (trapezoid in time,
predictor-corrector) with the other components linearly interpolated onto the grid of
component k; the ODE (2.1a) by Heun's method on the same sub-steps.  Second order for
smooth solutions (measured in the tests).  Jumps (from an incompatible input) are
transported exactly between nodes.  With a sub-step equal to the sample time the
actuated boundary value is exactly Q1 x_+(1, t_k) + u_k at every sample, as the
controller assumes; with finer sub-steps a jump of x_+ that reaches z = 1 between two
samples produces, as in the continuous plant, a pulse shorter than one sample in x_-.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from ..base import (Plant, PlantOutputs, SbcontrolError, as_finite_vector, check_finite,
                    StepRejected, check_positive, check_sample_count, check_substeps,
                    flush_tiny)
from ..linalg import matvec, row_bands

__all__ = ["HyperbolicPlant"]


def _lagrange4(zs, x):
    """4-point Lagrange stencils on the ascending nodes ``zs`` for the points ``x``.

    Returns indices (m, 4) into ``zs`` and weights (m, 4) (one-sided at the ends).
    """
    L = zs.size
    pos = np.clip(np.searchsorted(zs, x, side="right") - 2, 0, L - 4)
    idx = pos[:, None] + np.arange(4)[None, :]
    zz = zs[idx]
    w = np.ones((x.size, 4))
    for a in range(4):
        for b in range(4):
            if a != b:
                w[:, a] *= (x - zz[:, b]) / (zz[:, a] - zz[:, b])
    return idx, w


class HyperbolicPlant(Plant):
    """Simulator of the PDE-ODE system (2.1) with zero-order-hold input.

    Parameters
    ----------
    system : HyperbolicSystem
    w0 : array_like (n_w,)
        Initial ODE state.
    x0 : callable
        ``x0(z)`` for z of shape (m,) returns the initial PDE state, shape (n, m).
    h : float
        Nominal simulation sub-step (s); it fixes the characteristic grids (about
        Delta_k / h nodes per component).  ``step(u, dt)`` accepts any dt: a multiple of
        the current sub-step is done on the current grids; otherwise the plant moves to
        the sub-step dt / ceil(dt / h) (grids cached per sub-step, the state carried over
        along z once per change of step size by the interpolation of :meth:`evaluate`),
        down to h / 16.
    d : callable, optional
        Disturbance ``d(t)`` -> (n_d,) (default zero).
    d_hold : bool
        Hold ``d(t)`` at its value at the start of every ``step`` (the disturbance reaches
        the plant sampled and held, as a signal-source FMU delivers it) instead of
        evaluating it at every sub-step.
    cubic_outputs : bool
        Sample ``outputs(M)["x"]`` by cubic splines through the grid nodes (default) or
        linearly.
    sensor_average : bool
        Report in ``outputs(M)["x"]`` the average of x over [z_j - 1/(2M), z_j + 1/(2M)] at
        the interior points (a sensor with aperture 1/M, i.e. an anti-aliasing filter when
        M is coarser than the plant grid) instead of point values; z = 0 and z = 1 stay
        point values.

    Raises
    ------
    SbcontrolError
        h not positive or larger than a third of the shortest travel time, w0 of the
        wrong size, x0 not callable or returning the wrong shape or non-finite values.
    """

    _state_attrs = ("t", "X", "w", "h")
    MIN_SUBSTEP_FRACTION = 1.0 / 16          # smallest sub-step: h / 16 (grid memory)
    _GRID_ATTRS = ("z_nodes", "alpha", "off", "L", "i_bnd", "i_out", "i_K", "i_Km1", "i_tgt",
                   "i_src", "_cT", "_cC", "_cI0", "i_foot", "w_foot")

    def __init__(self, system, w0, x0, h, d=None, cubic_outputs=True, sensor_average=False,
                 d_hold=False):
        self.system = system
        self.cubic_outputs = bool(cubic_outputs)
        self.sensor_average = bool(sensor_average)
        self._sample_cache = {}
        self.h = self._h0 = check_positive("h", h)
        self._grid_cache = {}
        self.n_u = system.n_minus
        self.n_w = system.n_w
        self.n_x = system.n
        self.n_y = system.n_minus
        self._d = d
        self.d_hold = bool(d_hold)
        self._d_held = None
        self._w0 = as_finite_vector("w0", w0, system.n_w)
        if not callable(x0):
            raise SbcontrolError("x0 must be a callable x0(z) -> (n, m)")
        self._build_grids()
        self._grid_cache[self.h] = {a: getattr(self, a) for a in self._GRID_ATTRS}
        X0 = np.empty(self.L)
        for k in range(system.n):
            vals = check_finite("x0(z)", np.asarray(x0(self.z_nodes[k]), dtype=float))
            if vals.shape != (system.n, self.z_nodes[k].size):
                raise SbcontrolError(f"x0(z) must return shape (n, m), got {vals.shape}")
            X0[self.off[k]:self.off[k + 1]] = vals[k]
        self._X0 = X0
        self.reset()

    # ------------------------------------------------------------------ grids
    def _use_substep(self, h, carry_state=True):
        """Switch to the characteristic grids of sub-step ``h`` (cached); with
        ``carry_state`` the PDE state is interpolated onto the new nodes (as :meth:`evaluate`)."""
        if h == self.h and hasattr(self, "L"):
            return
        pieces = [self.component(k) for k in range(self.n_x)] if carry_state else None
        key = float(h)
        grids = self._grid_cache.get(key)
        old_h = self.h
        if grids is None:
            self.h = key
            try:
                self._build_grids()
            except BaseException:
                self.h = old_h
                raise
            grids = {a: getattr(self, a) for a in self._GRID_ATTRS}
            if len(self._grid_cache) > 8:
                self._grid_cache.clear()
            self._grid_cache[key] = grids
        else:
            for a, v in grids.items():
                setattr(self, a, v)
        self.h = key
        if carry_state:
            X = np.empty(self.L)
            for k, (zk, vk) in enumerate(pieces):    # as evaluate(): cubic or linear
                X[self.off[k]:self.off[k + 1]] = (
                    CubicSpline(zk, vk)(self.z_nodes[k]) if self.cubic_outputs
                    else np.interp(self.z_nodes[k], zk, vk))
            self.X = X

    def _substep_for(self, dt):
        """(sub-step, count) for a step of ``dt``: the current grids if dt is a multiple
        of their sub-step, else the nominal h, else dt / ceil(dt / h)."""
        for h in (self.h, self._h0):
            n = int(round(dt / h))
            if n >= 1 and abs(n * h - dt) <= 1e-9 * dt + 1e-13:
                return h, n
        n = int(np.ceil(dt / self._h0 - 1e-9))
        h = dt / n
        if h < self.MIN_SUBSTEP_FRACTION * self._h0 * (1 - 1e-12):
            raise StepRejected(f"step dt={dt:g} is shorter than the smallest sub-step "
                               f"h/16 = {self._h0 / 16:g} of this plant (nominal h = "
                               f"{self._h0:g}); construct it with a smaller h (plant_h)")
        return h, n

    def _build_grids(self):
        sys_, h = self.system, self.h
        n, nm = sys_.n, sys_.n_minus
        D = np.abs(sys_.phi1)
        if np.any(D < 3.0 * h):
            raise SbcontrolError(f"sub-step h={h} too large: need h <= min travel time / 3 = {D.min() / 3:.4g}")
        self.z_nodes = []
        self.alpha = np.empty(n)
        off = [0]
        for k in range(n):
            K = int(np.ceil(D[k] / h - 1e-9)) - 1
            r = np.concatenate([D[k] - h * np.arange(K + 1), [0.0]])   # inflow .. outflow
            phis = r if k < nm else r - D[k]
            z = np.clip(sys_.psi(k, phis), 0.0, 1.0)
            z[0] = 1.0 if k < nm else 0.0
            z[-1] = 0.0 if k < nm else 1.0
            self.z_nodes.append(z)
            # the characteristic reaching the outflow at t + h starts at r = h at time t,
            # between node K (r_K in (0, h]) and node K - 1
            self.alpha[k] = (h - r[K]) / h
            off.append(off[-1] + K + 2)
        self.off = np.array(off)
        self.L = off[-1]
        o = self.off
        self.i_bnd = o[:-1].copy()                    # inflow boundary nodes (r = Delta)
        self.i_out = o[1:] - 1                        # outflow nodes (r = 0)
        self.i_K = o[1:] - 2                          # last regular node, r_K in (0, h]
        self.i_Km1 = o[1:] - 3
        tgt, src = [], []
        for k in range(n):
            tgt.append(np.arange(o[k] + 1, o[k + 1] - 1))
            src.append(np.arange(o[k] + 1, o[k + 1] - 1) - 1)
        self.i_tgt = np.concatenate(tgt)
        self.i_src = np.concatenate(src)
        # coupling S_k(z) = sum_j a_kj(z) x_j(z) at the nodes of k: linear interpolation
        T, C, I0 = [], [], []
        for k in range(n):
            zk = self.z_nodes[k]
            Ak = sys_.coupling(zk)
            for j in range(n):
                if j == k or not np.any(Ak[k, j]):
                    continue
                zj = self.z_nodes[j]
                order = np.argsort(zj, kind="stable")
                idx, wts = _lagrange4(zj[order], zk)
                for col in range(4):
                    T.append(o[k] + np.arange(zk.size))
                    C.append(Ak[k, j] * wts[:, col])
                    I0.append(o[j] + order[idx[:, col]])
        if T:
            self._cT, self._cC, self._cI0 = np.concatenate(T), np.concatenate(C), np.concatenate(I0)
        else:
            self._cT = self._cC = self._cI0 = None
        # outflow foot point r = h: cubic Lagrange on (r_out = 0, r_K, r_K + h, r_K + 2 h)
        self.i_foot = np.stack([o[1:] - 1, o[1:] - 2, o[1:] - 3, o[1:] - 4], axis=1)
        self.w_foot = np.empty((n, 4))
        for k in range(n):
            rK = h * (1.0 - self.alpha[k])
            nodes = np.array([0.0, rK, rK + h, rK + 2 * h])
            for a_ in range(4):
                others = np.delete(nodes, a_)
                self.w_foot[k, a_] = np.prod((h - others) / (nodes[a_] - others))

    def _source(self, X, t):
        """S_k = sum_j a_kj x_j at the nodes of every k (cubic Lagrange interpolation); ``t``
        is the time of X (a subclass's source may depend on it)."""
        if self._cT is None:
            return np.zeros(self.L)
        return np.bincount(self._cT, weights=self._cC * X[self._cI0], minlength=self.L)

    def _dist(self, t):
        if self.system.n_d == 0:
            return np.zeros(0)
        if self._d_held is not None:         # step(u, dt, d=...): d given from outside
            return self._d_held
        return as_finite_vector("d(t)", self._d(t) if self._d is not None else np.zeros(self.system.n_d),
                                self.system.n_d)

    def _set_boundary(self, X, w, u, t):
        """Inflow boundary nodes from (2.1b) and (2.1d) with the current outflow values."""
        sys_, nm = self.system, self.system.n_minus
        xm0 = X[self.i_out[:nm]]
        xp1 = X[self.i_out[nm:]]
        X[self.i_bnd[nm:]] = sys_.Q0 @ xm0 + np.asarray(sys_.c(w, xm0, self._dist(t)), float)
        X[self.i_bnd[:nm]] = sys_.Q1 @ xp1 + u

    # ------------------------------------------------------------------ Plant API
    def reset(self):
        self._use_substep(self._h0, carry_state=False)
        self.t = 0.0
        self.w = self._w0.copy()
        self.X = self._X0.copy()

    def state_template(self, state=None):
        """Layout of a state to restore: its sub-step ``h`` within the range :meth:`step`
        uses ([h/16, h] of the nominal h; a smaller one would build arbitrarily large
        grids) and ``X`` of the node count of that sub-step's grids.

        Parameters
        ----------
        state : dict, optional
            The state to be restored (its ``h`` decides the size of ``X``).

        Returns
        -------
        dict
            Template for :func:`~sbcontrol_core.state.check_state`.

        Raises
        ------
        SbcontrolError
            ``state["h"]`` outside [h/16, h].
        """
        from ..state import Range, check_state
        h0 = self._h0
        h_range = Range(h0, self.MIN_SUBSTEP_FRACTION * h0 * (1 - 1e-12), h0 * (1 + 1e-12))
        template, h = self.get_state(), self.h
        if "h" in template:
            template["h"] = h_range
            if isinstance(state, dict) and "h" in state:
                check_state(state["h"], h_range, f"{type(self).__name__}['h']")
                h = float(state["h"])
        if h != self.h:                       # node count of h's grids, then back
            old = self.h
            self._use_substep(h, carry_state=False)
            L = self.L
            self._use_substep(old, carry_state=False)
        else:
            L = self.L
        template["X"] = np.empty(L)
        return template

    def set_state(self, state):
        """Restore :meth:`get_state` (also onto the grids of the sub-step it was taken on);
        checked first (:meth:`state_template`), a bad state changes nothing.

        Parameters
        ----------
        state : dict
            As returned by :meth:`get_state` (keys ``t``, ``X``, ``w``, ``h``).

        Raises
        ------
        SbcontrolError
            The state does not match (keys, types, shapes, ``h`` range).
        """
        from ..state import check_object_state
        check_object_state(self, state)
        if "h" in self._state_attrs:
            self._use_substep(float(state["h"]), carry_state=False)
        super().set_state(state)

    def _substep(self, u):
        sys_, h, nm = self.system, self.h, self.system.n_minus
        X, w, t = self.X, self.w, self.t
        S0 = self._source(X, t)
        d0 = self._dist(t)
        f0 = np.asarray(sys_.f(w, X[self.i_out[:nm]], d0), float)
        Xo = np.sum(self.w_foot * X[self.i_foot], axis=1)       # foot of the outflow characteristic
        So = np.sum(self.w_foot * S0[self.i_foot], axis=1)
        # predictor (explicit Euler along the characteristics)
        Xp = np.empty_like(X)
        Xp[self.i_tgt] = X[self.i_src] + h * S0[self.i_src]
        Xp[self.i_out] = Xo + h * So
        wp = w + h * f0
        self._set_boundary(Xp, wp, u, t + h)
        # corrector (trapezoid along the characteristics, Heun for the ODE)
        S1 = self._source(Xp, t + h)
        Xn = np.empty_like(X)
        Xn[self.i_tgt] = X[self.i_src] + 0.5 * h * (S0[self.i_src] + S1[self.i_tgt])
        Xn[self.i_out] = Xo + 0.5 * h * (So + S1[self.i_out])
        f1 = np.asarray(sys_.f(wp, Xp[self.i_out[:nm]], self._dist(t + h)), float)
        wn = w + 0.5 * h * (f0 + f1)
        self._set_boundary(Xn, wn, u, t + h)
        self.X, self.w, self.t = Xn, wn, t + h

    def step(self, u, dt, d=None):
        """Advance by ``dt`` with ``u`` (n_-,) held constant.

        ``d`` (n_d,), optional: the disturbance held constant over the step (fed from
        outside, e.g. a signal-source FMU) instead of the plant's own ``d(t)``.

        Parameters
        ----------
        u : (n_-,) array_like
            Input of (2.1d).
        dt : float
            Step (s), > 0; done in sub-steps (see the class docstring).
        d : (n_d,) array_like, optional

        Raises
        ------
        StepRejected
            dt needs a sub-step below h/16 or more than MAX_SUBSTEPS sub-steps.
        SbcontrolError
            dt not positive, u or d of the wrong size or not finite, or a non-finite
            state after the step; the state is unchanged (also on any other exception).
        """
        dt = check_positive("dt", dt)
        u = as_finite_vector("u", u, self.n_u)
        if d is None and self.d_hold and self._d is not None:
            d = self._d(self.t)                       # sampled and held over the step
        d_held = None if d is None else as_finite_vector("d", d, self.system.n_d)
        h_sub, nsub = self._substep_for(dt)
        check_substeps(nsub, dt, h_sub)
        t_end = self.t + dt
        saved = (self.X.copy(), self.w.copy(), self.t, self.h)   # commit only after success
        try:
            self._use_substep(h_sub)
            # right limit of the actuated boundary value (2.1d) at the sample instant: the
            # time interpolation at the inflow cell then sees the new input only
            nm = self.system.n_minus
            self.X[self.i_bnd[:nm]] = self.system.Q1 @ self.X[self.i_out[nm:]] + u
            self._d_held = d_held
            for _ in range(nsub):
                self._substep(u)
            if not (np.all(np.isfinite(self.X)) and np.all(np.isfinite(self.w))):
                raise SbcontrolError(f"plant state became non-finite in the step from "
                                     f"t={saved[2]} (state unchanged)")
            flush_tiny(self.X)
            flush_tiny(self.w)
        except BaseException:
            self._use_substep(saved[3], carry_state=False)
            self.X, self.w, self.t = saved[:3]
            raise
        finally:
            self._d_held = None
        self.t = t_end

    def component(self, k):
        """(z, x_k) on the characteristic grid of component k (z ascending).

        Parameters
        ----------
        k : int
            Component index 0..n-1.

        Returns
        -------
        z, x_k : (K_k + 2,) float ndarray
            Nodes of the current grid and the values there (views, not copies).
        """
        z = self.z_nodes[k]
        v = self.X[self.off[k]:self.off[k + 1]]
        if z[0] > z[-1]:
            return z[::-1], v[::-1]
        return z, v

    def evaluate(self, z, cubic=None):
        """PDE state at arbitrary z, shape (n, m).

        ``cubic`` (default: the plant's ``cubic_outputs``) selects a cubic spline through
        the characteristic-grid nodes (fourth order where the state is smooth) instead of
        linear interpolation (second order, no overshoot at jumps).

        Parameters
        ----------
        z : float or (m,) array_like
            Points in [0, 1].
        cubic : bool, optional

        Returns
        -------
        (n, m) float ndarray
        """
        z = np.atleast_1d(np.asarray(z, dtype=float))
        cubic = self.cubic_outputs if cubic is None else cubic
        out = np.empty((self.n_x, z.size))
        for k in range(self.n_x):
            zk, vk = self.component(k)
            if cubic:
                out[k] = CubicSpline(zk, vk)(np.clip(z, 0.0, 1.0))
            else:
                out[k] = np.interp(z, zk, vk)
        return out

    def _sample_matrix(self, M):
        """Linear map X -> samples (n_x * (M+1),) of ``outputs`` (cached per M).

        The cubic spline, linear interpolation and the cell average of the
        piecewise-linear state are all linear in the nodal values, so their
        matrices are built once here (the same formulas as :meth:`evaluate` and the
        exact cell average of the piecewise-linear state, applied to the unit vectors) instead of rebuilding
        splines at every sample.
        """
        S = self._sample_cache.get((self.h, M))
        if S is not None:
            return S
        zs = np.arange(M + 1) / M
        S = np.zeros((self.n_x, M + 1, self.X.size))
        for k in range(self.n_x):
            z = self.z_nodes[k]
            cols = np.arange(self.off[k], self.off[k + 1])
            if z[0] > z[-1]:
                z, cols = z[::-1], cols[::-1]
            E = np.eye(z.size)
            if self.cubic_outputs:
                point = CubicSpline(z, E)(zs)
            else:
                point = np.stack([np.interp(zs, z, e) for e in E], axis=1)
            if self.sensor_average:
                half = 0.5 / M
                a, b = np.clip(zs - half, 0.0, 1.0), np.clip(zs + half, 0.0, 1.0)
                h = np.diff(z)
                F = np.vstack([np.zeros(z.size), np.cumsum(0.5 * (E[1:] + E[:-1]) * h[:, None], 0)])

                def prim(y):
                    m = np.clip(np.searchsorted(z, y, side="right") - 1, 0, z.size - 2)
                    dz = (y - z[m])[:, None]
                    slope = (E[m + 1] - E[m]) / h[m][:, None]
                    return F[m] + E[m] * dz + 0.5 * slope * dz * dz
                rows = (prim(b) - prim(a)) / np.maximum(b - a, 1e-300)[:, None]
                ends = (zs <= 0.0) | (zs >= 1.0)
                rows[ends] = point[ends]
            else:
                rows = point
            S[k][:, cols] = rows
        S = row_bands(S.reshape(self.n_x * (M + 1), self.X.size))   # a few nodes per sample
        if len(self._sample_cache) > 8:
            self._sample_cache.clear()
        self._sample_cache[(self.h, M)] = S
        return S

    def outputs(self, M):
        """Sampled outputs at z_j = j/M (see :meth:`Plant.outputs`).

        Parameters
        ----------
        M : int
            Sample count, >= 1.

        Returns
        -------
        PlantOutputs
            ``x`` (n, M + 1) (cubic/linear/averaged, see the class parameters), ``y`` =
            x_-(0, t) (n_-,), ``eta`` = x_+(1, t) (n_+,), ``x_inf`` the max of |x| over
            the grid nodes.

        Raises
        ------
        SbcontrolError
            M not an integer >= 1.
        """
        M = check_sample_count(M)
        nm = self.system.n_minus
        x = matvec(self._sample_matrix(M), self.X).reshape(self.n_x, M + 1)
        return PlantOutputs(w=self.w.copy(), x=x, y=self.X[self.i_out[:nm]].copy(),
                            x_inf=float(np.max(np.abs(self.X))),
                            eta=self.X[self.i_out[nm:]].copy())
