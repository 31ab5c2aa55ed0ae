"""Convergence study of automatica2023-regulation under refinement (issue 15, docs/sampling.md).

    python benchmarks/bench_regulation_convergence.py loop     [--dt 4e-3 2e-3 1e-3 5e-4] [--t-end 8] [--M 400]
    python benchmarks/bench_regulation_convergence.py observer [--dt ...] [--t-end 8]
    python benchmarks/bench_regulation_convergence.py plant    [--plant-h 2e-3 1e-3 5e-4 2.5e-4] [--t-end 6]
    python benchmarks/bench_regulation_convergence.py resolution [--dt 2e-3] [--t-end 8]

``loop``: the output-feedback (or ``--feedback state``) loop with every internal step at
the sample time (the default of ``run_closed_loop`` since the Sampling change); prints the
max |y - r| and ||w_o - wh_o|| per 0.5 s window, the observed order between neighbouring
dt of the late window, and the wall time per simulated second.
``observer``: the plant driven by the state-feedback regulator (31), the observers of (59)
running alongside on eta, r and the applied u: the observer's own discretisation error.
``plant``: state feedback at dt = 2 ms on plants resolved at ``--plant-h``, the input held
or first-order extrapolated, with and without a soft start from the compatible value
(docs/sampling.md §3: the reflection cancellation has no robustness to the sub-sample
lag of any hold).
``resolution``: the output-feedback loop at one sample time with each resolution knob
refined on its own (M; kernel_N and observer_kernel_N at M = 100): the late max |y - r|
and ||w_o - wh_o|| and the CPU time per simulated second (issue 15 item 5: the defaults).
Every number docs/sampling.md quotes is printed by one of these.  Slow: minutes per run
on an unloaded 2-core machine (the 0.5 ms output-feedback loop ~10 min).
"""
from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.examples import automatica2023_regulation as R
from sbcontrol_core.loop import run_closed_loop
from _common import load, machine  # noqa: E402  benchmarks/_common.py

EX = get_example("automatica2023-regulation")


def windows(t, e, t0, t_end, width=0.5):
    return [(a, float(np.max(e[(t >= a) & (t < a + width + 1e-12)])))
            for a in np.arange(t0, t_end - 1e-9, width)]


def _table(rows, late):
    """rows: dt -> (windows e_y, windows e_wo, wall per simulated s)."""
    dts = list(rows)
    print("window [s]     " + "  ".join(f"dt={dt:.1e} e_y / e_wo   " for dt in dts))
    for k, (a, _) in enumerate(rows[dts[0]][0]):
        print(f"[{a:4.1f}, {a + 0.5:4.1f})  " + "  ".join(
            f"{rows[dt][0][k][1]:.3e} / " + (f"{rows[dt][1][k][1]:.3e}" if rows[dt][1] else "   -     ")
            + "   " for dt in dts))
    lates = [max(v for a, v in rows[dt][0] if a >= late) for dt in dts]
    print(f"late max |y - r| (t >= {late:g}): " + ", ".join(f"{v:.3e}" for v in lates))
    for (d0, e0), (d1, e1) in zip(zip(dts, lates), list(zip(dts, lates))[1:]):
        print(f"observed order {d0:.1e} -> {d1:.1e}: {np.log(e0 / e1) / np.log(d0 / d1):.2f}")
    if len(dts) > 2:
        print(f"observed order {dts[0]:.1e} -> {dts[-1]:.1e}: "
              f"{np.log(lates[0] / lates[-1]) / np.log(dts[0] / dts[-1]):.2f}")
    print("wall time per simulated second: " + ", ".join(f"{rows[dt][2]:.0f} s" for dt in dts))


def study_loop(args):
    rows = {}
    for dt in args.dt:
        t0 = time.perf_counter()
        r = run_closed_loop(EX, t_end=args.t_end, dt=dt, M=args.M,
                            params=dict(args.set, feedback=args.feedback))
        wall = (time.perf_counter() - t0) / args.t_end
        ey = windows(r.time, r.diagnostics["e_y"], 2.0, args.t_end)
        ew = (windows(r.time, r.diagnostics["e_wo"], 2.0, args.t_end)
              if "e_wo" in r.diagnostics else None)
        rows[dt] = (ey, ew, wall)
        print(f"dt = {dt:g}: done ({wall:.0f} s per simulated s)", flush=True)
    _table(rows, args.t_end - 2.0)


def study_observer(args):
    rows = {}
    for dt in args.dt:
        steps = {"observer_dt": dt, "plant_h": dt, "dtau": 2e-3}
        vs = resolve_parameters(EX, dict(steps, feedback="state"))
        vo = resolve_parameters(EX, dict(steps, feedback="output"))
        plant = EX.make_plant(vo)
        sf, ob = EX.make_controller(vs, args.M), EX.make_controller(vo, args.M)
        src = R.signal_source(vo)
        K = int(round(args.t_end / dt))
        t0 = time.perf_counter()
        T, E = [], []
        for k in range(K + 1):
            t = k * dt
            out = plant.outputs(args.M)
            u = sf.control(t, out.w, out.x)
            ob.observe(t, out.x[2:, -1], src.r(t), u)
            T.append(t)
            E.append(np.linalg.norm(np.concatenate([src.v(t)[2:], out.w]) - ob.w_o_hat))
            if k < K:
                plant.step(u, dt)
        wall = (time.perf_counter() - t0) / args.t_end
        e = windows(np.array(T), np.array(E), 1.0, args.t_end)
        rows[dt] = (e, None, wall)
        print(f"dt = {dt:g}: max ||w_o - wh_o|| per window " +
              " ".join(f"[{a:.1f}] {v:.2e}" for a, v in e), flush=True)
    lates = [max(v for a, v in rows[dt][0] if a >= args.t_end - 1.0) for dt in args.dt]
    print("late max ||w_o - wh_o||: " + ", ".join(f"dt={d:g}: {v:.3e}" for d, v in zip(args.dt, lates)))


