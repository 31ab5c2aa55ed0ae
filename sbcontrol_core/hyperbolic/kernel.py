"""Backstepping kernel (2.10) for the preliminary transformation (2.9), rows 1..n_-.

Kernel equations on 0 <= zeta <= z <= 1 (thesis (2.10), paper (11)):

    Lambda(z) K_z + (K Lambda(zeta))_zeta = K A(zeta)              (2.10a)
    K(z, z) Lambda(z) - Lambda(z) K(z, z) = A(z)                   (2.10b)
    K(z, 0) Lambda(0) [E_- + E_+ Q0]      = A0(z)                  (2.10c)

with (2.10c) a boundary condition only for 1 <= i <= j <= n_- (a0_ij = 0, so E_-^T A0 is
strictly lower triangular) and the constant artificial boundary conditions of Hu, Di Meglio,
Vazquez and Krstic at z = 1 where no other data reach, chosen equal to the corner value
K_ij(1, 1) = a_ij(1) / (lambda_j(1) - lambda_i(1)) so that no further jump lines appear.
The rows of K decouple, and only rows 1..n_- enter the controller ((2.13), (2.21), (2.25)),
so only those are computed.

Numerics.  With G_ij = K_ij lambda_j(zeta), (2.10a) becomes, along the characteristic
phi_i(z) - phi_j(zeta) = const parametrised by zeta,

    dG_ij / dzeta = sum_k G_ik(z(zeta), zeta) a_kj(zeta) / lambda_k(zeta),

which is integrated from the data point to every node (p/N, q/N) of a uniform triangular
grid, the characteristic traced *exactly* (tabulated phi, psi), the integrand interpolated
linearly along the grid rows it crosses, and the whole solved by successive approximation
(Picard iteration, a contraction).  K_ij with i < j <= n_- jumps across the characteristic
from the corner (0, 0) (bottom data vs diagonal data).  Interpolation is one-sided at these
jump lines and every zeta-quadrature is split where it crosses one.  Measured on the
example: nodal values converge at second order except in a band of one cell along the
jump lines (the other entries have kinks there, first order in the sup norm), A0 and H at
order ~1.5-2.2, the finite-difference residual of (2.10a) decreases ~2-3x per grid
halving; block Gauss-Seidel sweeps converge in 9 iterations (contraction ~0.016).
"""
from __future__ import annotations

import os

import numpy as np
from numba import njit, prange

from ..base import KernelError, SbcontrolError

__all__ = ["KERNEL_N", "BacksteppingKernel", "solve_kernel", "load_or_solve_kernel", "cache_dir",
           "characteristic_residual", "fine_tables", "check_kernel_iteration",
           "kernel_not_converged", "load_or_solve"]

from ..base import KERNEL_N  # noqa: E402  default kernel grid N (solve ~1.3 s), one home: base
_FINE = 16385   # uniform tables for lambda, a/lambda and the diagonal data


# ---------------------------------------------------------------------------- numba helpers
# the characteristic tables' interpolation (shared with the observer kernel (38))
from .tables import lin as _lin, phi_at as _phi, psi_at as _psi  # noqa: E402


@njit(cache=True, inline="always")
def _grid_cell(x, N, lo):
    """Grid cell of x in [0, 1] on z_p = p/N: (p0, s) with p0 clamped to [lo, N - 1] and
    s = x / (1 / N) (the local coordinate is s - p0; computed as before, bit for bit)."""
    s = x / (1.0 / N)
    p0 = int(np.floor(s))
    if p0 < lo:
        p0 = lo
    if p0 > N - 1:
        p0 = N - 1
    return p0, s


