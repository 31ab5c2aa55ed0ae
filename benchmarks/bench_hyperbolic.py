"""Benchmark of the hyperbolic class: kernel solve, controller evaluation, closed loop.

Prints (does not assert):
  * kernel solve time (2.10) versus the grid N (cost ~ N^3) and versus n,
  * one controller evaluation (kernel integral + prediction (2.33) over Delta_{n-}) versus
    the predictor step dtau, the sample count M and n,
  * the closed loop of ``automatica2023`` (3 s, sample time 2e-3).

Run: ``python benchmarks/bench_hyperbolic.py`` (first run includes numba compilation; the
timings below are taken after a warm-up).
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from sbcontrol_core.examples import automatica2023 as ex  # noqa: E402
from sbcontrol_core.examples import get_example  # noqa: E402
from sbcontrol_core.hyperbolic.controller import SolutionBasedController  # noqa: E402
from sbcontrol_core.hyperbolic.kernel import solve_kernel  # noqa: E402
from sbcontrol_core.hyperbolic.system import HyperbolicSystem  # noqa: E402
from sbcontrol_core.loop import run_closed_loop  # noqa: E402
from _common import load, machine  # noqa: E402  benchmarks/_common.py


def _timeit(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _eval_time(ctrl, w, x, n=200):
    ctrl.control(0.0, w, x)
    t0 = time.perf_counter()
    for _ in range(n):
        ctrl.control(0.0, w, x)
    return (time.perf_counter() - t0) / n


@njit(cache=True)
def _f_gen(w, x, d):
    out = np.empty(1)
    out[0] = -w[0] + np.sum(x)
    return out


@njit(cache=True)
def _c_gen(w, x, d):
    # n_+ = n_- here
    return 0.5 * np.sin(w[0]) * np.ones(x.shape[0])


def _kappa_gen(nh):
    @njit
    def kap(t, w):
        return -w[0] * np.ones(nh)
    return kap


def synthetic_system(n_half):
    """n x n system (n_- = n_+ = n_half) with spatially varying speeds and full coupling."""
    n = 2 * n_half

    def lam(z):
        z = np.asarray(z, float)
        pos = [3.0 + 0.5 * z - 0.4 * k for k in range(n_half)]
        neg = [-2.0 - 0.3 * z - 0.4 * k for k in range(n_half)]
        return np.array(pos + neg)

    def A(z):
        z = np.atleast_1d(np.asarray(z, float))
        a = np.zeros((n, n, z.size))
        for i in range(n):
            for j in range(n):
                if i != j:
                    a[i, j] = 0.2 * np.cos(i + 2 * j + z)
        return a

    return HyperbolicSystem(n_half, n_half, lam, A, -0.5 * np.eye(n_half), -0.5 * np.eye(n_half),
                            _f_gen, _c_gen, n_w=1, c_depends_on_xm0=False, name=f"synthetic{n}")


def main():
    s = ex.system()
    solve_kernel(s, 20)                       # warm-up / compile
    print("== kernel solve (2.10), automatica2023 (n = 4, rows 1..n_- = 2)")
    print(f"{'N':>5} {'time s':>8} {'iter':>5} {'contraction':>12}")
    kernels = {}
    for N in (50, 100, 200):
        t0 = time.perf_counter()
        k = solve_kernel(s, N)
        dt = time.perf_counter() - t0
        kernels[N] = k
        print(f"{N:5d} {dt:8.2f} {k.iterations:5d} {k.contraction:12.3g}")

    p = ex.make_plant({"plant_h": 2e-3})
    for _ in range(50):
        p.step(np.zeros(2), 2e-3)
    print("\n== one controller evaluation, automatica2023 (prediction over Delta_2 = 0.381 s)")
    print(f"{'N':>5} {'M':>5} {'dtau':>8} {'tau steps':>9} {'build s':>8} {'eval ms':>8}")
    for N, M, dtau in ((100, 400, 4e-3), (100, 400, 2e-3), (100, 400, 1e-3), (100, 800, 2e-3),
                       (100, 100, 2e-3), (200, 400, 2e-3)):
        t0 = time.perf_counter()
        c = SolutionBasedController(s, ex.kappa, M, kernel=kernels[N], dtau=dtau, tag="automatica2023")
        tb = time.perf_counter() - t0
        o = p.outputs(M)
        te = _eval_time(c, o["w"], o["x"])
        print(f"{N:5d} {M:5d} {dtau:8.1e} {c.taus.size - 1:9d} {tb:8.2f} {1e3 * te:8.3f}")

    print("\n== scaling with n (synthetic n x n systems, n_- = n_+ = n/2, N = 50, M = 200, dtau = 2e-3)")
    print(f"{'n':>3} {'kernel s':>9} {'eval ms':>8}")
    for nh in (1, 2, 3):
        sy = synthetic_system(nh)
        solve_kernel(sy, 10)
        t0 = time.perf_counter()
        k = solve_kernel(sy, 50)
        tk = time.perf_counter() - t0
        kap = _kappa_gen(nh)
        c = SolutionBasedController(sy, kap, 200, kernel=k, dtau=2e-3)
        x = 0.1 * np.ones((2 * nh, 201))
        te = _eval_time(c, np.array([0.1]), x)
        print(f"{2 * nh:3d} {tk:9.2f} {1e3 * te:8.3f}")

    print("\n== closed loop automatica2023 (3 s, dt = 2e-3, M = 400, N = 100)")
    exm = get_example("automatica2023")
    run_closed_loop(exm, t_end=0.01, dt=2e-3, M=400)
    print(f"{'predictor':>10} {'wall s':>7} {'ms/eval':>8} {'|w(3)|':>10} "
          f"{'med|inv| [0.4,1.1]':>19} {'med|inv| [1.3,3]':>17}")
    for name, extra in (("heun", {}), ("euler", {"euler": 1})):
        run_closed_loop(exm, t_end=0.01, dt=2e-3, M=400, params=extra)
        r = run_closed_loop(exm, t_end=3.0, dt=2e-3, M=400, params=extra)
        inv = np.abs(np.column_stack([r.diagnostics["inv[1]"], r.diagnostics["inv[2]"]]))
        early = np.median(inv[(r.time >= 0.4) & (r.time <= 1.1)])
        late = np.median(inv[r.time >= 1.3])
        print(f"{name:>10} {r.wall_time:7.2f} {1e3 * r.controller_time:8.3f} "
              f"{np.linalg.norm(r.w[-1]):10.3e} {early:19.2e} {late:17.2e}")


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
