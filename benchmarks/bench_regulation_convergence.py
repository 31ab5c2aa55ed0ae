"""Convergence study of automatica2023-regulation under refinement (issue 15, docs/sampling.md).

    python benchmarks/bench_regulation_convergence.py loop     [--dt 2e-3 1e-3 5e-4] [--t-end 6] [--set dtau=5e-4]
    python benchmarks/bench_regulation_convergence.py observer [--dt ...] [--t-end 4]
    python benchmarks/bench_regulation_convergence.py plant    [--plant-h 2e-3 5e-4] [--t-end 3]

``loop``: the output-feedback (or ``--feedback state``) loop with every internal step at
the sample time (the default of ``run_closed_loop`` since the Sampling change); prints the
max |y - r| and ||w_o - wh_o|| per 0.5 s window, the observed order between neighbouring
dt of the late window, and the wall time per simulated second.
``observer``: the plant driven by the state-feedback regulator (31), the observers of (59)
running alongside on eta, r and the applied u: the observer's own discretisation error.
``plant``: state feedback at dt = 2 ms on plants resolved at ``--plant-h``, with the
example's initial data and with initial data made compatible with the first input
(x_-(1, 0) = Q1 x_+(1, 0) + u(0), a smooth bump on [0.9, 1]).
Every number docs/sampling.md quotes is printed by one of these.  Slow: minutes per run
on an unloaded 2-core machine (the 0.5 ms output-feedback loop ~10 min).
"""
from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.examples import automatica2023 as base
from sbcontrol_core.examples import automatica2023_regulation as R
from sbcontrol_core.hyperbolic.plant import HyperbolicPlant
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


def study_plant(args):
    dt = 2e-3
    for h in args.plant_h:
        for compat in (0, 1):
            v = resolve_parameters(EX, {"feedback": "state", "plant_h": h, "dtau": dt})
            ctrl = EX.make_controller(v, args.M)
            p0 = EX.make_plant(v)
            o = p0.outputs(args.M)
            u0 = np.asarray(ctrl.control(0.0, o.w, o.x), float)
            x0b = base.x0_profile(v["x0_amplitude"])

            def x0(z, u0=u0, compat=compat):
                X = x0b(z)
                s = np.clip((np.asarray(z, float) - 0.9) / 0.1, 0.0, 1.0)
                if compat:                          # x_-(1, 0) = Q1 x_+(1, 0) + u(0), Q1 x_+(1, 0) = 0
                    X[:2] += np.outer(u0, s * s * (3 - 2 * s))
                return X
            plant = HyperbolicPlant(R.system(), x0=x0, w0=v["w0"], h=h, d=R.signal_source(v).d,
                                    d_hold=True, sensor_average=True)
            ctrl = EX.make_controller(v, args.M)
            src = R.signal_source(v)
            K = int(round(args.t_end / dt))
            T, E = [], []
            for k in range(K + 1):
                t = k * dt
                out = plant.outputs(args.M)
                u = ctrl.control(t, out.w, out.x)
                T.append(t)
                E.append(np.max(np.abs(out.y - src.r(t))))
                if k < K:
                    plant.step(u, dt)
            e = windows(np.array(T), np.array(E), 0.0, args.t_end)
            print(f"state feedback dt = 2e-3, plant_h = {h:g}, u(0) = {np.round(u0, 3)}, "
                  f"{'compatible' if compat else 'example'} initial data: max |y - r| " +
                  " ".join(f"[{a:.1f}] {val:.2e}" for a, val in e), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=("loop", "observer", "plant"))
    ap.add_argument("--dt", type=float, nargs="+", default=[2e-3, 1e-3, 5e-4])
    ap.add_argument("--plant-h", type=float, nargs="+", default=[2e-3, 5e-4])
    ap.add_argument("--t-end", type=float, default=None)
    ap.add_argument("--M", type=int, default=100)
    ap.add_argument("--feedback", default="output", choices=("output", "state"))
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                    help="loop study: explicit parameters, e.g. dtau=5e-4 (one knob at a time)")
    args = ap.parse_args()
    args.set = {k: float(v) for k, v in (a.split("=", 1) for a in args.set)}
    args.t_end = args.t_end or {"loop": 6.0, "observer": 4.0, "plant": 3.0}[args.study]
    print(f"# {platform.processor() or platform.machine()}, {platform.python_version()}; "
          f"M = {args.M}", flush=True)
    {"loop": study_loop, "observer": study_observer, "plant": study_plant}[args.study](args)


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