@njit(cache=True)
def _row_interp(G, i, k, r, z, N, jump, phig, phi_iz, phi_kr):
    """G[i, k] on grid row r (zeta = r/N) at z, one-sided at the jump line of (i, k)."""
    p0, s = _grid_cell(z, N, r)
    if r == N:
        return G[i, k, N, N]
    t = s - p0
    if not jump:
        return (1.0 - t) * G[i, k, p0, r] + t * G[i, k, p0 + 1, r]
    sq = phi_iz - phi_kr >= 0.0
    s0 = phig[i, p0] - phi_kr >= 0.0
    s1 = phig[i, p0 + 1] - phi_kr >= 0.0
    if s0 == sq and s1 == sq:
        return (1.0 - t) * G[i, k, p0, r] + t * G[i, k, p0 + 1, r]
    if s0 == sq:       # use p0 - 1, p0 (extrapolate to the right)
        if p0 - 1 >= r and (phig[i, p0 - 1] - phi_kr >= 0.0) == sq:
            return (1.0 - (t + 1.0)) * G[i, k, p0 - 1, r] + (t + 1.0) * G[i, k, p0, r]
        return G[i, k, p0, r]
    # use p0 + 1, p0 + 2 (extrapolate to the left)
    if p0 + 2 <= N and (phig[i, p0 + 2] - phi_kr >= 0.0) == sq:
        tt = t - 1.0
        return (1.0 - tt) * G[i, k, p0 + 1, r] + tt * G[i, k, p0 + 2, r]
    return G[i, k, p0 + 1, r]


@njit(cache=True)
def _col_interp(G, i, k, zeta, N, jump, phig, phi_i1, phi_kz):
    """G[i, k] on the column z = 1 at zeta, one-sided at the jump line of (i, k)."""
    q0, s = _grid_cell(zeta, N, 0)
    t = s - q0
    if not jump:
        return (1.0 - t) * G[i, k, N, q0] + t * G[i, k, N, q0 + 1]
    sq = phi_i1 - phi_kz >= 0.0
    s0 = phi_i1 - phig[k, q0] >= 0.0
    s1 = phi_i1 - phig[k, q0 + 1] >= 0.0
    if s0 == sq and s1 == sq:
        return (1.0 - t) * G[i, k, N, q0] + t * G[i, k, N, q0 + 1]
    if s0 == sq:
        if q0 - 1 >= 0 and (phi_i1 - phig[k, q0 - 1] >= 0.0) == sq:
            return -t * G[i, k, N, q0 - 1] + (1.0 + t) * G[i, k, N, q0]
        return G[i, k, N, q0]
    if q0 + 2 <= N and (phi_i1 - phig[k, q0 + 2] >= 0.0) == sq:
        tt = t - 1.0
        return (1.0 - tt) * G[i, k, N, q0 + 1] + tt * G[i, k, N, q0 + 2]
    return G[i, k, N, q0 + 1]


@njit(cache=True)
def _diag_interp(G, i, k, z, N, jump):
    p0, s = _grid_cell(z, N, 0)
    if jump and p0 == 0 and N >= 2:      # the corner node belongs to the bottom side
        t = s - 1.0
        return (1.0 - t) * G[i, k, 1, 1] + t * G[i, k, 2, 2]
    t = s - p0
    return (1.0 - t) * G[i, k, p0, p0] + t * G[i, k, p0 + 1, p0 + 1]


@njit(cache=True)
def _geometry(n, nm, N, ph, dph, hz, ps, dps, s0, hs, phig):
    """Data type and data point of every node: type 0 diagonal, 1 bottom, 2 z = 1."""
    typ = np.full((nm, n, N + 1, N + 1), -1, np.int8)
    zb = np.zeros((nm, n, N + 1, N + 1))
    eb = np.zeros((nm, n, N + 1, N + 1))
    for i in range(nm):
        phi_i1 = phig[i, N]
        for j in range(n):
            Dj1 = phig[i, N] - phig[j, N]
            for p in range(N + 1):
                for q in range(p + 1):
                    c = phig[i, p] - phig[j, q]
                    if j == i:
                        t = 1
                    elif j >= nm:
                        t = 0
                    elif j > i:
                        t = 0 if c < 0.0 else 1
                    else:
                        t = 0 if c <= Dj1 else 2
                    if t == 1:
                        zb[i, j, p, q] = _psi(i, c, ps, dps, s0, hs)
                        eb[i, j, p, q] = 0.0
                    elif t == 2:
                        zb[i, j, p, q] = 1.0
                        eb[i, j, p, q] = _psi(j, phi_i1 - c, ps, dps, s0, hs)
                    else:
                        if p == q:
                            zd = p / N
                        else:
                            # root of phi_i(z) - phi_j(z) = c on [0, 1] (monotone)
                            lo, hi = 0.0, 1.0
                            flo = -c
                            for _ in range(60):
                                mid = 0.5 * (lo + hi)
                                fm = _phi(i, mid, ph, dph, hz) - _phi(j, mid, ph, dph, hz) - c
                                if (fm < 0.0) == (flo < 0.0):
                                    lo = mid
                                    flo = fm
                                else:
                                    hi = mid
                            zd = 0.5 * (lo + hi)
                        zb[i, j, p, q] = zd
                        eb[i, j, p, q] = zd
                    typ[i, j, p, q] = t
    return typ, zb, eb


