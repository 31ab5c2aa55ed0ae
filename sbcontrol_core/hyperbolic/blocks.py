"""Block-diagonal backstepping kernel (2.10) for a PDE of uncoupled subsystems.

A :class:`~sbcontrol_core.hyperbolic.system.HyperbolicSystem` built with ``blocks`` (one
label per component) consists of subsystems that Lambda, A, Q0 and Q1 do not couple (only
the ODE does, through f and c).  The kernel equations (2.10) then decouple: K_ij = 0 for
i, j in different blocks (the unique solution), and each block's kernel is the kernel of the
block as a system of its own, whose speeds are strictly ordered (2.2b) while the speeds of
different blocks may coincide (e.g. the x and y directions of one rope, ``docs/ropes.md``).
:func:`solve_block_kernel` solves every distinct block once with
:func:`~sbcontrol_core.hyperbolic.kernel.solve_kernel` (cached per block by its own key) and
assembles the :class:`~sbcontrol_core.hyperbolic.kernel.BacksteppingKernel` of the whole
system, which the controller uses unchanged.
"""
from __future__ import annotations

import hashlib

import numpy as np

from .kernel import BacksteppingKernel, load_or_solve, load_or_solve_kernel
from .system import HyperbolicSystem

__all__ = ["block_subsystem", "solve_block_kernel", "load_or_solve_block_kernel",
           "block_kernel_key"]


def block_subsystem(system, label):
    """Block ``label`` of ``system`` as a HyperbolicSystem of its own (no ODE; f, c zero).

    Parameters
    ----------
    system : HyperbolicSystem
        Built with ``blocks``.
    label : int
        One of ``system.block_ids``.

    Returns
    -------
    sub : HyperbolicSystem
    idx_minus, idx_plus : int arrays
        Global indices of its x_- and x_+ components (ascending).
    """
    idx = system.block_components(label)
    nm = system.n_minus
    im, ip = idx[idx < nm], idx[idx >= nm]
    npl = ip.size

    def lam(z):
        return system.lam(z)[idx]

    def A(z):
        return system.A(z)[np.ix_(idx, idx)]

    sub = HyperbolicSystem(im.size, npl, lam, A, system.Q0[np.ix_(ip - nm, im)],
                           system.Q1[np.ix_(im, ip - nm)], lambda w, xm0, d: np.zeros(0),
                           lambda w, xm0, d: np.zeros(npl), n_w=0,
                           name=f"{system.name}-block{label}")
    return sub, im, ip


def block_kernel_key(system, N):
    """Cache key of the assembled kernel: the linear data, N and the block labels.

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
        Kernel grid.

    Returns
    -------
    str
        20 hex digits.
    """
    h = hashlib.sha256((system.key((int(N),)) + repr(system.blocks.tolist())).encode())
    return h.hexdigest()[:20]


def solve_block_kernel(system, N, use_cache=True):
    """Kernel rows 1..n_- of (2.10) of a block-structured ``system`` on grid N.

    Each distinct block (by its own kernel key) is solved once (or loaded from the cache
    with ``use_cache``); the assembled kernel is block diagonal.

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
        Grid z_p = p/N.
    use_cache : bool
        Load/store every block kernel in the disk cache.

    Returns
    -------
    BacksteppingKernel
        K_ij = 0 across blocks; ``iterations`` and ``contraction`` the largest over the
        blocks; ``key`` = :func:`block_kernel_key`.

    Raises
    ------
    KernelError
        A block's kernel solve failed.
    """
    N = int(N)
    n, nm, npl = system.n, system.n_minus, system.n_plus
    K = np.zeros((nm, n, N + 1, N + 1))
    A0 = np.zeros((N + 1, nm, nm))
    H = np.zeros((N + 1, nm, npl))
    solved = {}
    iterations, contraction = 0, 0.0
    for label in system.block_ids:
        sub, im, ip = block_subsystem(system, label)
        key = sub.key((N,))
        if key not in solved:
            solved[key] = load_or_solve_kernel(sub, N, use_cache=use_cache)
        kb = solved[key]
        cols = np.concatenate([im, ip])
        for a, i in enumerate(im):
            K[i, cols] = kb.K[a]
            A0[:, i, im] = kb.A0[:, a, :]
            H[:, i, ip - nm] = kb.H[:, a, :]
        iterations = max(iterations, kb.iterations)
        contraction = max(contraction, kb.contraction)
    zg = np.arange(N + 1) / N
    phig = np.array([system.phi(k, zg) for k in range(n)])
    return BacksteppingKernel(N, K, A0, H, phig, n, nm, iterations, contraction,
                              key=block_kernel_key(system, N))


def load_or_solve_block_kernel(system, N, shipped=None, use_cache=True):
    """As :func:`~sbcontrol_core.hyperbolic.kernel.load_or_solve_kernel` for a block system.

    Parameters
    ----------
    system : HyperbolicSystem
    N : int
    shipped : str, optional
        Path of a precomputed ``.npz``, used when its key matches.
    use_cache : bool
        Read/write ``cache_dir()/blockkernel-<key>.npz`` (and the block kernels).

    Returns
    -------
    BacksteppingKernel

    Raises
    ------
    KernelError
        The kernel had to be solved and a block's solve failed.
    """
    return load_or_solve(block_kernel_key(system, N), "blockkernel", BacksteppingKernel.load,
                         lambda: solve_block_kernel(system, N, use_cache), shipped, use_cache)
