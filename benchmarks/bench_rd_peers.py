"""The peers' benchmark problem ``rd-dirichlet``: accuracy against the exact solution
and wall time per simulated second, for a ladder of resolutions and sample times.

    x_t = x_zz + 20 x,  x(0, t) = 0,  x(1, t) = u = ∫_0^1 k(1, ζ) x dζ,
    x(z, 0) = T⁻¹[sin πz],  exact: x(z, t) = e^{-π² t} x(z, 0),  5 s.

Errors, at the sample instants t_k (z on 201 equidistant points):
  sup   = max_{t_k <= 5, z} |x - x_exact| / ||x0||_inf
  L2    = max_{t_k <= 1} ||x - x_exact||_2 / ||x_exact(t_k)||_2
Time: wall time of the in-process master loop (``run_closed_loop``: outputs,
controller, recording, step; best of 3) divided by the 5 simulated seconds;
``setup`` = plant + controller construction (kernels, quadrature), once.

Columns: N = Chebyshev degree of the plant, M = sample intervals seen by the
controller, dt = sample time, p = degree of the input polynomial over a sample
period (0 = zero-order hold, as the FMUs do today).

    PYTHONPATH=$PWD python benchmarks/bench_rd_peers.py
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np

from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.examples import rd_dirichlet as rd
from sbcontrol_core.loop import run_closed_loop
from _common import load, machine  # noqa: E402  benchmarks/_common.py

T_END = 5.0
LADDER = [  # (N_plant, M, dt, hold_order); p = 3 loses stability near dt = 0.1 at M = 30
    (24, 30, 1e-3, 0),
    (24, 30, 2e-4, 0),
    (24, 30, 1e-2, 1),
    (24, 30, 1e-2, 2),
    (16, 16, 2e-2, 3),
    (16, 20, 2e-2, 3),
    (24, 30, 5e-2, 3),
    (24, 30, 2e-2, 3),
    (24, 30, 1e-2, 3),
    (24, 30, 1e-2, 4),
    (32, 40, 1e-2, 4),
]


def _params(N, M, p):
    return {"N_plant": N, "hold_order": p, "n_fit": min(12, M // 2)}


def errors(N, M, dt, p):
    """(sup, L2) against the exact solution, sampling the plant on a fine grid."""
    ex = get_example("rd-dirichlet")
    par = resolve_parameters(ex, _params(N, M, p))
    plant, ctrl = ex.make_plant(par), ex.make_controller(par, M)
    z = np.linspace(0.0, 1.0, 201)
    sup = l2 = 0.0
    K = int(round(T_END / dt))
    for k in range(K + 1):
        t = k * dt
        x, xe = plant.evaluate(z), rd.exact_solution(t, z)
        sup = max(sup, float(np.max(np.abs(x - xe))) / rd.X0_INF)
        if t <= 1.0 + 1e-12:
            l2 = max(l2, float(np.sqrt(np.mean((x - xe) ** 2) / np.mean(xe ** 2))))
        if k == K:
            break
        out = plant.outputs(M)
        if p:
            d = ctrl.control_hold(t, out["w"], out["x"], dt)
            plant.step(d[0], dt, d[1:])
        else:
            plant.step(ctrl.control(t, out["w"], out["x"]), dt)
    return sup, l2


def timing(N, M, dt, p, repeat=3):
    ex = get_example("rd-dirichlet")
    params = _params(N, M, p)
    t0 = time.perf_counter()
    par = resolve_parameters(ex, params)
    ex.make_plant(par), ex.make_controller(par, M)
    setup = time.perf_counter() - t0
    walls = [run_closed_loop(ex, t_end=T_END, dt=dt, M=M, params=params).wall_time
             for _ in range(repeat)]
    return min(walls) / T_END, setup


def main():
    print(f"rd-dirichlet (r = 20, 5 s), in-process; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}")
    print("errors at the sample instants; time = best of 3 loop runs / 5 simulated s")
    head = (f"{'N':>3} {'M':>3} {'dt':>7} {'p':>2} | {'sup err':>9} {'L2 err t<=1':>11} | "
            f"{'s / sim s':>9} {'setup s':>7}")
    print(head)
    print("-" * len(head))
    for N, M, dt, p in LADDER:
        sup, l2 = errors(N, M, dt, p)
        per_s, setup = timing(N, M, dt, p)
        print(f"{N:3d} {M:3d} {dt:7.0e} {p:2d} | {sup:9.1e} {l2:11.1e} | {per_s:9.4f} {setup:7.2f}")
    print("target: <= 1e-4 relative error at <= 0.05 s per simulated second")
    fmu_row(24, 30, 2e-2, 3)


def fmu_row(N, M, dt, p, repeat=3):
    """The bold README row through the plant and controller FMUs (fmpy, native binary:
    u' .. u^(p) passed as FMI 2 output / input derivatives), side by side with the
    in-process loop of the same run."""
    import tempfile

    from sbcontrol.cosim import run_fmu_closed_loop
    ex = get_example("rd-dirichlet")
    params = _params(N, M, p)
    with tempfile.TemporaryDirectory() as tmp:
        run_fmu_closed_loop(ex, t_end=dt, dt=dt, M=M, params=params, fmu_dir=tmp)  # build
        fmu, core = [], []
        for _ in range(repeat):                    # interleaved: a load spike hits both
            fmu.append(run_fmu_closed_loop(ex, t_end=T_END, dt=dt, M=M, params=params,
                                           fmu_dir=tmp))
            core.append(run_closed_loop(ex, t_end=T_END, dt=dt, M=M, params=params))
    diff = float(np.max(np.abs(fmu[0].u - core[0].u)))
    f, c = (min(r.wall_time for r in rs) / T_END for rs in (fmu, core))
    print(f"through the FMUs (N={N}, M={M}, dt={dt:g}, p={p}): {f:.4f} s / sim s "
          f"(in-process {c:.4f}, ratio {f / c:.2f}, interleaved, {load()}); "
          f"max |u_fmu - u_in-process| = {diff:.1e}")


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