@njit(cache=True)
def _g_at(G, i, k, z, zeta, r, on, N, nm, jump, phig, ph, dph, hz):
    """G[i, k](z, zeta) on a row (on=0, row r), the diagonal (1), the column z=1 (2)."""
    if on == 0:
        return _row_interp(G, i, k, r, z, N, jump, phig, _phi(i, z, ph, dph, hz), phig[k, r])
    if on == 1:
        return _diag_interp(G, i, k, z, N, jump)
    return _col_interp(G, i, k, zeta, N, jump, phig, phig[i, N], _phi(k, zeta, ph, dph, hz))


@njit(cache=True, parallel=True)
def _sweep(G, Gn, typ, zb, eb, n, nm, N, ph, dph, hz, ps, dps, s0, hs, phig,
           lamf, Bf, Gdf, Kc, Q0):
    """One successive-approximation sweep Gn = Phi(G), rows i < nm (parallel over z-nodes)."""
    h = 1.0 / N
    TB = Bf.shape[2] - 1
    for i in range(nm):
        for j in range(n):
            for p in prange(N + 1):
                gprev = np.zeros(n)
                gcur = np.zeros(n)
                Jprev = np.zeros(n)
                for q in range(p + 1):
                    t = typ[i, j, p, q]
                    zb0 = zb[i, j, p, q]
                    e0 = eb[i, j, p, q]
                    # boundary datum: (2.10b) diagonal, (2.10c) bottom, artificial at z = 1
                    if t == 0:
                        Gb = _lin(Gdf[i, j], zb0)
                        on = 1
                    elif t == 1:
                        Gb = 0.0
                        for l in range(n - nm):
                            Gb -= _row_interp(G, i, nm + l, 0, zb0, N, False, phig, 0.0, 0.0) * Q0[l, j]
                        on = 0
                    else:
                        Gb = Kc[i, j] * _lin(lamf[j], e0)
                        on = 2
                    zq = q * h
                    if abs(zq - e0) < 1e-15:
                        Gn[i, j, p, q] = Gb
                        continue
                    c = phig[i, p] - phig[j, q]
                    phj0 = _phi(j, e0, ph, dph, hz)
                    for k in range(n):
                        jk = (k > i) and (k < nm)
                        gprev[k] = _g_at(G, i, k, zb0, e0, 0, on, N, nm, jk, phig, ph, dph, hz) \
                            * _lin(Bf[k, j], e0)
                        Jprev[k] = c + phj0 - _phi(k, e0, ph, dph, hz)
                    acc = 0.0
                    ea = e0
                    up = zq > e0
                    if up:
                        r = int(np.floor(e0 / h)) + 1
                        if r * h - e0 < 1e-14:
                            r += 1
                        step = 1
                    else:
                        r = int(np.ceil(e0 / h)) - 1
                        if e0 - r * h < 1e-14:
                            r -= 1
                        step = -1
                    while (step == 1 and r <= q) or (step == -1 and r >= q):
                        e1 = r * h
                        phiz = c + phig[j, r]               # phi_i(z) on the characteristic
                        if r == q:
                            z1 = p * h
                        else:
                            z1 = _psi(i, phiz, ps, dps, s0, hs)
                        rb = r * TB // N
                        for k in range(n):
                            jk = (k > i) and (k < nm)
                            gcur[k] = _row_interp(G, i, k, r, z1, N, jk, phig, phiz, phig[k, r]) * Bf[k, j, rb]
                        de = e1 - ea
                        for k in range(n):
                            Jb = c + phig[j, r] - phig[k, r]
                            if (k > i) and (k < nm) and k != j and ((Jprev[k] >= 0.0) != (Jb >= 0.0)):
                                # split the quadrature at the jump line of (i, k)
                                ec = ea + de * Jprev[k] / (Jprev[k] - Jb)
                                acc += (ec - ea) * gprev[k] + (e1 - ec) * gcur[k]
                            else:
                                acc += 0.5 * de * (gprev[k] + gcur[k])
                            Jprev[k] = Jb
                            gprev[k] = gcur[k]
                        ea = e1
                        r += step
                    Gn[i, j, p, q] = Gb + acc


