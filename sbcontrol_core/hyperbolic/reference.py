"""Reference trajectories (w_r, x_r, u_r) satisfying (2.6), for tracking (Assumption 2.2).

For a flat ODE (2.1a) a reference is planned in the flat output: w_r(t) and the boundary
value x_{-,r}(0, t) follow algebraically from the flat output and its derivatives.  The
PDE part then follows from the *spatial* Cauchy problem of (2.6): both boundary values at
z = 0 are known, x_{-,r}(0, t) and x_{+,r}(0, t) = Q0 x_{-,r}(0, t) + c(w_r, x_{-,r}(0, t))
(2.6b), and along the characteristic of component k through (z, t)

    x_k(z, t) = x_k(0, t + phi_k(z)) - int_0^z (A x)_k(zeta, t + phi_k(z) - phi_k(zeta)) / lambda_k(zeta) dzeta

(phi_k signed as in :class:`HyperbolicSystem`), solved by successive approximation on a
(z, t) grid.  Finally u_r(t) = x_{-,r}(1, t) - Q1 x_{+,r}(1, t) (2.6d).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import SbcontrolError, check_positive

__all__ = ["ReferenceTrajectory", "reference_trajectory"]


@dataclass
class ReferenceTrajectory:
    """A reference (2.5) sampled on a uniform time grid.

    Attributes
    ----------
    t : (T,) times (s)
    z : (N+1,) z_p = p/N
    x : (n, N+1, T) x_r(z_p, t)
    w : (T, n_w) w_r(t)
    u : (T, n_-) u_r(t)
    """

    t: np.ndarray
    z: np.ndarray
    x: np.ndarray
    w: np.ndarray
    u: np.ndarray

    def profile(self, t):
        """x_r(., t) as a callable z -> (n, m) (linear in z and t), e.g. a plant initial state.

        Parameters
        ----------
        t : float
            Time (s) within the window [t[0], t[-1]].

        Returns
        -------
        callable
            ``x0(z)`` for z of shape (m,) returns (n, m).

        Raises
        ------
        SbcontrolError
            t outside the window.
        """
        t = float(t)
        if not (self.t[0] - 1e-12 <= t <= self.t[-1] + 1e-12):
            raise SbcontrolError(f"t={t} outside the reference window [{self.t[0]}, {self.t[-1]}]")
        n = self.x.shape[0]
        snap = np.array([[np.interp(t, self.t, self.x[k, p]) for p in range(self.z.size)]
                         for k in range(n)])

        def x0(z):
            z = np.asarray(z, dtype=float)
            return np.array([np.interp(z, self.z, snap[k]) for k in range(n)])
        return x0

    def at(self, t):
        """(w_r(t), u_r(t), x_r(z_p, t)) by linear interpolation in t.

        Parameters
        ----------
        t : float
            Time (s); clamped to the window (np.interp).

        Returns
        -------
        w : (n_w,) float ndarray
        u : (n_-,) float ndarray
        x : (n, N + 1) float ndarray
        """
        w = np.array([np.interp(t, self.t, self.w[:, i]) for i in range(self.w.shape[1])])
        u = np.array([np.interp(t, self.t, self.u[:, i]) for i in range(self.u.shape[1])])
        x = np.array([[np.interp(t, self.t, self.x[k, p]) for p in range(self.z.size)]
                      for k in range(self.x.shape[0])])
        return w, u, x


def reference_trajectory(system, w_r, xm0_r, t0, t1, dt=1e-3, N=100, tol=1e-12, max_iter=200):
    """Solve the spatial Cauchy problem of (2.6) for the PDE reference and the input.

    Parameters
    ----------
    system : HyperbolicSystem
    w_r : callable t -> (n_w,)
        ODE reference (must satisfy (2.6a) with ``xm0_r``, e.g. from a flat output).
    xm0_r : callable t -> (n_-,)
        Boundary reference x_{-,r}(0, t) (= kappa(t, w_r(t)), Assumption 2.2).
    t0, t1 : float
        Window (s) on which the reference is returned.
    dt : float
        Time grid step (s).
    N : int
        z grid z_p = p/N.

    tol : float
        Stop the successive approximation when the change is <= tol * max |x_r|.
    max_iter : int

    Returns
    -------
    ReferenceTrajectory on [t0, t1].

    Raises
    ------
    SbcontrolError
        dt not positive, t1 <= t0, w_r or xm0_r of the wrong shape, or no convergence
        in ``max_iter`` sweeps.
    """
    dt = check_positive("dt", dt)
    if not t1 > t0:
        raise SbcontrolError("need t1 > t0")
    s = system
    n, nm = s.n, s.n_minus
    pad_lo = float(np.max(s.Delta_plus)) if s.n_plus else 0.0
    pad_hi = float(np.max(s.Delta_minus))
    # domain of dependence: [t - max Delta+, t + max Delta-] (repeated through the coupling,
    # hence a generous pad)
    pad = 2.0 * (pad_lo + pad_hi) + 10 * dt
    npad = int(np.ceil(pad / dt))
    nin = int(np.ceil((t1 - t0) / dt - 1e-9))
    nt = nin + 1 + 2 * npad
    tg = t0 + dt * (np.arange(nt) - npad)          # t0 is a grid point
    z = np.arange(N + 1) / N
    lam = s.speeds(z)                        # (n, N+1)
    A = s.coupling(z)                        # (n, n, N+1)
    phi = np.array([s.phi(k, z) for k in range(n)])
    W = np.array([np.asarray(w_r(t), float) for t in tg])          # (nt, n_w)
    V = np.array([np.asarray(xm0_r(t), float) for t in tg])        # (nt, n_-)
    if W.shape != (nt, s.n_w) or V.shape != (nt, nm):
        raise SbcontrolError("w_r / xm0_r return the wrong shape")
    d0 = np.zeros(s.n_d)
    B = np.empty((n, nt))                    # boundary data at z = 0 (2.6b)
    B[:nm] = V.T
    if s.n_plus:
        B[nm:] = (V @ s.Q0.T + np.array([s.c(W[m], V[m], d0) for m in range(nt)])).T

    def interp_rows(F, shift):
        """F (nt,) evaluated at tg + shift (linear, clamped)."""
        return np.interp(tg + shift, tg, F)

    cols = np.arange(nt)
    X = np.zeros((n, N + 1, nt))
    for k in range(n):
        for p in range(N + 1):
            X[k, p] = interp_rows(B[k], phi[k, p])
    for _ in range(max_iter):
        AX = np.einsum("kjp,jpt->kpt", A, X) / lam[:, :, None]     # (A x)_k / lambda_k
        Xn = np.empty_like(X)
        for k in range(n):
            Xn[k, 0] = B[k]
            for p in range(1, N + 1):
                # g(zeta_q) = (A x)_k / lambda_k at (zeta_q, t + phi_k(z_p) - phi_k(zeta_q)),
                # linear interpolation in t of every row q at once
                sh = (phi[k, p] - phi[k, : p + 1]) / dt
                i0 = np.floor(sh).astype(np.int64)
                fr = sh - i0
                idx = np.clip(cols[None, :] + i0[:, None], 0, nt - 2)
                rows = AX[k, : p + 1]
                g = (1 - fr[:, None]) * np.take_along_axis(rows, idx, 1) \
                    + fr[:, None] * np.take_along_axis(rows, idx + 1, 1)
                integral = (0.5 * (g[0] + g[-1]) + g[1:-1].sum(axis=0)) / N
                Xn[k, p] = interp_rows(B[k], phi[k, p]) - integral
        keep = (tg >= t0 - 1e-9 * dt) & (tg <= t0 + nin * dt + 1e-9 * dt)
        diff = np.max(np.abs(Xn[:, :, keep] - X[:, :, keep]))
        X = Xn
        if diff <= tol * max(1.0, np.max(np.abs(X[:, :, keep]))):
            break
    else:
        raise SbcontrolError("reference Cauchy problem: successive approximation did not converge")
    keep = (tg >= t0 - 1e-9 * dt) & (tg <= t0 + nin * dt + 1e-9 * dt)
    Xk = X[:, :, keep]
    u = (Xk[:nm, N, :] - s.Q1 @ Xk[nm:, N, :]).T                    # (2.6d)
    return ReferenceTrajectory(t=tg[keep], z=z, x=Xk, w=W[keep], u=u)
