"""Trade-off of the fit order n_fit against the series length n_series (printed table).

For each (n_fit, n_series):
* linear example (explicit backstepping is the exact reference): max relative
  deviation of u over a closed-loop run, at t = 0 (the sin³(2πz) initial state)
  and for t >= 0.1;
* csl2024: closed loop 5 s — max|u|, |w(5)|, and the max deviation of u from a
  high-order reference run (n_fit = 12, n_series = 96);
* the controller time per evaluation.

Run:  python benchmarks/parabolic_orders.py
"""
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sbcontrol_core.base import SbcontrolError  # noqa: E402
from sbcontrol_core.examples import get_example, resolve_parameters  # noqa: E402
from sbcontrol_core.examples import parabolic_linear as lin  # noqa: E402
from sbcontrol_core.loop import run_closed_loop  # noqa: E402
from sbcontrol_core.parabolic.linear import LinearBacksteppingController  # noqa: E402
from _common import load, machine  # noqa: E402  benchmarks/_common.py

CONFIGS = [(6, 24), (8, 16), (8, 24), (8, 32), (10, 20), (10, 30), (10, 40), (10, 60),
           (12, 24), (12, 36), (12, 48), (12, 60), (14, 56)]


def linear_errors(n_fit, n_series):
    ex = get_example("parabolic-linear")
    p = resolve_parameters(ex)
    ref = run_closed_loop(ex, t_end=2.0, dt=1e-3)
    sb = ex.make_controller(dict(p, n_fit=n_fit, n_series=n_series), 30)
    bs = LinearBacksteppingController(ex.make_system(p), lin.F, lin.b,
                                      lin.place_gains(p["k1"], p["k0"]), M=30)
    d = np.array([abs(sb.control(0, ref.w[k], ref.x[k])[0] - bs.control(0, ref.w[k], ref.x[k])[0])
                  for k in range(0, ref.time.size, 5)])
    scale = np.max(np.abs(ref.u))
    return d[0] / scale, d[20:].max() / scale


def paper_recipe_u0(N=30):
    """|u(0)| with the paper's (35)-(36): invert the N x N odd Vandermonde matrix."""
    import math
    from sbcontrol_core.parabolic.controller import SampledTransformation, series_weights
    from sbcontrol_core.parabolic.taylor import TaylorODE
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    plant = ex.make_plant(p)
    out = plant.outputs(N)
    tr = SampledTransformation(p["r"], "dirichlet", N)
    xbar = tr.T @ out["x"][0]
    z = np.arange(N + 1) / N
    V = np.stack([z[1:] ** (2 * k + 1) for k in range(N)], axis=1)          # (36)
    a = np.linalg.solve(V, xbar[1:])                                          # (35)
    Y = a * np.array([math.factorial(2 * k + 1) / math.factorial(k) for k in range(N)])
    taylor = TaylorODE(ex.make_system(p).f, ex.make_kappa(p), 2, N)
    c = taylor.coefficients(out["w"], Y)
    u0 = series_weights(N, True) @ c + tr.integral @ out["x"][0]
    return np.linalg.cond(V), u0


def main():
    cond, u0 = paper_recipe_u0()
    print(f"paper recipe (35)-(36), N = M = 30: cond(V_N) = {cond:.1e}, u(0) = {u0:.3e}")
    ex = get_example("csl2024")
    t0 = time.perf_counter()
    reference = run_closed_loop(ex, params=dict(n_fit=12, n_series=96))
    print(f"{'n_fit':>5} {'n_ser':>5} | {'lin t=0':>9} {'lin t>=.1':>9} | "
          f"{'max|u|':>8} {'|w(5)|':>9} {'max|du|':>9} | {'us/eval':>7}")
    for n_fit, n_series in CONFIGS:
        e0, e1 = linear_errors(n_fit, n_series)
        try:
            res = run_closed_loop(ex, params=dict(n_fit=n_fit, n_series=n_series))
            du = np.max(np.abs(res.u - reference.u))
            row = (f"{np.max(np.abs(res.u)):8.3g} {np.linalg.norm(res.w[-1]):9.2e} {du:9.2e} | "
                   f"{1e6 * res.controller_time:7.1f}")
        except SbcontrolError as exc:
            row = f"failed: {exc}"[:40]
        print(f"{n_fit:5d} {n_series:5d} | {e0:9.2e} {e1:9.2e} | {row}")
    print(f"(table in {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