# ---------------------------------------------------------------------------- driver
class BacksteppingKernel:
    """Solved kernel rows 1..n_- of (2.10) on the grid z_p = p/N, zeta_q = q/N.

    Attributes
    ----------
    N : int
    K : (n_-, n, N+1, N+1) array
        K[i, j, p, q] = K_ij(z_p, zeta_q) for q <= p (zero above the diagonal); on the jump
        lines the value of the side the node is classified to.
    A0 : (N+1, n_-, n_-) array
        E_-^T A0(z_p), strictly lower triangular ((2.10c) with a0_ij = 0, i <= j).
    H : (N+1, n_-, n_+) array
        E_-^T H(z_p) = E_-^T K(z_p, 0) Lambda(0) E_+ (2.12).
    iterations : int, contraction : float
        Picard iterations to convergence and the measured contraction factor.

    Parameters
    ----------
    N, K, A0, H, iterations, contraction
        As the attributes (made by :func:`solve_kernel` or :meth:`load`).
    phig : (n, N+1) array
        phi_k(z_p) on the grid.
    n, n_minus : int
        Numbers of all and of the x_- components.
    key : str
        ``system.key((N,))`` of the system it was solved for (cache check).
    """

    def __init__(self, N, K, A0, H, phig, n, n_minus, iterations=0, contraction=float("nan"),
                 key=""):
        self.N, self.K, self.A0, self.H = int(N), K, A0, H
        self.phig = phig
        self.n, self.n_minus = int(n), int(n_minus)
        self.iterations, self.contraction, self.key = int(iterations), float(contraction), key

    def column_pieces(self, system, p, i, j):
        """Piecewise-linear representation of zeta -> K_ij(z_p, zeta) on [0, z_p].

        Parameters
        ----------
        system : HyperbolicSystem
            The system the kernel was solved for (locates the jump).
        p : int
            Grid row, z_p = p/N.
        i, j : int
            Kernel entry, 0 <= i < n_-, 0 <= j < n.

        Returns
        -------
        b : (p + 1,) or (p + 3,) float ndarray
            Breakpoints, ascending; a jump (only for i < j < n_-) appears as a repeated
            breakpoint.
        v : float ndarray
            Values at ``b`` (one-sided at a jump, linearly extrapolated from its side).
        """
        N = self.N
        zq = np.arange(p + 1) / N
        vals = self.K[i, j, p, : p + 1].copy()
        if not (i < j < self.n_minus) or p == 0:
            return zq, vals
        c = self.phig[i, p] - self.phig[j, : p + 1]          # >= 0 bottom side, < 0 diagonal side
        bottom = c >= 0.0
        if bottom.all() or (~bottom).all():
            return zq, vals
        # jump where phi_j(zeta) = phi_i(z_p)
        zj = float(system.psi(j, self.phig[i, p]))
        m = int(np.searchsorted(zq, zj))                     # zq[m-1] < zj <= zq[m]
        m = max(1, min(m, p))
        left = _extrap(zq[:m], vals[:m], zj)
        right = _extrap(zq[m:], vals[m:], zj)
        b = np.concatenate([zq[:m], [zj, zj], zq[m:]])
        v = np.concatenate([vals[:m], [left, right], vals[m:]])
        return b, v

    def save(self, path):
        """Write the kernel to a compressed ``.npz`` file (read back by :meth:`load`).

        Parameters
        ----------
        path : str or path-like
        """
        np.savez_compressed(path, N=self.N, K=self.K, A0=self.A0, H=self.H, phig=self.phig,
                            n=self.n, n_minus=self.n_minus, iterations=self.iterations,
                            contraction=self.contraction, key=self.key)

    @classmethod
    def load(cls, path):
        """Read a kernel written by :meth:`save`.

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        BacksteppingKernel

        Raises
        ------
        OSError, KeyError, ValueError
            Unreadable file or missing entries (:func:`load_or_solve_kernel` then solves).
        """
        d = np.load(path, allow_pickle=False)
        return cls(int(d["N"]), d["K"], d["A0"], d["H"], d["phig"], int(d["n"]),
                   int(d["n_minus"]), int(d["iterations"]), float(d["contraction"]), str(d["key"]))


