"""Observer kernel (38) of the collocated PDE observer (Automatica 2023, Section 4.1, as
reconstructed in ``docs/automatica2023_observer.md``).

On 0 <= z <= zeta <= 1, for the Volterra transformation eps = eps_bar - int_z^1 Kb eps_bar (36):

    Lambda(z) d_z Kb + d_zeta(Kb Lambda(zeta)) + A(z) Kb = 0          (38a)
    Kb(z, z) Lambda(z) - Lambda(z) Kb(z, z) = A(z)                      (38b)
    Ab0(zeta) = Q0 Kb_-(0, zeta) - Kb_+(0, zeta),  [Ab0_+]_ij = 0, i <= j (38c)

with the injection gain P(z) = Kb_{.,+}(z, 1) Lambda_+(1) (35).

Numerics (first/second order, simple): with G_ij = Kb_ij lambda_j(zeta), (38a) reads along
the characteristic phi_i(z) - phi_j(zeta) = const (signed phi, parametrised by zeta)

    dG_ij / dzeta = - sum_k a_ik(z) G_kj(z, zeta) / lambda_j(zeta)

(the columns decouple, A acts from the left).  Every entry and node is integrated from its
data point (diagonal (38b); z = 0 by (38c) for the ++ entries i <= j; otherwise a constant
artificial value, the corner value of the diagonal data where the separating characteristic
starts) by the trapezoidal rule on ~2N sub-steps, G interpolated bilinearly on the grid
(linearly in the diagonal cells), and the whole solved by Picard (Jacobi) iteration.  Jump
lines are not tracked: the error there is first order in the grid size (the tests measure
the convergence of P and Ab0 under refinement).
"""
from __future__ import annotations

import numpy as np
from numba import njit


from .kernel import check_kernel_iteration, fine_tables, kernel_not_converged, load_or_solve
from .tables import lin as _lin, phi_at as _phi_, psi_at as _psi_

__all__ = ["ObserverKernel", "solve_observer_kernel", "load_or_solve_observer_kernel"]

_FINE = 4097


@njit(cache=True)
def _interp_G(G, i, j, z, zeta, N):
    """G[i, j] at (z, zeta), 0 <= z <= zeta <= 1 (bilinear, linear in the diagonal cells)."""
    if zeta < 0.0:
        zeta = 0.0
    if zeta > 1.0:
        zeta = 1.0
    if z < 0.0:
        z = 0.0
    if z > zeta:
        z = zeta
    x = z * N
    y = zeta * N
    q0 = int(y)
    if q0 > N - 1:
        q0 = N - 1
    p0 = int(x)
    if p0 > q0:
        p0 = q0
    tx = x - p0
    ty = y - q0
    if p0 < q0:
        return ((1 - tx) * (1 - ty) * G[i, j, p0, q0] + tx * (1 - ty) * G[i, j, p0 + 1, q0]
                + (1 - tx) * ty * G[i, j, p0, q0 + 1] + tx * ty * G[i, j, p0 + 1, q0 + 1])
    # diagonal cell p0 == q0: triangle (p0,q0), (p0,q0+1), (p0+1,q0+1), tx <= ty
    if tx > ty:
        tx = ty
    return (1 - ty) * G[i, j, p0, q0] + (ty - tx) * G[i, j, p0, q0 + 1] + tx * G[i, j, p0 + 1, q0 + 1]


@njit(cache=True)
def _zprime(i, j, c, zeta, ph, dph, hz, ps, dps, s0, hs, sgn_i, phi1_i):
    """z' on the characteristic phi_i(z') - phi_j(zeta') = c; flag -1 if z' < 0, +1 if z' > 1."""
    s = c + _phi_(j, zeta, ph, dph, hz)
    u = s * sgn_i                       # = |phi_i(z')| >= 0 inside
    if u < 0.0:
        return 0.0, -1
    if u > abs(phi1_i):
        return 1.0, 1
    return _psi_(i, s, ps, dps, s0, hs), 0


