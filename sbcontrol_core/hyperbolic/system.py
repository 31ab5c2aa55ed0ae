"""System class (2.1) of the thesis (Ch. 2), generalised as in the Automatica 2023 paper (2).

    w'(t)      = f(w, x_-(0, t), d)                         (2.1a)
    x_+(0, t)  = Q0 x_-(0, t) + c(w, x_-(0, t), d)          (2.1b)
    x_t        = Lambda(z) x_z + A(z) x                      (2.1c)
    x_-(1, t)  = Q1 x_+(1, t) + u(t)                         (2.1d)
    y          = G x_-(0, t) + g(w, d),   eta = x_+(1, t)    (paper (2e), (2f))

with Lambda = diag(lambda_1^-, .., lambda_{n-}^-, lambda_1^+, .., lambda_{n+}^+) and strictly
ordered speeds lambda_1^- > .. > lambda_{n-}^- > 0 > lambda_1^+ > .. > lambda_{n+}^+ (2.2b).

The class also tabulates the characteristic functions (2.4): the *signed* travel time
phi_k(z) = int_0^z dxi / lambda_k(xi) (= phi_i^- for the x_- components and = -phi_i^+
for the x_+ components) and its inverse psi_k, both as uniform-grid cubic Hermite tables
(interpolation error ~1e-14) that the numba kernels evaluate directly.
"""
from __future__ import annotations

import numpy as np

from ..base import SbcontrolError, check_finite

__all__ = ["HyperbolicSystem", "herm_eval"]

_CHECK_GRID = 1001      # points on which speeds / coupling are validated
_TABLE_SIZE = 8193      # uniform Hermite table size for phi and psi


def _as_callable_field(name, value, shape):
    """Return g(z) -> array shape + (m,) for z of shape (m,), from callable or constant."""
    if callable(value):
        return value
    arr = check_finite(name, value)
    if arr.shape != shape:
        raise SbcontrolError(f"{name} must have shape {shape}, got {arr.shape}")
    return lambda z: np.repeat(arr[..., None], np.size(z), axis=-1)


def herm_eval(ytab, dtab, x0, hx, x):
    """Evaluate a uniform-grid cubic Hermite table at ``x`` (clamped to the table range).

    Parameters
    ----------
    ytab, dtab : (T,) values and derivatives at x0 + k*hx
    x0, hx : float
    x : array_like

    Returns
    -------
    float ndarray
        Of the shape of ``x``; exact for cubics within the table.

    Examples
    --------
    >>> z = np.linspace(0.0, 1.0, 5)
    >>> herm_eval(z ** 3, 3 * z ** 2, 0.0, 0.25, [0.3, 2.0])    # clamped beyond 1
    array([0.027, 1.   ])
    """
    x = np.asarray(x, dtype=float)
    T = ytab.shape[0]
    s = np.clip((x - x0) / hx, 0.0, T - 1.0)
    k = np.minimum(s.astype(np.int64), T - 2)
    t = s - k
    h00 = (1 + 2 * t) * (1 - t) ** 2
    h10 = t * (1 - t) ** 2
    h01 = t * t * (3 - 2 * t)
    h11 = t * t * (t - 1)
    return (h00 * ytab[k] + h10 * hx * dtab[k] + h01 * ytab[k + 1] + h11 * hx * dtab[k + 1])