def _extrap(x, y, x0):
    if x.size == 1:
        return float(y[0])
    if x0 <= x[0]:
        i0, i1 = 0, 1
    else:
        i0, i1 = x.size - 2, x.size - 1
    t = (x0 - x[i0]) / (x[i1] - x[i0])
    return float((1 - t) * y[i0] + t * y[i1])


def fine_tables(system, N, n_fine, what="kernel"):
    """Checked grid size N and the uniform tables that the kernel solvers (2.10), (38)
    interpolate.

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
        Kernel grid size (>= 4).
    n_fine : int
        Number of table points on [0, 1].
    what : str
        Name of the kernel, for the message.

    Returns
    -------
    N : int
    z : (n_fine,) ndarray
    lam : (n, n_fine) ndarray
        lambda(z), contiguous.
    A : (n, n, n_fine) ndarray
        A(z), contiguous.

    Raises
    ------
    SbcontrolError
        N < 4.
    """
    N = int(N)
    if N < 4:
        raise SbcontrolError(f"{what} grid N must be >= 4, got {N}")
    zf = np.linspace(0.0, 1.0, n_fine)
    return (N, zf, np.ascontiguousarray(system.speeds(zf)),
            np.ascontiguousarray(system.coupling(zf)))


def check_kernel_iteration(what, N, it, diff, G):
    """Raise :class:`KernelError` as soon as an iterate is not finite.

    Parameters
    ----------
    what : str
        The kernel equation, for the message.
    N, it : int
        Grid size and sweep number.
    diff : float
        Last change of the iteration.
    G : ndarray
        The iterate.

    Raises
    ------
    KernelError
        ``diff`` or ``G`` is not finite.
    """
    if not (np.isfinite(diff) and np.all(np.isfinite(G))):
        raise KernelError(f"{what}: the iteration became non-finite at sweep {it} on the "
                          f"N = {N} grid (an A(z) too large for the grid, or two speeds "
                          f"lambda_i, lambda_j nearly equal where a_ij != 0)")


def kernel_not_converged(what, N, max_iter, diff, tol):
    """Raise :class:`KernelError` for an iteration that stopped short of ``tol``.

    Parameters
    ----------
    what : str
        The kernel equation, for the message.
    N, max_iter : int
        Grid size and the sweeps allowed.
    diff, tol : float
        Last change and the relative tolerance.

    Raises
    ------
    KernelError
        Always.
    """
    raise KernelError(f"{what}: the Picard iteration did not converge in {max_iter} sweeps "
                      f"on the N = {N} grid (last change {diff:.3g}, relative tolerance "
                      f"{tol:g}); it contracts for bounded A(z): look for very large "
                      f"couplings or nearly equal speeds, or pass a larger max_iter")


