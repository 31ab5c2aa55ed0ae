"""General n_- x n_+ systems: kernel, controller and invariant beyond the 2 x 2 example."""
import numpy as np
import pytest
from numba import njit

from sbcontrol_core.hyperbolic import (HyperbolicPlant, HyperbolicSystem, SolutionBasedController,
                                       solve_kernel)


@njit(cache=True)
def _f(w, x, d):
    out = np.empty(1)
    out[0] = w[0] + np.sum(x)                  # unstable without control
    return out


@njit(cache=True)
def _c1(w, x, d):
    return np.sin(w[0]) * np.ones(1)


@njit(cache=True)
def _c2(w, x, d):
    out = np.empty(2)
    out[0] = np.sin(w[0])
    out[1] = 0.5 * w[0] ** 2
    return out


def _kappa_for(nm):
    @njit
    def kap(t, w):
        return (-3.0 / nm) * w[0] * np.ones(nm)   # w' = -2 w
    return kap


def _system(nm, npl):
    n = nm + npl

    def lam(z):
        z = np.asarray(z, float)
        return np.array([3.0 + 0.4 * z - 0.6 * k for k in range(nm)]
                        + [-2.0 - 0.3 * z - 0.6 * k for k in range(npl)])

    def A(z):
        z = np.atleast_1d(np.asarray(z, float))
        a = np.zeros((n, n, z.size))
        for i in range(n):
            for j in range(n):
                if i != j:
                    a[i, j] = 0.4 * np.cos(1.0 + i - 2 * j + z)
        return a

    Q0 = 0.5 * np.ones((npl, nm))
    Q1 = -0.4 * np.ones((nm, npl))
    return HyperbolicSystem(nm, npl, lam, A, Q0, Q1, _f, _c1 if npl == 1 else _c2, n_w=1,
                            c_depends_on_xm0=False)


@pytest.mark.parametrize("nm, npl, cascaded", [(1, 1, False), (1, 2, False), (2, 1, False),
                                               pytest.param(3, 1, False, marks=pytest.mark.slow), (3, 1, True)])
def test_invariant_general(nm, npl, cascaded):
    s = _system(nm, npl)
    ker = solve_kernel(s, 50)
    assert ker.contraction < 0.5
    kap = _kappa_for(nm)
    dt, M = 2e-3, 300
    ctrl = SolutionBasedController(s, kap, M, kernel=ker, dtau=dt, cascaded=cascaded)
    n = nm + npl
    x0 = lambda z: np.array([0.3 * np.sin(np.pi * (k + 1) * np.asarray(z, float)) ** 2
                             for k in range(n)])
    p = HyperbolicPlant(s, [0.2], x0, h=dt)
    T = s.Delta_minus.sum() + 0.8
    inv, ts = [], []
    for k in range(int(round(T / dt)) + 1):
        o = p.outputs(M)
        inv.append(np.abs(o["y"] - kap(p.t, o["w"])).max())
        ts.append(p.t)
        p.step(ctrl.control(p.t, o["w"], o["x"]), dt)
    inv, ts = np.array(inv), np.array(ts)
    t_conv = s.Delta_minus.sum() if cascaded else s.Delta_minus[-1]
    late = ts > t_conv + 0.4
    assert np.median(inv[late]) < 1e-4, (np.median(inv[late]), inv[late].max())
    assert inv[ts < 0.05].max() > 0.05          # violated at the start
    # Remark 2.3: between Delta_{n-} and sum_i Delta_i only the minimum-time variant has
    # x_-(0) = kappa(w) already (for n_- >= 2; for n_- = 2 the gap is (Delta_2, D1 + D2))
    if nm >= 2:
        gap = (ts > s.Delta_minus[-1] + 0.02) & (ts < s.Delta_minus.sum() - 0.02)
        if cascaded:
            assert np.median(inv[gap]) > 5e-3
        else:
            assert np.median(inv[gap]) < 5e-4
    assert abs(p.w[0]) < 0.2 * np.exp(-2 * (T - t_conv)) * 5