@njit(cache=True)
def _find_end(i, j, z, zeta, direction, allow_diag, ph, dph, hz, ps, dps, s0, hs, sgn, phi1, N):
    """March along the characteristic of (i, j) through (z, zeta) in ``direction`` of zeta.

    Returns (kind, zeta_end, z_end): kind 0 diagonal, 1 z = 0, 2 zeta = 1, 3 zeta = 0.
    """
    c = _phi_(i, z, ph, dph, hz) - _phi_(j, zeta, ph, dph, hz)
    h = 0.25 / N
    a = zeta
    za = z
    while True:
        b = a + direction * h
        kind = -1
        if b >= 1.0:
            b = 1.0
            kind = 2
        if b <= 0.0:
            b = 0.0
            kind = 3
        zb, fl = _zprime(i, j, c, b, ph, dph, hz, ps, dps, s0, hs, sgn[i], phi1[i])
        crossed = 0
        if fl < 0:
            crossed = 1
        elif allow_diag and zb >= b and not (za >= a):
            crossed = 2
        if crossed == 0 and kind < 0:
            a, za = b, zb
            continue
        if crossed == 0:
            return kind, b, zb
        # bisection on [a, b] for the crossing
        lo, hi = a, b
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            zm, flm = _zprime(i, j, c, mid, ph, dph, hz, ps, dps, s0, hs, sgn[i], phi1[i])
            if crossed == 1:
                bad = flm < 0
            else:
                bad = zm >= mid
            if bad:
                hi = mid
            else:
                lo = mid
        if crossed == 1:
            return 1, lo, 0.0
        return 0, lo, lo


@njit(cache=True)
def _sweep(G, Gn, n, nm, N, ph, dph, hz, ps, dps, s0, hs, sgn, phi1, lamf, Af, Q0, Kart, diag_c):
    """One Jacobi sweep: Gn from G along the characteristics of every entry and node."""
    T = lamf.shape[1]
    for j in range(n):
        for i in range(n):
            same = (i < nm) == (j < nm)
            for q in range(N + 1):
                zeta = q / N
                for p in range(q + 1):
                    z = p / N
                    # ---- data end of the characteristic
                    if i == j:
                        kind, ze, zz = _find_end(i, j, z, zeta, -1.0, False, ph, dph, hz, ps, dps,
                                                 s0, hs, sgn, phi1, N)
                        if kind == 3:
                            kind, zz = 1, 0.0
                    elif not same:
                        if p == q:
                            kind, ze, zz = 0, zeta, z
                        else:
                            kind, ze, zz = _find_end(i, j, z, zeta, -1.0, True, ph, dph, hz, ps,
                                                     dps, s0, hs, sgn, phi1, N)
                    else:
                        if p == q:
                            kind, ze, zz = 0, zeta, z
                        else:
                            k1, e1, z1 = _find_end(i, j, z, zeta, -1.0, True, ph, dph, hz, ps, dps,
                                                   s0, hs, sgn, phi1, N)
                            if k1 == 0:
                                kind, ze, zz = k1, e1, z1
                            else:
                                k2, e2, z2 = _find_end(i, j, z, zeta, 1.0, True, ph, dph, hz, ps,
                                                       dps, s0, hs, sgn, phi1, N)
                                if k2 == 0:
                                    kind, ze, zz = k2, e2, z2
                                else:
                                    kind, ze, zz = 1, e1, 0.0
                    # ---- data value (in G = Kb lambda_j(zeta))
                    lj = _lin(lamf[j], ze)
                    if kind == 0:
                        val = _lin(diag_c[i, j], ze)
                    elif i >= nm and j >= nm and i <= j:
                        # (38c): Gb_ij(0, zeta) = sum_k Q0_{i-nm, k} G_kj(0, zeta)
                        val = 0.0
                        for k in range(nm):
                            val += Q0[i - nm, k] * _interp_G(G, k, j, 0.0, ze, N)
                    else:
                        val = Kart[i, j] * lj
                    # ---- trapezoid along the characteristic from ze to zeta
                    L = zeta - ze
                    m = int(abs(L) * 2 * N) + 1
                    if abs(L) < 1e-14:
                        Gn[i, j, p, q] = val
                        continue
                    c = _phi_(i, z, ph, dph, hz) - _phi_(j, zeta, ph, dph, hz)
                    acc = 0.0
                    for r in range(m + 1):
                        zt = ze + L * r / m
                        if r == 0:
                            zp = zz
                        elif r == m:
                            zp = z
                        else:
                            zp, _fl = _zprime(i, j, c, zt, ph, dph, hz, ps, dps, s0, hs, sgn[i],
                                              phi1[i])
                        if zp > zt:
                            zp = zt
                        s = 0.0
                        for k in range(n):
                            if k != i:
                                aik = _lin(Af[i, k], zp)
                                if aik != 0.0:
                                    s += aik * _interp_G(G, k, j, zp, zt, N)
                        wgt = 0.5 if (r == 0 or r == m) else 1.0
                        acc += wgt * (-s / _lin(lamf[j], zt))
                    Gn[i, j, p, q] = val + acc * L / m
    return Gn


