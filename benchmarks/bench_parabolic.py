"""Speed of the parabolic solution-based controller and closed loop (printed, not asserted).

Side by side in one run:
* one controller evaluation for csl2024 at the default orders: compiled Taylor
  kernel vs the identical algorithm interpreted by Python (numba's ``py_func``:
  the naive baseline);
* the plant step (dt = 1 ms) and the 5 s closed loop in-process.
Targets (issue #2): <= 100 us per evaluation, <= 2 s for the 5 s loop.

Run:  python benchmarks/bench_parabolic.py
"""
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sbcontrol_core.examples import get_example, resolve_parameters  # noqa: E402
from sbcontrol_core.loop import run_closed_loop  # noqa: E402
from sbcontrol_core.parabolic import taylor  # noqa: E402


def per_call(fn, n):
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main():
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    plant = ex.make_plant(p)
    ctrl = ex.make_controller(p, 30)
    plant.step(-1.0, 0.05)
    out = plant.outputs(30)
    w, x = out["w"], out["x"]
    t_eval = per_call(lambda: ctrl.control(0.0, w, x), 3000)
    c, lin = ctrl.kappa_taylor(0.0, w, x)
    code, cs = ctrl.taylor._arrays
    args = (code, cs, ctrl.taylor.n_w, w, lin[:ctrl.n_fit], ctrl.n_series,
            ctrl.taylor.f_slots, ctrl.taylor.kappa_slot, ctrl.taylor._work, 0.0,
            ctrl.taylor._sig)
    t_kernel = per_call(lambda: taylor.taylor_kernel(*args), 3000)
    t_naive = per_call(lambda: taylor.taylor_kernel.py_func(*args), 5)
    print(f"csl2024, n_fit={ctrl.n_fit}, n_series={ctrl.n_series}, tape {len(ctrl.taylor.tape.ops)} ops")
    print(f"  controller evaluation          {1e6 * t_eval:9.1f} us   (target <= 100 us)")
    print(f"    Taylor kernel, compiled      {1e6 * t_kernel:9.1f} us")
    print(f"    Taylor kernel, pure Python   {1e6 * t_naive:9.1f} us   "
          f"(naive baseline, x{t_naive / t_kernel:.0f})")
    t_step = per_call(lambda: plant.step(0.0, 1e-3), 2000)
    t_out = per_call(lambda: plant.outputs(30), 2000)
    print(f"  plant step (1 ms, N=40)        {1e6 * t_step:9.1f} us;  outputs(30) {1e6 * t_out:.1f} us")
    t0 = time.perf_counter()
    res = run_closed_loop(ex, t_end=5.0, dt=1e-3)
    wall = time.perf_counter() - t0
    print(f"  5 s closed loop, dt = 1 ms     {wall:9.2f} s    (target <= 2 s; "
          f"{res.time.size} samples, controller {1e6 * res.controller_time:.1f} us/eval)")
    print(f"  naive-baseline estimate for the loop: {res.time.size * t_naive:.1f} s "
          f"of Taylor arithmetic alone")
    print(f"  (sanity: |w(5)| = {np.linalg.norm(res.w[-1]):.3e})")


if __name__ == "__main__":
    main()
