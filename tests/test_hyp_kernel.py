"""Backstepping kernel (2.10): residuals, target property (2.11), refinement, cache."""
import os

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from sbcontrol_core.examples import automatica2023 as ex
from sbcontrol_core.hyperbolic.controller import SolutionBasedController
from sbcontrol_core.hyperbolic.kernel import (BacksteppingKernel, characteristic_residual,
                                              load_or_solve_kernel, solve_kernel)


@pytest.fixture(scope="module")
def kernels(tmp_path_factory):
    s = ex.system()
    return {N: solve_kernel(s, N) for N in (25, 50, 100)}


def test_structure_and_boundary_conditions(kernels):
    s = ex.system()
    k = kernels[50]
    N = k.N
    z = np.arange(N + 1) / N
    lam = s.speeds(z)
    A = s.coupling(z)
    assert 3 <= k.iterations <= 30 and k.contraction < 0.1
    # E_-^T A0 strictly lower triangular
    assert np.all(k.A0[:, 0, :] == 0) and np.all(k.A0[:, 1, 1] == 0)
    # (2.10b) on the diagonal for the entries with diagonal data (j in +)
    for i in range(2):
        for j in (2, 3):
            Kd = k.K[i, j, np.arange(N + 1), np.arange(N + 1)]
            np.testing.assert_allclose(Kd * (lam[j] - lam[i]), A[i, j], atol=1e-12)
    # (2.10c) with a0_ij = 0 (i <= j) at zeta = 0 for z > 0
    G0 = k.K[:, :, 1:, 0] * lam[None, :, 0, None]
    for i in range(2):
        for j in range(i, 2):
            bc = G0[i, j] + G0[i, 2] * s.Q0[0, j] + G0[i, 3] * s.Q0[1, j]
            assert np.max(np.abs(bc)) < 1e-12
    # (2.12) H = K(z, 0) Lambda(0) E_+
    np.testing.assert_allclose(k.H, np.transpose(k.K[:, 2:, :, 0] * lam[None, 2:, 0, None], (2, 0, 1)),
                               atol=1e-12)


def test_characteristic_residual_shrinks(kernels):
    s = ex.system()
    r = {N: np.abs(characteristic_residual(kernels[N], s)) for N in (50, 100)}
    p99 = {N: np.nanpercentile(r[N], 99) for N in r}
    mx = {N: np.nanmax(r[N]) for N in r}
    assert mx[100] < 1.5e-3, mx
    assert p99[50] / p99[100] > 2.2, p99
    assert np.nanmedian(r[100]) < 2e-5


def test_refinement_order(kernels):
    """Away from the jump lines K converges at second order; A0, H at >= 1.4."""
    k25, k50, k100 = kernels[25], kernels[50], kernels[100]
    d1 = np.abs(k25.H - k50.H[::2]).max()
    d2 = np.abs(k50.H - k100.H[::2]).max()
    assert np.log2(d1 / d2) > 1.8, (d1, d2)
    a1 = np.abs(k25.A0 - k50.A0[::2]).max()
    a2 = np.abs(k50.A0 - k100.A0[::2]).max()
    assert np.log2(a1 / a2) > 1.4, (a1, a2)
    # K on z = 1, entries without a jump there (row 1: K_11, K_13, K_14)
    e1 = np.abs(k25.K[0, [0, 2, 3], -1] - k50.K[0, [0, 2, 3], -1, ::2]).max()
    e2 = np.abs(k50.K[0, [0, 2, 3], -1] - k100.K[0, [0, 2, 3], -1, ::2]).max()
    assert np.log2(e1 / e2) > 1.6, (e1, e2)
    # the jump of K_12 (corner (0, 0) characteristic) is resolved: values on both sides
    # of the jump on z = 1 differ by O(1) and agree between grids
    b, v = k100.column_pieces(ex.system(), 100, 0, 1)
    jumps = np.where(np.diff(b) == 0)[0]
    assert jumps.size == 1 and abs(v[jumps[0] + 1] - v[jumps[0]]) > 0.1


def _target_residual(ker, h, M, T=0.9):
    """(2.28) at tau = Delta_i for the simulated open loop (u = 0):

    x~_-,i(0, t + Delta_i) = x~_-,i(1, t) + int_0^Delta_i c~_i(psi_i(Delta_i - s), w, x_-(0)) ds
    with x~ = T_b[x] (2.9) computed from the plant samples and c~ from A0, H (2.31).
    ``ker``: a kernel or a list of kernels (then the list of their residuals, from one
    simulation: the open loop does not depend on the kernel, and sampling the plant
    costs ~4x the transforms).
    """
    kers = list(ker) if isinstance(ker, (list, tuple)) else [ker]
    s = ex.system()
    # tag: the example's own predictor (the on-disk numba cache of make_controller; an
    # untagged predictor is compiled anew in every process, ~2.5 s)
    ctrls = [SolutionBasedController(s, ex.kappa, M, kernel=k, dtau=4e-3, tag="automatica2023")
             for k in kers]
    p = ex.make_plant({"plant_h": h})
    K = int(round(T / h))
    ts, ys, ws, x1 = [], [], [], []
    for k in range(K + 1):
        o = p.outputs(M)
        ts.append(p.t)
        ys.append(o["y"])
        ws.append(o["w"])
        x1.append([c.transform(o["x"])[:, -1] for c in ctrls])
        if k < K:
            p.step(np.zeros(2), h)
    ts = np.array(ts)
    Y, W = CubicSpline(ts, np.array(ys)), CubicSpline(ts, np.array(ws))
    x1 = np.array(x1)
    out = [_target_worst(kk, s, ts, Y, W, x1[:, j], K, h, T) for j, kk in enumerate(kers)]
    return out if isinstance(ker, (list, tuple)) else out[0]


