"""Measured numbers of ``rope-transport`` (docs/ropes.md): plant invariants, closed and
open loop, refinement of each resolution knob on its own, wall time per simulated second.

Prints (does not assert):
  * energy drift over 10 s without input, and the clamped-rope Bessel-mode error, versus the
    plant sub-step h;
  * the closed loop (defaults: dt = plant_h = dtau = 5 ms, M = 50, kernel_N = 100, 12 s):
    e_pose(12 s), max_t |e_pose|, wall time per simulated second in-process; the open loop;
  * each knob refined on its own (dt with plant_h and dtau tied to it: the plant sub-step
    equals the sample time as in the other hyperbolic examples; M; kernel_N; dtau alone):
    max over t of |pose - pose of the finest run| and e_pose(12 s).

Run: ``python benchmarks/bench_ropes.py [--quick]`` (~10 min on the shared 2-core machine;
``--quick``: the invariants and the default loops only).
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from sbcontrol_core.examples import get_example, resolve_parameters  # noqa: E402
from sbcontrol_core.examples.rope_transport import model_of  # noqa: E402
from sbcontrol_core.hyperbolic.plant import HyperbolicPlant  # noqa: E402
from sbcontrol_core.hyperbolic.ropes import (RopePlant, clamped_rope_mode,  # noqa: E402
                                             rope_block_system)
from sbcontrol_core.loop import run_closed_loop  # noqa: E402
from _common import load, machine  # noqa: E402  benchmarks/_common.py

EX = get_example("rope-transport")
PARAMS = resolve_parameters(EX)
MODEL = model_of(PARAMS)
P = MODEL.P


def invariants():
    print("plant invariants (tricopters at rest)")
    print(f"{'h (s)':>8} {'energy drift 10 s':>18} {'Bessel mode err 5 s':>20}")
    om, X, dX = clamped_rope_mode(P, 1)

    def exact(z, t):
        s, cz = P.s(z), P.speed(z)
        v, qz = -om * X(s) * np.sin(om * t), dX(s) * np.cos(om * t)
        return np.vstack([s ** 0.25 * (v + cz * qz), s ** 0.25 * (v - cz * qz)])
    z = np.linspace(0, 1, 301)
    for h in (4e-3, 2e-3, 1e-3):
        pl = RopePlant(MODEL, PARAMS["w0"], MODEL.half_sine_deflection(0.05), h)
        E0, drift = pl.energy(), 0.0
        for _ in range(250):
            pl.step(np.zeros(4), 0.04)
            drift = max(drift, abs(pl.energy() - E0) / E0)
        bp = HyperbolicPlant(rope_block_system(P), [], lambda zz: exact(zz, 0.0), h)
        err = 0.0
        for _ in range(100):
            bp.step([0.0], 0.05)
            err = max(err, np.max(np.abs(bp.evaluate(z) - exact(z, bp.t))))
        print(f"{h:8.0e} {drift:18.2e} {err / np.max(np.abs(exact(z, 0))):20.2e}")
    print(f"  omega_1 = {om:.6f} rad/s (Bessel root), Delta = {P.Delta:.4f} s")


def run(**kw):
    dt = kw.pop("dt", EX.dt)
    M = kw.pop("M", EX.M)
    t0 = time.perf_counter()
    res = run_closed_loop(EX, dt=dt, M=M, params=kw)
    return res, time.perf_counter() - t0


def pose(res):
    d = res.diagnostics
    return res.time, np.column_stack([d["x_m"], d["y_m"], d["theta"]])


def loops():
    print("\nclosed and open loop (defaults, 12 s)")
    for loop in ("closed", "open"):
        run(loop=loop)                       # warm-up (compilation, kernel)
        res, wall = run(loop=loop)
        e = res.diagnostics["e_pose"]
        last = res.time >= 10.0
        print(f"  {loop:6s}: e_pose(0) = {e[0]:.3f}, e_pose(12) = {e[-1]:.2e}, "
              f"min/max e_pose on [10, 12] s = {e[last].min():.2e}/{e[last].max():.2e}, "
              f"max|r'| = {np.max(np.abs(res.u)):.3f} m/s, "
              f"wall {wall / res.time[-1]:.2f} s per simulated s "
              f"(controller {1e3 * res.controller_time:.2f} ms/eval)")


def refinement():
    print("\nrefinement, each knob on its own; error = max_t |pose - pose_finest| (m, rad)")
    cases = {
        "dt = plant_h = dtau": [dict(dt=d, plant_h=d, dtau=d) for d in (1e-2, 5e-3, 2.5e-3)],
        "M": [dict(M=m) for m in (25, 50, 100)],
        "kernel_N": [dict(kernel_N=n) for n in (50, 100, 200)],
        "dtau": [dict(dtau=d) for d in (1e-2, 5e-3, 2.5e-3)],
    }
    for knob, settings in cases.items():
        runs = [run(**dict(s)) for s in settings]
        tf, pf = pose(runs[-1][0])
        print(f"  {knob}")
        for s, (res, wall) in zip(settings, runs[:-1]):
            t, p = pose(res)
            pi = np.column_stack([np.interp(tf, t, p[:, j]) for j in range(3)])
            err = np.max(np.abs(pi - pf))
            print(f"    {s}: err {err:.2e}, e_pose(12) = {res.diagnostics['e_pose'][-1]:.2e}, "
                  f"wall {wall / res.time[-1]:.2f} s/s")
        print(f"    finest {settings[-1]}: e_pose(12) = {runs[-1][0].diagnostics['e_pose'][-1]:.2e}, "
              f"wall {runs[-1][1] / runs[-1][0].time[-1]:.2f} s/s")


if __name__ == "__main__":
    print(machine())
    invariants()
    loops()
    if "--quick" not in sys.argv:
        refinement()
    print(f"after: {load()}")