class ObserverKernel:
    """Solved observer kernel (38) on z_p = p/N <= zeta_q = q/N.

    Parameters
    ----------
    N : int
    K : (n, n, N+1, N+1) ndarray
        Kb[i, j, p, q] = Kb_ij(z_p, zeta_q) for p <= q.
    P : (N+1, n, n_+) ndarray
        Injection gain P(z_p) (35).
    Ab0 : (N+1, n_+, n) ndarray
        Ab0(zeta_q) (38c); Ab0[:, :, n_-:] strictly lower triangular.
    K0m : (N+1, n_-, n) ndarray
        Kb_{-,.}(0, zeta_q) (rows of x_-, used by C_2 (53)).
    n, n_minus : int
        Sizes of the system.
    iterations : int
        Picard sweeps the solve took.
    key : str
        Cache key of the system and grid it was solved for.

    Attributes
    ----------
    The parameters, under the same names.
    """

    def __init__(self, N, K, P, Ab0, K0m, n, n_minus, iterations=0, key=""):
        self.N, self.K, self.P, self.Ab0, self.K0m = int(N), K, P, Ab0, K0m
        self.n, self.n_minus, self.iterations = int(n), int(n_minus), int(iterations)
        self.key = key

    def save(self, path):
        """Write the kernel as a compressed ``.npz`` (data only).

        Parameters
        ----------
        path : str or path-like
        """
        np.savez_compressed(path, N=self.N, K=self.K, P=self.P, Ab0=self.Ab0, K0m=self.K0m,
                            n=self.n, n_minus=self.n_minus, iterations=self.iterations, key=self.key)

    @classmethod
    def load(cls, path):
        """Read a kernel written by :meth:`save` (no pickles).

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        ObserverKernel
        """
        d = np.load(path, allow_pickle=False)
        return cls(int(d["N"]), d["K"], d["P"], d["Ab0"], d["K0m"], int(d["n"]), int(d["n_minus"]),
                   int(d["iterations"]), str(d["key"]))

    def gain(self, z):
        """The injection gain P(z) (35), linear between the grid nodes.

        Parameters
        ----------
        z : (m,) array_like
            Positions, clipped to [0, 1].

        Returns
        -------
        (m, n, n_+) ndarray
        """
        z = np.clip(np.atleast_1d(np.asarray(z, float)), 0.0, 1.0)
        zg = np.arange(self.N + 1) / self.N
        out = np.empty((z.size,) + self.P.shape[1:])
        for a in range(self.P.shape[1]):
            for b in range(self.P.shape[2]):
                out[:, a, b] = np.interp(z, zg, self.P[:, a, b])
        return out