def _target_worst(ker, s, ts, Y, W, X1, K, h, T):
    zg = np.arange(ker.N + 1) / ker.N
    worst = 0.0
    for i in range(2):
        D = s.Delta_minus[i]
        sig = np.linspace(0, D, 201)
        wq = np.full(201, 2.0)
        wq[1::2] = 4.0
        wq[[0, -1]] = 1.0
        wq *= (sig[1] - sig[0]) / 3
        zz = s.psi(i, D - sig)
        a0 = np.array([np.interp(zz, zg, ker.A0[:, i, j]) for j in range(2)])
        hh = np.array([np.interp(zz, zg, ker.H[:, i, j]) for j in range(2)])
        for k in range(0, K + 1, max(1, int(round(0.02 / h)))):
            t = ts[k]
            if t + D > T:
                break
            yy, ww = Y(t + sig), W(t + sig)
            cc = np.column_stack([np.expm1(ww[:, 0]), 2 * ww[:, 1] + ww[:, 2]])
            integrand = np.sum(a0.T * yy, axis=1) + np.sum(hh.T * cc, axis=1)
            worst = max(worst, abs(Y(t + D)[i] - (X1[k, i] + wq @ integrand)))
    return worst


def test_target_property(kernels):
    r_coarse = _target_residual(kernels[50], 2e-3, 400)
    # a wrong kernel (A0 of the wrong sign) on the same open-loop run violates it grossly
    bad = BacksteppingKernel(kernels[100].N, kernels[100].K, -kernels[100].A0, kernels[100].H,
                             kernels[100].phig, 4, 2)
    r_fine, r_bad = _target_residual([kernels[100], bad], 1e-3, 800)
    assert r_fine < 1e-5, r_fine
    assert r_coarse / r_fine > 2.5, (r_coarse, r_fine)
    assert r_bad > 100 * r_fine, (r_bad, r_fine)


@pytest.mark.slow
def test_target_property_fine():
    s = ex.system()
    assert _target_residual(solve_kernel(s, 200), 5e-4, 1600) < 3e-6


def test_cache_and_shipped_file(tmp_path, monkeypatch, kernels):
    monkeypatch.setenv("SBCONTROL_CACHE", str(tmp_path / "cache"))
    s = ex.system()
    k1 = load_or_solve_kernel(s, 25)
    files = os.listdir(tmp_path / "cache")
    assert len(files) == 1 and files[0].startswith("kernel-")
    k2 = load_or_solve_kernel(s, 25)
    assert np.array_equal(k1.K, k2.K)
    shipped = tmp_path / "k.npz"
    kernels[50].save(shipped)
    k3 = load_or_solve_kernel(s, 50, shipped=str(shipped), use_cache=False)
    assert np.array_equal(k3.K, kernels[50].K) and k3.key == kernels[50].key
    # a shipped file for another grid is ignored (key mismatch) -> solved
    k4 = load_or_solve_kernel(s, 25, shipped=str(shipped), use_cache=False)
    assert k4.N == 25


@pytest.mark.parametrize("which", ["backstepping", "observer"])
def test_kernel_failures_have_their_own_message(which):
    """A kernel solve that stops short (here: one sweep allowed) or becomes non-finite
    raises KernelError naming the equation, the grid and what to look at; the CLI prints
    it as one line (it is an SbcontrolError)."""
    from sbcontrol_core.base import KernelError, SbcontrolError
    from sbcontrol_core.hyperbolic.kernel import solve_kernel
    from sbcontrol_core.hyperbolic.observer_kernel import solve_observer_kernel
    solve, eq = ((solve_kernel, r"backstepping kernel \(2\.10\)") if which == "backstepping"
                 else (solve_observer_kernel, r"observer kernel \(38\)"))
    with pytest.raises(KernelError, match=eq + r": the Picard iteration did not converge in 1 "
                                          r"sweeps on the N = 8 grid .*nearly equal speeds"):
        solve(ex.system(), 8, max_iter=1)
    import copy
    huge = copy.copy(ex.system())                     # the example's system is shared
    A0 = huge.A
    huge.A = lambda z: 1e200 * np.asarray(A0(z), float)      # overflows in the first sweeps
    with np.errstate(all="ignore"), \
            pytest.raises(KernelError, match=eq + r": the iteration became non-finite at sweep \d"):
        solve(huge, 8, max_iter=5)
    assert issubclass(KernelError, SbcontrolError)
