#!/usr/bin/env python
"""Cost per communication step: in-process closed loop vs the FMU loop via fmpy.

    python benchmarks/bench_fmu.py [--example csl2024] [--M 30 200] [--steps 2000]

For each M: the in-process loop (loop.run_closed_loop), the FMU loop with
fmpy's getReal/setReal (lists converted each call) and with the preallocated
ctypes fast path (cosim.run_fmu_closed_loop(fast=True)); best of --repeat runs,
microseconds per step, and the ratio to in-process (target <= 1.5 at M = 30).
With --native (default when a C compiler is found) the same FMUs with the
sbcontrol native binary (fmus/native) instead of pythonfmu's stock one.
Also the split of one FMU step: plant outputs get, controller set+get, plant set
+ 2 doStep.  Timing only - no assertions.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _best(fn, repeat):
    """Best loop wall time (ClosedLoopResult.wall_time: the sample loop only,
    without FMU extraction/instantiation) over ``repeat`` runs."""
    return min(fn().wall_time for _ in range(repeat))


def _split(example, M, fmu_dir, steps):
    """Per-call cost inside the fast loop (one FMU step broken down)."""
    import numpy as np

    from sbcontrol.cosim import FmuInstance, ensure_fmus, parameter_assignments
    from sbcontrol_core.examples import resolve_parameters
    values = resolve_parameters(example)
    paths = ensure_fmus(example, M, fmu_dir)
    p, c = FmuInstance(paths["plant"], "p"), FmuInstance(paths["controller"], "c")
    try:
        p.initialize(parameter_assignments(example, values, "plant"))
        c.initialize(parameter_assignments(example, values, "controller"))
        outs = [v.name for v in p.md.modelVariables if v.causality == "output"]
        cin = [v.name for v in c.md.modelVariables if v.causality == "input"]
        idx = [outs.index(n) for n in cin]
        gp, sc, gu, su = p.fast_getter(outs), c.fast_setter(cin), c.fast_getter(["u"]), \
            p.fast_setter(["u"])
        ps, cs = p.raw("fmi2DoStep"), c.raw("fmi2DoStep")
        tg = ts = tu = td = 0.0
        dt = example.dt
        for k in range(steps):
            t0 = time.perf_counter()
            y = gp().copy()
            t1 = time.perf_counter()
            sc(y[idx])
            u = gu().copy()
            t2 = time.perf_counter()
            su(u)
            t3 = time.perf_counter()
            ps(p.fmu.component, k * dt, dt, 1)
            cs(c.fmu.component, k * dt, dt, 1)
            t4 = time.perf_counter()
            tg += t1 - t0
            ts += t2 - t1
            tu += t3 - t2
            td += t4 - t3
        return {k: 1e6 * v / steps for k, v in
                {"plant get": tg, "controller set+get u": ts, "plant set u": tu,
                 "doStep x2": td}.items()}
    finally:
        p.close()
        c.close()


def _native_copy(fmu_dir):
    """Copy of ``fmu_dir`` whose FMUs carry the native binary (None without compiler)."""
    import shutil

    from fmus.native import install_into_fmu
    dest = Path(str(fmu_dir) + "_native")
    shutil.copytree(fmu_dir, dest, dirs_exist_ok=True)
    for fmu in dest.glob("*.fmu"):
        if not install_into_fmu(fmu):
            return None
    return dest


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--example", default="csl2024")
    parser.add_argument("--M", type=int, nargs="+", default=[30, 200])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-native", dest="native", action="store_false",
                        help="skip the native-binary columns")
    args = parser.parse_args(argv)
    import numpy as np

    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.examples import get_example
    from sbcontrol_core.loop import run_closed_loop
    ex = get_example(args.example)
    t_end = args.steps * ex.dt
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for M in args.M:
            fmu_dir = Path(tmp) / f"M{M}"
            run_fmu_closed_loop(ex, t_end=10 * ex.dt, M=M, fmu_dir=fmu_dir)   # build + warm
            run_closed_loop(ex, t_end=10 * ex.dt, M=M)                          # numba warm
            t_in = _best(lambda: run_closed_loop(ex, t_end=t_end, M=M), args.repeat)
            t_slow = _best(lambda: run_fmu_closed_loop(ex, t_end=t_end, M=M, fmu_dir=fmu_dir,
                                                       fast=False), args.repeat)
            t_fast = _best(lambda: run_fmu_closed_loop(ex, t_end=t_end, M=M, fmu_dir=fmu_dir,
                                                       fast=True), args.repeat)
            n = args.steps + 1
            split = {"stock": _split(ex, M, fmu_dir, min(args.steps, 1000))}
            nat = (np.nan, np.nan)
            native_dir = _native_copy(fmu_dir) if args.native else None
            if native_dir is not None:
                run_fmu_closed_loop(ex, t_end=10 * ex.dt, M=M, fmu_dir=native_dir)
                nat = tuple(1e6 * _best(lambda f=f: run_fmu_closed_loop(
                    ex, t_end=t_end, M=M, fmu_dir=native_dir, fast=f), args.repeat) / n
                    for f in (False, True))
                split["native"] = _split(ex, M, native_dir, min(args.steps, 1000))
            rows.append((M, 1e6 * t_in / n, 1e6 * t_slow / n, 1e6 * t_fast / n, nat, split))
    print(f"{args.example}: {args.steps} steps of dt = {ex.dt:g} s, best of {args.repeat} "
          f"(sample loop only, us per communication step)")
    print(f"{'M':>5} {'in-process':>11} {'FMU fmpy':>10} {'FMU fast':>10} "
          f"{'fmpy/in':>8} {'fast/in':>8} {'nat fmpy':>9} {'nat fast':>9} {'natfast/in':>10}")
    for M, a, b, c, (nb, nc), _ in rows:
        print(f"{M:5d} {a:11.1f} {b:10.1f} {c:10.1f} {b / a:8.2f} {c / a:8.2f} "
              f"{nb:9.1f} {nc:9.1f} {nc / a:10.2f}")
    for M, *_, split in rows:
        for binary, parts in split.items():
            print(f"  M={M} {binary} binary, fast-path split (us/step): "
                  + ", ".join(f"{k} {v:.1f}" for k, v in parts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
