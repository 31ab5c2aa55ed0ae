#!/usr/bin/env python
"""Cost per communication step: in-process closed loop vs the FMU loop via fmpy.

    python benchmarks/bench_fmu.py [--example csl2024] [--M 30 200] [--steps 2000]
                                   [--repeat 3] [--no-stock] [--no-rd] [--fmi3]

For each M, interleaved (benchmarks/_common.py: the candidates in turns, best of
--repeat), CPU us per communication step of the sample loop (ClosedLoopResult.cpu_time:
on the shared machine the wall time also holds the waits for a core): the in-process
loop (loop.run_closed_loop) and the FMU loop with fmpy's getReal/setReal (lists
converted each call) and with the preallocated ctypes fast path
(cosim.run_fmu_closed_loop(fast=True)), once with FMUs carrying the sbcontrol native
binary (fmus/native, the default build) and once with FMUs built *and run* with
SBCONTROL_STOCK_BINARY=1 (pythonfmu's stock binary; checked with
fmus.native.is_native), each ratio to in-process (targets, issue 20: native fast <= 1.3
at M = 30).  Also the split of one FMU step (plant outputs get, controller set+get, plant
set, 2 doStep), and rd-dirichlet's best row (N = 24, M = 30, dt = 0.02 s, p = 3: the input
polynomial passed as FMI 2 derivatives, native binary only; target <= 1.5).
``--fmi3``: the per-call split for the FMI 3 FMUs (fmpy FMU3Slave on the raw C
functions) with pythonfmu3's stock binary and with the native one (fmus/native/fmi3.c),
plus fmi3GetContinuousStateDerivatives of the model-exchange plant.  Timing only - no
assertions.

Baseline (e430a64, the code before issue 20, this script, M = 30, load 8.3 on the 2
cores, CPU us per step): in-process 355, native fmpy 1470 (4.14x), native fast 1514
(4.26x); rd-dirichlet best row 4.62x (issue 20, wall time on a quieter machine: 2.0x and
3.3x).  After (the same load): in-process 365, native fast 652 (1.78x), stock fast 632
(1.73x); rd-dirichlet 2.89x.

Baseline of the per-step work (975c360, before the shared buffers of the native binary;
``--M 30 --no-stock --repeat 5``, 2026-12-25, load 1.2-1.5, two runs alternating with the
code after them): csl2024 in-process 53.3 / 53.8, native fast 97.6 / 96.4 (1.83x /
1.79x); rd-dirichlet best row 3.29x / 3.20x.  After (wt-fmuloop, same runs): in-process
55.1 / 52.6, native fast 77.9 / 72.2 (1.41x / 1.37x); rd-dirichlet 1.66x / 1.70x.
Targets (issue 20): <= 1.3 and <= 1.5; each run prints its ratios next to them.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import interleaved, load, machine  # noqa: E402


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


def _cpu(res, wall):
    """CPU time of the sample loop (ClosedLoopResult.cpu_time; its wall time where the
    loop code predates it): on a shared machine the wall time also holds the waits for
    a core, which hit the longer FMU runs more."""
    cpu = getattr(res, "cpu_time", float("nan"))
    return cpu if cpu == cpu else res.wall_time


@contextlib.contextmanager
def stock_binary(on):
    """SBCONTROL_STOCK_BINARY=1 while building *and* running the stock FMUs (the build's
    freshness check hashes the binary choice: without it the stock folder is rebuilt
    native)."""
    old = os.environ.get("SBCONTROL_STOCK_BINARY")
    if on:
        os.environ["SBCONTROL_STOCK_BINARY"] = "1"
    else:
        os.environ.pop("SBCONTROL_STOCK_BINARY", None)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("SBCONTROL_STOCK_BINARY", None)
        else:
            os.environ["SBCONTROL_STOCK_BINARY"] = old


def _build(example, M, fmu_dir, stock, **kw):
    """Build (and warm) the FMUs of one binary; True if every FMU carries that binary."""
    from fmus.native import is_native
    from sbcontrol.cosim import run_fmu_closed_loop
    with stock_binary(stock):
        run_fmu_closed_loop(example, t_end=10 * kw.get("dt", example.dt), M=M, fmu_dir=fmu_dir,
                            **kw)
    fmus = list(Path(fmu_dir).glob("*.fmu"))
    return bool(fmus) and all(is_native(f) != stock for f in fmus)


def closed_loop_table(example, Ms, steps, repeat, with_stock=True):
    """us per communication step, in-process and through the FMUs, interleaved."""
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.loop import run_closed_loop
    t_end = steps * example.dt
    n = steps + 1
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for M in Ms:
            dirs = {"native": Path(tmp) / f"native_M{M}", "stock": Path(tmp) / f"stock_M{M}"}
            binaries = ["native"] + (["stock"] if with_stock else [])
            for b in binaries:
                if not _build(example, M, dirs[b], b == "stock"):
                    raise SystemExit(f"the {b} FMUs do not carry the {b} binary")
            run_closed_loop(example, t_end=10 * example.dt, M=M)          # numba warm

            def fmu(b, fast, M=M):
                def run():
                    with stock_binary(b == "stock"):
                        return run_fmu_closed_loop(example, t_end=t_end, M=M,
                                                   fmu_dir=dirs[b], fast=fast)
                return run
            cands = {"in-process": lambda M=M: run_closed_loop(example, t_end=t_end, M=M)}
            for b in binaries:
                cands[f"{b} fmpy"] = fmu(b, False)
                cands[f"{b} fast"] = fmu(b, True)
            best = interleaved(cands, repeat, measure=_cpu)
            split = {}
            for b in binaries:
                with stock_binary(b == "stock"):
                    split[b] = _split(example, M, dirs[b], min(steps, 1000))
            rows.append((M, {k: 1e6 * v / n for k, v in best.items()}, split))
    print(f"{example.name}: {steps} steps of dt = {example.dt:g} s, best of {repeat} "
          f"interleaved runs (sample loop only, CPU us per communication step); {load()}")
    names = list(rows[0][1])
    print(f"{'M':>5} " + " ".join(f"{k:>12}" for k in names) + "   "
          + " ".join(f"{k + '/in':>13}" for k in names[1:]))
    for M, us, _ in rows:
        base = us["in-process"]
        print(f"{M:5d} " + " ".join(f"{us[k]:12.1f}" for k in names) + "   "
              + " ".join(f"{us[k] / base:13.2f}" for k in names[1:]))
    for M, _, split in rows:
        for binary, parts in split.items():
            print(f"  M={M} {binary} binary, fast-path split (us/step): "
                  + ", ".join(f"{k} {v:.1f}" for k, v in parts.items()))
    for M, us, _ in rows:
        if M == 30 and example.name in TARGET:
            print("  " + _against_target(example.name, us["native fast"] / us["in-process"]))
    return rows


RD_ROW = {"N_plant": 24, "hold_order": 3, "n_fit": 12}    # the README's best row

# issue 20: FMU loop / in-process targets, and the ratios of the baseline commit 975c360
# (docstring: before the native binary's shared buffers)
TARGET = {"csl2024": 1.3, "rd-dirichlet": 1.5}
BASELINE = {"csl2024": 1.80, "rd-dirichlet": 3.23}   # quiet machine (issue 20 brief)


def _against_target(name, ratio):
    return (f"{name}: native fast / in-process {ratio:.2f}, target <= {TARGET[name]:g} "
            f"({'met' if ratio <= TARGET[name] else 'not met'}); baseline 975c360 "
            f"{BASELINE[name]:.2f}")


def rd_best_row(repeat, dt=2e-2, M=30, t_end=5.0):
    """rd-dirichlet's best row (N = 24, M = 30, dt = 0.02 s, p = 3: the derivatives of u
    passed as FMI 2 output / input derivatives, native binary only) through the FMUs
    and in-process, interleaved."""
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.examples import get_example
    from sbcontrol_core.loop import run_closed_loop
    ex = get_example("rd-dirichlet")
    kw = {"dt": dt, "params": RD_ROW}
    with tempfile.TemporaryDirectory() as tmp:
        if not _build(ex, M, tmp, False, **kw):
            raise SystemExit("the rd-dirichlet FMUs do not carry the native binary")
        run_closed_loop(ex, t_end=10 * dt, M=M, **kw)
        cands = {"in-process": lambda: run_closed_loop(ex, t_end=t_end, M=M, **kw),
                 "native fast": lambda: run_fmu_closed_loop(ex, t_end=t_end, M=M, fmu_dir=tmp,
                                                            **kw)}
        res = {k: f() for k, f in cands.items()}
        best = interleaved(cands, repeat, measure=_cpu)
    diff = float(np.max(np.abs(res["native fast"].u - res["in-process"].u)))
    a, b = best["in-process"] / t_end, best["native fast"] / t_end
    print(f"rd-dirichlet best row (N = 24, M = 30, dt = {dt:g} s, p = 3), {t_end:g} s, best of "
          f"{repeat} interleaved: in-process {a:.4f} CPU s / sim s, FMUs (native, fast) "
          f"{b:.4f}, ratio {b / a:.2f}; max |u_fmu - u_in| = {diff:.1e}; {load()}")
    print("  " + _against_target("rd-dirichlet", b / a))
    return a, b


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--example", default="csl2024")
    parser.add_argument("--M", type=int, nargs="+", default=[30, 200])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-stock", dest="stock", action="store_false",
                        help="skip the stock-binary columns (SBCONTROL_STOCK_BINARY=1 FMUs)")
    parser.add_argument("--no-rd", dest="rd", action="store_false",
                        help="skip the rd-dirichlet best row")
    parser.add_argument("--fmi3", action="store_true",
                        help="FMI 3 per-call overhead, stock vs native binary (first M)")
    args = parser.parse_args(argv)
    print(machine())
    if args.fmi3:
        bench_fmi3(args.example, args.M[0], min(args.steps, 2000))
        return 0
    from sbcontrol_core.examples import get_example
    closed_loop_table(get_example(args.example), args.M, args.steps, args.repeat, args.stock)
    if args.rd:
        rd_best_row(args.repeat)
    print(f"after: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