def solve_observer_kernel(system, N=50, tol=1e-12, max_iter=100):
    """Solve (38) by Picard iteration on an N x N triangular grid (cost ~ N^3 per sweep).

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
        Grid z_p = p/N (>= 4).
    tol : float
        Stop when max |G^{m+1} - G^m| <= tol * max |G|.
    max_iter : int
        Sweeps allowed.

    Returns
    -------
    ObserverKernel

    Raises
    ------
    KernelError
        The iteration became non-finite or did not reach ``tol`` in ``max_iter`` sweeps.
    SbcontrolError
        N < 4.
    """
    N, zf, lamf, Af = fine_tables(system, N, _FINE, "observer kernel")
    s = system
    n, nm = s.n, s.n_minus
    diag_c = np.zeros((n, n, _FINE))
    Kart = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                diag_c[i, j] = Af[i, j] * lamf[j] / (lamf[j] - lamf[i])
                # constant artificial value: corner of the separating characteristic
                # ((1, 1) where the slope lambda_i/lambda_j > 1 near the diagonal, else (0, 0))
                corner = -1 if abs(lamf[i, -1]) > abs(lamf[j, -1]) else 0
                Kart[i, j] = Af[i, j, corner] / (lamf[j, corner] - lamf[i, corner])
    sgn = np.sign(s.phi1)
    args = (s.phi_tab, s.dphi_tab, s.hz_tab, s.psi_tab, s.dpsi_tab, s.psi_s0, s.psi_hs)
    Q0 = np.ascontiguousarray(s.Q0) if s.n_plus else np.zeros((0, nm))
    G = np.zeros((n, n, N + 1, N + 1))
    Gn = np.zeros_like(G)
    it = 0
    for it in range(1, max_iter + 1):
        _sweep(G, Gn, n, nm, N, *args, sgn, s.phi1, lamf, Af, Q0, Kart, diag_c)
        diff = float(np.max(np.abs(Gn - G)))
        G, Gn = Gn, G
        check_kernel_iteration("observer kernel (38)", N, it, diff, G)
        if diff <= tol * max(1.0, float(np.max(np.abs(G)))):
            break
    else:
        kernel_not_converged("observer kernel (38)", N, max_iter, diff, tol)
    zg = np.arange(N + 1) / N
    lamg = s.speeds(zg)
    K = G / lamg[None, :, None, :]
    K = np.where(np.triu(np.ones((N + 1, N + 1), bool))[None, None], K, 0.0)
    P = np.transpose(G[:, nm:, :, N], (2, 0, 1)).copy()                  # (N+1, n, n_+)
    K0 = K[:, :, 0, :]                                                     # (n, n, N+1)
    Ab0 = np.einsum("ik,kjq->qij", s.Q0, K0[:nm]) - np.transpose(K0[nm:], (2, 0, 1))
    for i in range(s.n_plus):
        Ab0[:, i, nm + i:] = 0.0                                           # (38c) exactly
    K0m = np.transpose(K0[:nm], (2, 0, 1)).copy()
    return ObserverKernel(N, K, P, np.ascontiguousarray(Ab0), K0m, n, nm, it,
                          key=system.key((-1.0, N)))          # -1 tags the observer kernel


def load_or_solve_observer_kernel(system, N=50, shipped=None, use_cache=True):
    """Observer kernel from a shipped ``.npz``, the disk cache (``cache_dir()``) or solved.

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
        Grid size.
    shipped : path-like, optional
        A kernel file bundled with the caller (used when its key matches).
    use_cache : bool
        Read and write the disk cache.

    Returns
    -------
    ObserverKernel

    Raises
    ------
    KernelError
        As :func:`solve_observer_kernel` when it has to be solved.
    """
    return load_or_solve(system.key((-1.0, int(N))), "obskernel", ObserverKernel.load,
                         lambda: solve_observer_kernel(system, N), shipped, use_cache)