def _fine_plant_run(h, hold, soft, t_end, M):
    """State feedback (31) at dt = 2 ms on a plant resolved at h; the input reaches the
    plant held (``zoh``) or as the line through the last two samples (``foh``, continuous;
    the plant takes one step per sub-step with the input at its start, which its
    characteristic grid interpolates linearly), after a soft start of ``soft`` seconds from
    the value compatible with the initial data (x_-(1, 0) = Q1 x_+(1, 0) + u(0)).
    Returns max |y - r| per 1 s window."""
    dt = 2e-3
    v = resolve_parameters(EX, {"feedback": "state", "plant_h": h, "dtau": dt})
    plant, ctrl, src = EX.make_plant(v), EX.make_controller(v, M), R.signal_source(v)
    n, K, nm = int(round(dt / h)), int(round(t_end / dt)), plant.system.n_minus
    o = plant.outputs(M)
    u_c = o.x[:nm, -1] - plant.system.Q1 @ o.x[nm:, -1]
    T, E, u_prev = [], [], None
    for k in range(K + 1):
        t = k * dt
        o = plant.outputs(M)
        u = np.asarray(ctrl.control(t, o.w, o.x), float)
        if soft > 0:
            s = min(t / soft, 1.0)
            u = u_c + s * s * (3 - 2 * s) * (u - u_c)
        T.append(t)
        E.append(np.max(np.abs(o.y - src.r(t))))
        if k == K:
            break
        slope = (u - u_prev) / dt if hold == "foh" and u_prev is not None else 0.0 * u
        for j in range(n):
            plant.step(u + slope * j * h, h)
        u_prev = u
    T, E = np.array(T), np.array(E)
    return [float(E[(T >= a) & (T < a + 1.0)].max()) for a in range(int(t_end))]


def study_plant(args):
    print("state feedback (31), dt = 2 ms; max |y - r| per 1 s window")
    print("plant h    hold  soft start  " + "  ".join(f"[{a},{a + 1})  " for a in range(int(args.t_end))))
    for h in args.plant_h:
        for hold, soft in (("zoh", 0.0), ("foh", 0.0), ("zoh", 0.3), ("foh", 0.3)):
            e = _fine_plant_run(h, hold, soft, args.t_end, args.M)
            print(f"{h:8.2e}   {hold}  {soft:4.1f} s      " + "  ".join(f"{x:.2e}" for x in e), flush=True)


RESOLUTION_LADDER = (("M", (50, 100, 200, 400)), ("kernel_N", (50, 100, 200)),
                     ("observer_kernel_N", (25, 50, 100)))


def study_resolution(args):
    dt = args.dt[0]
    late = args.t_end - 2.0
    print(f"dt = {dt:g}, late window [{late:g}, {args.t_end:g}] s, output feedback")
    print("knob               value  max|y - r|   ||w_o - wh_o||  CPU s per simulated s")
    for knob, values in RESOLUTION_LADDER:
        for value in values:
            M = value if knob == "M" else args.M
            params = dict(args.set, feedback="output")
            if knob != "M":
                params[knob] = value
            t0 = time.process_time()
            r = run_closed_loop(EX, t_end=args.t_end, dt=dt, M=M, params=params)
            cpu = (time.process_time() - t0) / args.t_end
            m = r.time >= late
            print(f"{knob:18s} {value:5d}  {r.diagnostics['e_y'][m].max():.3e}    "
                  f"{r.diagnostics['e_wo'][m].max():.3e}       {cpu:.2f}", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=("loop", "observer", "plant", "resolution"))
    ap.add_argument("--dt", type=float, nargs="+", default=None,
                    help="sample times (default 4e-3 2e-3 1e-3 5e-4; resolution: 2e-3)")
    ap.add_argument("--plant-h", type=float, nargs="+", default=[2e-3, 1e-3, 5e-4, 2.5e-4])
    ap.add_argument("--t-end", type=float, default=None)
    ap.add_argument("--M", type=int, default=100)
    ap.add_argument("--feedback", default="output", choices=("output", "state"))
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                    help="loop study: explicit parameters, e.g. dtau=5e-4 (one knob at a time)")
    args = ap.parse_args()
    args.set = {k: float(v) for k, v in (a.split("=", 1) for a in args.set)}
    args.dt = args.dt or ([2e-3] if args.study == "resolution" else [4e-3, 2e-3, 1e-3, 5e-4])
    args.t_end = args.t_end or {"loop": 8.0, "observer": 8.0, "plant": 6.0,
                                "resolution": 8.0}[args.study]
    print(f"# {platform.processor() or platform.machine()}, {platform.python_version()}; "
          f"M = {args.M}", flush=True)
    {"loop": study_loop, "observer": study_observer, "plant": study_plant,
     "resolution": study_resolution}[args.study](args)


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