class HyperbolicSystem:
    """A heterodirectional n x n hyperbolic PDE coupled with a nonlinear ODE, class (2.1).

    Parameters
    ----------
    n_minus, n_plus : int
        Numbers n_- >= 1 and n_+ >= 0 of components transported towards z = 0 (actuated at
        z = 1) and towards z = 1.
    lam : callable or array_like
        ``lam(z)`` for z of shape (m,) returns the speeds, shape (n, m) (1/s, in z-units per
        second), n = n_- + n_+; a constant (n,) array is accepted too.
    A : callable or array_like
        ``A(z)`` for z of shape (m,) returns the in-domain coupling, shape (n, n, m) (1/s);
        the diagonal must vanish (Hu et al. 2016). A constant (n, n) array is accepted.
    Q0 : array_like, shape (n_+, n_-)
        Boundary coupling at z = 0 (2.1b).
    Q1 : array_like, shape (n_-, n_+)
        Boundary coupling at z = 1 (2.1d).
    f : callable
        ``f(w, xm0, d)`` -> (n_w,), ODE right-hand side (2.1a).
    c : callable
        ``c(w, xm0, d)`` -> (n_+,), nonlinear boundary coupling (2.1b).
    n_w : int
        ODE dimension.
    n_d : int, optional
        Disturbance dimension (default 0: d is an empty vector).
    G : array_like (n_y, n_-), optional; g : callable ``g(w, d)`` -> (n_y,), optional
        Output y = G x_-(0) + g(w, d) (paper (2e)).
    c_depends_on_xm0 : bool
        Whether c really depends on x_-(0) (the thesis class) or only on w (the paper's class,
        required by the cascaded controller variant).
    name : str
    blocks : array_like of int (n,), optional
        Block label of every component for a PDE made of uncoupled subsystems (e.g. the
        ropes of ``docs/ropes.md``): the ordering (2.2b) is then required only among the
        components of one block (equal speeds across blocks are allowed), and Lambda, A,
        Q0, Q1 must not couple different blocks (checked); every block needs an x_-
        component.  Default: one block (2.2b) over all components.  The kernel of such a
        system is block diagonal (:func:`~sbcontrol_core.hyperbolic.blocks.solve_block_kernel`).

    Raises
    ------
    SbcontrolError
        Bad sizes or block labels; Q0, Q1, G not finite or of the wrong shape; f or c
        not callable or returning the wrong shape at the origin; lam(z), A(z) (checked
        on 1001 points of [0, 1]) not finite, of the wrong shape, violating the speed
        ordering (2.2b), with a nonzero diagonal of A or coupling different blocks.
    """

    def __init__(self, n_minus, n_plus, lam, A, Q0, Q1, f, c, n_w, n_d=0, G=None, g=None,
                 c_depends_on_xm0=True, name="hyperbolic", blocks=None):
        self.n_minus = int(n_minus)
        self.n_plus = int(n_plus)
        if self.n_minus < 1 or self.n_plus < 0:
            raise SbcontrolError(f"need n_minus >= 1 and n_plus >= 0, got {n_minus}, {n_plus}")
        self.n = self.n_minus + self.n_plus
        self.n_x, self.n_u = self.n, self.n_minus     # the System protocol (base.System)
        self.x_labels = (tuple(f"x_{{-,{i + 1}}}" for i in range(self.n_minus))
                         + tuple(f"x_{{+,{i + 1}}}" for i in range(self.n_plus)))
        self.n_w = int(n_w)
        self.n_d = int(n_d)
        if self.n_w < 0 or self.n_d < 0:
            raise SbcontrolError("n_w and n_d must be non-negative")
        self.name = name
        n, nm, npl = self.n, self.n_minus, self.n_plus
        self.lam = _as_callable_field("lam", lam, (n,))
        self.A = _as_callable_field("A", A, (n, n))
        self.Q0 = self._matrix("Q0", Q0, (npl, nm))
        self.Q1 = self._matrix("Q1", Q1, (nm, npl))
        if not callable(f) or not callable(c):
            raise SbcontrolError("f and c must be callables f(w, xm0, d), c(w, xm0, d)")
        self.f, self.c = f, c
        self.G = None if G is None else self._matrix("G", G, (None, nm))
        self.g = g
        self.c_depends_on_xm0 = bool(c_depends_on_xm0)
        self.blocks = self._block_labels(blocks)
        self._validate()
        self._tabulate()

    @staticmethod
    def _matrix(name, value, shape):
        """Finite float matrix of ``shape`` (None entries: any size)."""
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise SbcontrolError(f"{name} must be a numeric matrix") from exc
        if arr.size == 0 and None not in shape and 0 in shape:
            arr = arr.reshape(shape)
        ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
        if not ok:
            raise SbcontrolError(f"{name} must have shape {shape}, got {arr.shape}")
        return check_finite(name, arr)

    def _block_labels(self, blocks):
        """(n,) int labels (all zero without ``blocks``); every block has an x_- component."""
        if blocks is None:
            return np.zeros(self.n, dtype=np.int64)
        try:
            b = np.asarray(blocks)
        except (TypeError, ValueError) as exc:
            raise SbcontrolError("blocks must be a sequence of integer labels") from exc
        if b.shape != (self.n,) or not np.issubdtype(b.dtype, np.integer):
            raise SbcontrolError(f"blocks must be {self.n} integer labels, got {blocks!r}")
        for lab in np.unique(b):
            if not np.any(b[: self.n_minus] == lab):
                raise SbcontrolError(f"block {lab} has no x_- component (not actuated)")
        return b.astype(np.int64)

    @property
    def block_ids(self):
        """Sorted distinct block labels."""
        return np.unique(self.blocks)

    def block_components(self, label):
        """Indices (ascending) of the components of block ``label``.

        Parameters
        ----------
        label : int

        Returns
        -------
        int ndarray
            Empty for an unknown label.
        """
        return np.flatnonzero(self.blocks == label)

    # ------------------------------------------------------------------ validation
    def _validate(self):
        n, nm = self.n, self.n_minus
        z = np.linspace(0.0, 1.0, _CHECK_GRID)
        lam = check_finite("lam(z)", self.lam(z))
        if lam.shape != (n, z.size):
            raise SbcontrolError(f"lam(z) must return shape (n, m) = {(n, z.size)}, got {lam.shape}")
        # (2.2b): lambda_1^- > .. > lambda_{n-}^- > 0 > lambda_1^+ > .. > lambda_{n+}^+
        if np.any(lam[:nm] <= 0.0):
            raise SbcontrolError("the first n_minus speeds must be positive on [0, 1] (2.2b)")
        if np.any(lam[nm:] >= 0.0):
            raise SbcontrolError("the last n_plus speeds must be negative on [0, 1] (2.2b)")
        for lab in self.block_ids:
            idx = self.block_components(lab)
            if idx.size > 1 and np.any(np.diff(lam[idx], axis=0) >= 0.0):
                raise SbcontrolError("speeds must be strictly descending lambda_1^- > .. > "
                                     "lambda_{n-}^- > 0 > lambda_1^+ > .. (2.2b) on all of [0, 1]"
                                     + (f" within block {lab}" if self.block_ids.size > 1 else ""))
        A = check_finite("A(z)", self.A(z))
        if A.shape != (n, n, z.size):
            raise SbcontrolError(f"A(z) must return shape (n, n, m) = {(n, n, z.size)}, got {A.shape}")
        if self.block_ids.size > 1:
            cross = self.blocks[:, None] != self.blocks[None, :]
            Q = np.zeros((n, n))
            Q[nm:, :nm] = self.Q0
            Q[:nm, nm:] = self.Q1
            if np.any(A[cross] != 0.0) or np.any(Q[cross] != 0.0):
                raise SbcontrolError("A(z), Q0 and Q1 must not couple different blocks")
        diag = np.abs(A[np.arange(n), np.arange(n)])
        if np.any(diag > 1e-13 * max(1.0, np.max(np.abs(A)))):
            raise SbcontrolError("A(z) must have a zero diagonal (a_ii = 0, Hu et al. 2016); "
                                 f"max |a_ii| = {diag.max():.3g}")
        # smoke-test the nonlinearities at the origin for shapes
        w0 = np.zeros(self.n_w)
        x0 = np.zeros(nm)
        d0 = np.zeros(self.n_d)
        fv = check_finite("f(0, 0, 0)", self.f(w0, x0, d0))
        if fv.shape != (self.n_w,):
            raise SbcontrolError(f"f must return shape ({self.n_w},), got {fv.shape}")
        cv = check_finite("c(0, 0, 0)", self.c(w0, x0, d0))
        if cv.shape != (self.n_plus,):
            raise SbcontrolError(f"c must return shape ({self.n_plus},), got {cv.shape}")

    # ------------------------------------------------------------------ characteristics
    def _tabulate(self):
        """Signed travel times phi_k and inverses psi_k on uniform Hermite tables (2.4)."""
        n = self.n
        T = _TABLE_SIZE
        zt = np.linspace(0.0, 1.0, T)
        self.z_tab = zt
        self.hz_tab = zt[1] - zt[0]
        # Gauss-Legendre (6 points) on every table cell: cumulative int of 1/lambda
        xg, wg = np.polynomial.legendre.leggauss(6)
        mids = 0.5 * (zt[:-1] + zt[1:])
        pts = (mids[:, None] + 0.5 * self.hz_tab * xg[None, :]).ravel()
        inv = 1.0 / self.lam(pts)                                    # (n, (T-1)*6)
        cell = 0.5 * self.hz_tab * (inv.reshape(n, T - 1, 6) @ wg)   # (n, T-1)
        self.phi_tab = np.concatenate([np.zeros((n, 1)), np.cumsum(cell, axis=1)], axis=1)
        lam_t = self.lam(zt)
        self.lam_tab = lam_t
        self.dphi_tab = 1.0 / lam_t
        self.phi1 = self.phi_tab[:, -1].copy()          # signed total travel time
        # psi_k on a uniform s-grid in [min(0, phi1), max(0, phi1)], via Newton on phi
        self.psi_s0 = np.minimum(0.0, self.phi1)
        self.psi_hs = np.abs(self.phi1) / (T - 1)
        self.psi_tab = np.empty((n, T))
        self.dpsi_tab = np.empty((n, T))
        for k in range(n):
            s = self.psi_s0[k] + self.psi_hs[k] * np.arange(T)
            # initial guess by linear interpolation of the (monotone) table
            if self.phi1[k] > 0:
                zg = np.interp(s, self.phi_tab[k], zt)
            else:
                zg = np.interp(s, self.phi_tab[k][::-1], zt[::-1])
            for _ in range(4):
                r = self.phi(k, zg) - s
                zg = np.clip(zg - r * self.lam(np.clip(zg, 0, 1))[k], 0.0, 1.0)
            self.psi_tab[k] = zg
            self.dpsi_tab[k] = self.lam(zg)[k]
        self.Delta_minus = self.phi1[: self.n_minus].copy()        # (2.4b)
        self.Delta_plus = -self.phi1[self.n_minus:].copy()         # (2.4d)

    def phi(self, k, z):
        """Signed travel time phi_k(z) = int_0^z dxi / lambda_k(xi) (s), z in [0, 1].

        Parameters
        ----------
        k : int
            Component index 0..n-1.
        z : float or array_like
            Clamped to [0, 1].

        Returns
        -------
        float ndarray
            Of the shape of ``z``: > 0 for x_- components, < 0 for x_+ ones (z > 0).
        """
        return herm_eval(self.phi_tab[k], self.dphi_tab[k], 0.0, self.hz_tab, z)

    def psi(self, k, s):
        """Inverse of :meth:`phi`: the z with phi_k(z) = s.

        Parameters
        ----------
        k : int
            Component index 0..n-1.
        s : float or array_like
            Signed travel time (s), clamped to the range of phi_k.

        Returns
        -------
        float ndarray
            z in [0, 1], of the shape of ``s``.
        """
        return herm_eval(self.psi_tab[k], self.dpsi_tab[k], self.psi_s0[k], self.psi_hs[k], s)

    def speeds(self, z):
        """Speeds lambda_k(z).

        Parameters
        ----------
        z : float or (m,) array_like

        Returns
        -------
        (n, m) float ndarray
        """
        return self.lam(np.atleast_1d(np.asarray(z, dtype=float)))

    def coupling(self, z):
        """In-domain coupling A(z).

        Parameters
        ----------
        z : float or (m,) array_like

        Returns
        -------
        (n, n, m) float ndarray
        """
        return self.A(np.atleast_1d(np.asarray(z, dtype=float)))

    def output(self, w, xm0, d=None):
        """Controlled output y = G x_-(0) + g(w, d) (paper (2e)); needs ``G`` (and ``g``).

        Parameters
        ----------
        w : (n_w,) array_like
        xm0 : (n_-,) array_like
            x_-(0, t).
        d : (n_d,) array_like, optional
            Disturbance (default zero).

        Returns
        -------
        (n_y,) float ndarray

        Raises
        ------
        SbcontrolError
            The system has no output (G is None).
        """
        if self.G is None:
            raise SbcontrolError("this system defines no output (G is None)")
        d = np.zeros(self.n_d) if d is None else np.asarray(d, float)
        y = self.G @ np.asarray(xm0, float)
        if self.g is not None:
            y = y + np.asarray(self.g(np.asarray(w, float), d), float)
        return y

    def key(self, extra=()):
        """A hash of the linear data (Lambda, A, Q0, Q1) for kernel caching.

        Lambda and A are sampled on 257 points of [0, 1]; all values are rounded to 14
        decimals before hashing (SHA-256).

        Parameters
        ----------
        extra : array_like of float
            Further numbers hashed with them (e.g. the kernel grid N).

        Returns
        -------
        str
            20 hex digits.
        """
        import hashlib
        z = np.linspace(0.0, 1.0, 257)
        h = hashlib.sha256()
        for arr in (np.array([self.n_minus, self.n_plus], float), self.lam(z), self.A(z),
                    self.Q0, self.Q1, np.asarray(extra, dtype=float)):
            h.update(np.ascontiguousarray(np.round(np.asarray(arr, float), 14)).tobytes())
        return h.hexdigest()[:20]