def solve_kernel(system, N, tol=1e-13, max_iter=200):
    """Solve the kernel equations (2.10) for rows 1..n_- on an N x N triangular grid.

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
        Grid z_p = p/N (cost ~ N^3 per Picard iteration).
    tol : float
        Stop when max |G^{m+1} - G^m| <= tol * max |G|.

    max_iter : int
        Picard sweeps allowed.

    Returns
    -------
    BacksteppingKernel

    Raises
    ------
    KernelError
        The iteration became non-finite or did not reach ``tol`` in ``max_iter`` sweeps.
    """
    N, zf, lamf, Af = fine_tables(system, N, _FINE)
    s = system
    n, nm = s.n, s.n_minus
    Bf = Af / lamf[:, None, :]                       # B_kj = a_kj / lambda_k
    Gdf = np.zeros((nm, n, _FINE))                   # diagonal data (2.10b) in G = K lambda_j
    Kc = np.zeros((nm, n))
    for i in range(nm):
        for j in range(n):
            if j != i:
                Gdf[i, j] = Af[i, j] * lamf[j] / (lamf[j] - lamf[i])
                Kc[i, j] = Af[i, j, -1] / (lamf[j, -1] - lamf[i, -1])   # artificial BC constant
    zg = np.arange(N + 1) / N
    phig = np.array([s.phi(k, zg) for k in range(n)])
    args_tab = (s.phi_tab, s.dphi_tab, s.hz_tab, s.psi_tab, s.dpsi_tab, s.psi_s0, s.psi_hs)
    typ, zb, eb = _geometry(n, nm, N, *args_tab, phig)
    # Bf sampled on grid rows must coincide with table nodes: resample Bf so that
    # index r*(T-1)//N hits zeta_r exactly
    T = (_FINE - 1) // N * N + 1 if (_FINE - 1) % N else _FINE
    if T != _FINE:
        zf2 = np.linspace(0.0, 1.0, T)
        lamf2 = s.speeds(zf2)
        Bf = s.coupling(zf2) / lamf2[:, None, :]
    Q0 = np.ascontiguousarray(s.Q0) if s.n_plus else np.zeros((0, nm))
    G = np.zeros((nm, n, N + 1, N + 1))
    Gn = np.zeros_like(G)
    hist = []
    it = 0
    for it in range(1, max_iter + 1):
        # block Gauss-Seidel: entry (i, j) is updated in place and read by the later entries
        # of its row (its own values enter its characteristic ODE only through a_jj = 0)
        Gn[...] = G
        _sweep(G, G, typ, zb, eb, n, nm, N, *args_tab, phig, lamf, Bf, Gdf, Kc, Q0)
        diff = float(np.max(np.abs(Gn - G)))
        hist.append(diff)
        check_kernel_iteration("backstepping kernel (2.10)", N, it, diff, G)
        if diff <= tol * max(1.0, float(np.max(np.abs(G)))):
            break
    else:
        kernel_not_converged("backstepping kernel (2.10)", N, max_iter, hist[-1], tol)
    rates = [b / a for a, b in zip(hist[1:], hist[2:]) if a > 0 and b > 1e-300]
    contraction = float(np.median(rates[: max(1, len(rates) // 2)])) if rates else float("nan")
    lamg = s.speeds(zg)
    K = G / lamg[None, :, None, :]
    mask = np.tril(np.ones((N + 1, N + 1), bool))
    K = np.where(mask[None, None], K, 0.0)
    Gb = G[:, :, :, 0]                                # (nm, n, N+1): G(z_p, 0)
    A0 = np.transpose(Gb[:, :nm, :] + np.einsum("ilp,lj->ijp", Gb[:, nm:, :], s.Q0), (2, 0, 1))
    H = np.transpose(Gb[:, nm:, :], (2, 0, 1)).copy()
    # exact zeros for the imposed entries a0_ij, i <= j (up to round-off)
    for i in range(nm):
        for j in range(i, nm):
            A0[:, i, j] = 0.0
    return BacksteppingKernel(N, K, np.ascontiguousarray(A0), H, phig, n, nm, it, contraction,
                              key=system.key((N,)))


def cache_dir():
    """Kernel cache directory: ``$SBCONTROL_CACHE`` or ``~/.cache/sbcontrol``.

    Returns
    -------
    str
        Not created here.
    """
    from ..generated import cache_dir as root          # one root for every cache
    return root()


def load_or_solve_kernel(system, N, shipped=None, use_cache=True):
    """Kernel for ``system`` on grid ``N``: from a shipped file, the disk cache, or solved.

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
    shipped : str, optional
        Path of a precomputed ``.npz`` (e.g. bundled inside an FMU); used when its key
        (hash of Lambda, A, Q0, Q1 and N) matches.
    use_cache : bool
        Read/write ``cache_dir()/kernel-<key>.npz``.

    Returns
    -------
    BacksteppingKernel
        A file that does not load or has another key is ignored; a cache write that
        fails (OSError) is skipped.

    Raises
    ------
    KernelError
        The kernel had to be solved and the solve failed (see :func:`solve_kernel`).
    """
    key = system.key((int(N),))
    return load_or_solve(key, "kernel", BacksteppingKernel.load, lambda: solve_kernel(system, N),
                         shipped, use_cache)


def load_or_solve(key, prefix, load, solve, shipped=None, use_cache=True):
    """The first of ``shipped`` and ``cache_dir()/<prefix>-<key>.npz`` that loads (``load``)
    with a matching ``key``; else ``solve()``, written to the cache atomically.

    Parameters
    ----------
    key : str
        Cache key of the system and grid (``HyperbolicSystem.key``).
    prefix : str
        File name prefix of the kind of object.
    load : callable
        path -> object with a ``key`` attribute (raises OSError, ValueError or KeyError
        on a bad file).
    solve : callable
        () -> object, when nothing loads.
    shipped : path-like, optional
        A file bundled with the caller, tried first.
    use_cache : bool
        Read and write the disk cache.

    Returns
    -------
    object
        The loaded or solved object.
    """
    path = os.path.join(cache_dir(), f"{prefix}-{key}.npz")
    for candidate in ([shipped] if shipped else []) + ([path] if use_cache else []):
        if os.path.exists(candidate):
            try:
                obj = load(candidate)
                if obj.key == key:
                    return obj
            except (OSError, ValueError, KeyError):
                pass
    obj = solve()
    if use_cache:
        try:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            tmp = path + f".{os.getpid()}.tmp.npz"
            obj.save(tmp)
            os.replace(tmp, path)
        except OSError:
            pass
    return obj


def characteristic_residual(kernel, system, margin=2):
    """Finite-difference residual of the kernel PDE (2.10a) for rows 1..n_-.

    r_ij = lambda_i(z) dK_ij/dz + d(K_ij lambda_j)/dzeta - sum_k K_ik a_kj   (2.10a)

    by central differences at interior nodes (p, q) with 1 <= q, q + 1 <= p - 1, p <= N - 1
    whose distance to every jump line of the row (the characteristics of K_ik, i < k <= n_-,
    from the corner (0, 0)) exceeds ``margin`` cells (across them K jumps or has a kink), and,
    for j < i, to the characteristic of K_ij into the corner (1, 1) (a kink: the constant
    artificial boundary value meets the diagonal data there with a different slope).

    Parameters
    ----------
    kernel : BacksteppingKernel
    system : HyperbolicSystem
        The system it was solved for.
    margin : int
        Distance in cells to the jump and kink lines below which no residual is formed.

    Returns
    -------
    res : (n_-, n, N+1, N+1) array, NaN where not evaluated
    """
    N, nm, n = kernel.N, kernel.n_minus, kernel.n
    h = 1.0 / N
    z = np.arange(N + 1) * h
    lam = system.speeds(z)                 # (n, N+1)
    A = system.coupling(z)                 # (n, n, N+1)
    K = kernel.K
    res = np.full(K.shape, np.nan)
    P, Q = np.meshgrid(np.arange(N + 1), np.arange(N + 1), indexing="ij")
    inner = (Q >= 1) & (Q + 1 <= P - 1) & (P <= N - 1)
    for i in range(nm):
        ok = inner.copy()
        for k in range(i + 1, nm):
            # distance (in cells) to the jump line phi_i(z) = phi_k(zeta), measured in zeta
            zeta_line = np.clip(system.psi(k, kernel.phig[i, P]), 0.0, 1.0)
            ok &= np.abs(Q * h - zeta_line) > margin * h
        for j in range(n):
            okj = ok.copy()
            if j < i:
                # kink along the characteristic into the corner (1, 1) (artificial BC side)
                cst = kernel.phig[i, N] - kernel.phig[j, N]
                zeta_sep = np.clip(system.psi(j, kernel.phig[i, P] - cst), 0.0, 1.0)
                okj &= np.abs(Q * h - zeta_sep) > margin * h
            G = K[i, j] * lam[j][None, :]
            dz = (K[i, j, 2:, :] - K[i, j, :-2, :]) / (2 * h)            # rows p = 1..N-1
            dG = (G[:, 2:] - G[:, :-2]) / (2 * h)                         # cols q = 1..N-1
            src = np.einsum("pqk,kq->pq", np.moveaxis(K[i], 0, -1), A[:, j, :])
            r = np.full((N + 1, N + 1), np.nan)
            r[1:-1, 1:-1] = (lam[i][1:-1, None] * dz[:, 1:-1] + dG[1:-1, :] - src[1:-1, 1:-1])
            r[~okj] = np.nan
            res[i, j] = r
    return res
