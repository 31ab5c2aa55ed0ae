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
+ 2 doStep.  ``--fmi3``: the same per-call split for the FMI 3 FMUs (fmpy FMU3Slave
on the raw C functions, arrays in one call each) with pythonfmu3's stock binary and
with the native one (fmus/native/fmi3.c), plus fmi3GetContinuousStateDerivatives of
the model-exchange plant.  Timing only - no assertions.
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


def _fmi3_split(example, paths, steps):
    """us per call of one FMI 3 closed-loop step (plant get w, x; controller set w, x and
    get u; plant set u; two doStep), of a one-value get and set (the binary's fixed cost)
    and of the ME plant's derivative evaluation: raw C calls (ctypes, preallocated
    arrays) on instances fmpy set up."""
    import ctypes as C
    import shutil

    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Model, FMU3Slave
    vp, sz, D, U, B = C.c_void_p, C.c_size_t, C.c_double, C.c_uint32, C.c_bool

    def open_fmu(path, cls, me=False):
        md = read_model_description(str(path))
        d = extract(str(path))
        iface = md.modelExchange if me else md.coSimulation
        f = cls(guid=md.guid, unzipDirectory=d, modelIdentifier=iface.modelIdentifier,
                instanceName=path.stem)
        f.instantiate()
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        L = f.dll
        for name in ("fmi3GetFloat64", "fmi3SetFloat64"):
            getattr(L, name).argtypes = [vp, C.POINTER(U), sz, C.POINTER(D), sz]
        L.fmi3DoStep.argtypes = [vp, D, D, B] + [C.POINTER(B)] * 3 + [C.POINTER(D)]
        L.fmi3GetContinuousStateDerivatives.argtypes = [vp, C.POINTER(D), sz]

        def buf(name):
            v = {x.name: x for x in md.modelVariables}[name]
            n = int(np.prod([int(x.start) for x in v.dimensions])) if v.dimensions else 1
            return (U * 1)(v.valueReference), (D * n)(), n
        return f, d, L, buf

    p, pd, PL, pbuf = open_fmu(paths["plant_cs"], FMU3Slave)
    c, cd, CL, cbuf = open_fmu(paths["controller_cs"], FMU3Slave)
    pc, cc = vp(p.component), vp(c.component)
    names = [n for n in ("w", "x") if n in {v.name for v in
                                             read_model_description(str(paths["controller_cs"])).modelVariables}]
    pio = {n: pbuf(n) for n in names + ["u", "time"]}
    cio = {n: cbuf(n) for n in names + ["u"]}
    flags, last = [B() for _ in range(3)], D()
    t = dict.fromkeys(("plant get w, x", "controller set w, x", "controller get u",
                       "plant set u", "doStep x2", "get 1 value (time)", "set 1 value (u)"), 0.0)
    dt = example.dt
    for k in range(steps):
        t0 = time.perf_counter()
        for n in names:
            PL.fmi3GetFloat64(pc, pio[n][0], 1, pio[n][1], pio[n][2])
        t1 = time.perf_counter()
        for n in names:
            CL.fmi3SetFloat64(cc, cio[n][0], 1, pio[n][1], pio[n][2])
        t2 = time.perf_counter()
        CL.fmi3GetFloat64(cc, cio["u"][0], 1, cio["u"][1], cio["u"][2])
        t3 = time.perf_counter()
        PL.fmi3SetFloat64(pc, pio["u"][0], 1, cio["u"][1], cio["u"][2])
        t4 = time.perf_counter()
        PL.fmi3DoStep(pc, k * dt, dt, True, *map(C.byref, flags), C.byref(last))
        CL.fmi3DoStep(cc, k * dt, dt, True, *map(C.byref, flags), C.byref(last))
        t5 = time.perf_counter()
        PL.fmi3GetFloat64(pc, pio["time"][0], 1, pio["time"][1], 1)
        t6 = time.perf_counter()
        PL.fmi3SetFloat64(pc, pio["u"][0], 1, cio["u"][1], cio["u"][2])
        t7 = time.perf_counter()
        for key, a, b in zip(t, (t0, t1, t2, t3, t4, t5, t6), (t1, t2, t3, t4, t5, t6, t7)):
            t[key] += b - a
    out = {k: 1e6 * v / steps for k, v in t.items()}
    for f, d in ((p, pd), (c, cd)):
        f.terminate()
        f.freeInstance()
        shutil.rmtree(d, ignore_errors=True)
    if "plant_me" in paths:
        m, md_, ML, _ = open_fmu(paths["plant_me"], FMU3Model, me=True)
        m.enterContinuousTimeMode()
        n = C.c_size_t()
        m.fmi3GetNumberOfContinuousStates(m.component, C.byref(n))
        dx, mc = (D * n.value)(), vp(m.component)
        t0 = time.perf_counter()
        for _ in range(steps):
            ML.fmi3GetContinuousStateDerivatives(mc, dx, n.value)
        out[f"ME derivatives ({n.value} states)"] = 1e6 * (time.perf_counter() - t0) / steps
        m.terminate()
        m.freeInstance()
        shutil.rmtree(md_, ignore_errors=True)
    return out


def bench_fmi3(example_name="csl2024", M=30, steps=1000, out_dir=None):
    """Print the FMI 3 per-call overhead, pythonfmu3's stock binary vs the native one."""
    import os

    from fmus.build import build_example
    from sbcontrol_core.examples import get_example
    ex = get_example(example_name)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(out_dir or tmp)
        native = build_example(example_name, M, root / "native3", fmi=3)
        os.environ["SBCONTROL_STOCK_BINARY"] = "1"
        try:
            stock = build_example(example_name, M, root / "stock3", fmi=3)
        finally:
            del os.environ["SBCONTROL_STOCK_BINARY"]
        _fmi3_split(ex, native, 50)                                # warm (numba, imports)
        rows = {"stock": _fmi3_split(ex, stock, steps), "native": _fmi3_split(ex, native, steps)}
    print(f"FMI 3 {example_name}, M = {M}: us per call, mean of {steps} steps (raw C calls)")
    print(f"{'call':>30} {'stock':>9} {'native':>9} {'stock-native':>13}")
    for key in rows["stock"]:
        a, b = rows["stock"][key], rows["native"][key]
        print(f"{key:>30} {a:9.1f} {b:9.1f} {a - b:13.1f}")
    return rows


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
    parser.add_argument("--fmi3", action="store_true",
                        help="FMI 3 per-call overhead, stock vs native binary (first M)")
    args = parser.parse_args(argv)
    if args.fmi3:
        bench_fmi3(args.example, args.M[0], min(args.steps, 2000))
        return 0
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
