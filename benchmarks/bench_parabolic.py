"""Speed of the parabolic solution-based controller and closed loop (printed, not asserted).

Side by side in one run, interleaved (benchmarks/_common.py), with the machine's load:
* one controller evaluation for csl2024 at the default orders (n_fit = 12,
  n_series = 60, M = 30): ``control`` (the one compiled call with the Taylor recurrence
  generated for the tape, ``parabolic.taylor_code``) against the same call with the
  interpreted recurrence (``generate=False``: the compiled call before the generated one,
  and the fallback) and ``control_reference`` (the step-by-step path: input checks in
  Python, matvec, the Taylor kernel with its sums in program order, the series by numpy);
  the Taylor recurrence alone: generated, interpreted in program order, and run by
  Python (the naive baseline);
* the same for csl2024-tracking (a Gevrey reference: its Taylor coefficients come
  from Python at every call) and thesis-neumann (Robin law);
* the plant step (dt = 1 ms) and the 5 s closed loop in-process.
Targets: <= 15 us per csl2024 evaluation (issue 20; issue 2: <= 100 us), <= 2 s for the
5 s loop.

Baseline (e430a64, before issue 20 = the "reference" column, which is that code path):
csl2024 evaluation 149 us at load 0.8-2 on the 2 cores, 202 us at load 8 (issue 20: 38-60
us on a quieter machine), Taylor kernel 77 us (21 us quieter), 5 s loop 2.7 s.  After
(load 8, interleaved with the reference): csl2024 75.6 us (2.7x), csl2024-tracking 123 us
(2.0x), thesis-neumann 105 us (2.1x).

Generated recurrence (wt-ctrlspeed, the interpreted call = 975c360's in the same run, load
1.5): csl2024 5.3 us vs 11.6 (2.2x), csl2024-tracking 9.1 vs 16.0 (1.8x: its three Gevrey
signals are evaluated in Python at every call), thesis-neumann 5.1 vs 11.5 (2.2x); the
interpreted cost was linear in N (~140 ns per Taylor order), i.e. the
interpretation and its chain of dependent sums, not the O(N^2) arithmetic.

Run:  python benchmarks/bench_parabolic.py
"""
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import load, machine, per_call  # noqa: E402

from sbcontrol_core.examples import get_example, resolve_parameters  # noqa: E402
from sbcontrol_core.loop import run_closed_loop  # noqa: E402
from sbcontrol_core.parabolic import ParabolicController, taylor, taylor_code  # noqa: E402


def _setup(name):
    ex = get_example(name)
    p = resolve_parameters(ex)
    plant = ex.make_plant(p)
    ctrl = ex.make_controller(p, 30)
    plant.step(np.array([-1.0]), 0.05)
    out = plant.outputs(30)
    return ex, plant, ctrl, out["w"], out["x"]


def main():
    print(machine())
    print("one controller evaluation (us, best of 5 interleaved blocks):")
    print(f"{'example':>18} {'compiled call':>14} {'interpreted':>12} {'reference':>10} "
          f"{'speed-up':>9}")
    for name in ("csl2024", "csl2024-tracking", "thesis-neumann"):
        ex, plant, ctrl, w, x = _setup(name)
        interp = ParabolicController(ctrl.system, ctrl.kappa, M=ctrl.M, n_fit=ctrl.n_fit,
                                     n_series=ctrl.n_series, gamma=ctrl.gamma, generate=False)
        assert ctrl.generated and not interp.generated
        t = per_call({"fast": lambda: ctrl.control(0.0, w, x),
                      "interp": lambda: interp.control(0.0, w, x),
                      "ref": lambda: ctrl.control_reference(0.0, w, x)}, 2000)
        print(f"{name:>18} {1e6 * t['fast']:14.1f} {1e6 * t['interp']:12.1f} "
              f"{1e6 * t['ref']:10.1f} {t['interp'] / t['fast']:8.1f}x   "
              f"(target <= 15 us for csl2024)")
        if name == "csl2024":
            csl = (ex, plant, ctrl, w, x)
    ex, plant, ctrl, w, x = csl
    c, lin = ctrl.kappa_taylor_reference(0.0, w, x)
    code, cs = ctrl.taylor._arrays
    y = lin[:ctrl.n_fit].copy()
    args = (code, cs, ctrl.taylor.n_w, w, y, ctrl.n_series,
            ctrl.taylor.f_slots, ctrl.taylor.kappa_slot, ctrl.taylor._work, 0.0,
            ctrl.taylor._sig)
    src, n_rows = taylor_code.generate(code, cs, ctrl.taylor.n_w, ctrl.taylor.f_slots,
                                       ctrl.taylor.kappa_slot)
    gen = taylor_code.load(src).taylor
    P = taylor_code.row_length(ctrl.n_series)
    gargs = (np.zeros(n_rows * P), P, ctrl.n_series, w, y, 0.0, ctrl.taylor._sig,
             np.empty(ctrl.n_series + 1))
    t = per_call({"gen": lambda: gen(*gargs), "kernel": lambda: taylor.taylor_kernel(*args)},
                 2000)
    k = t["kernel"]
    naive = per_call({"py": lambda: taylor._taylor_recurrence(*args, np.empty(ctrl.n_series + 1))},
                     3, repeat=2)["py"]
    print(f"csl2024 Taylor recurrence (tape {len(ctrl.taylor.tape.ops)} ops, N = "
          f"{ctrl.n_series}): {1e6 * t['gen']:.1f} us generated, {1e6 * k:.1f} us interpreted "
          f"(program order), {1e6 * naive:.0f} us in pure Python (x{naive / k:.0f})")
    t_step = per_call({"step": lambda: plant.step(0.0, 1e-3)}, 1000)["step"]
    t_out = per_call({"out": lambda: plant.outputs(30)}, 1000)["out"]
    print(f"plant step (1 ms, N = 40) {1e6 * t_step:.1f} us; outputs(30) {1e6 * t_out:.1f} us")
    t0 = time.perf_counter()
    res = run_closed_loop(ex, t_end=5.0, dt=1e-3)
    wall = time.perf_counter() - t0
    print(f"5 s closed loop, dt = 1 ms: {wall:.2f} s (target <= 2 s; {res.time.size} samples, "
          f"controller {1e6 * res.controller_time:.1f} us/eval in the loop); "
          f"|w(5)| = {np.linalg.norm(res.w[-1]):.3e}")
    print(f"after: {load()}")


if __name__ == "__main__":
    main()
