"""Time one evaluation of the automatica2023-regulation controllers, with the breakdown.

    PYTHONPATH=$PWD python benchmarks/bench_regulation.py [--M 100] [--repeat 200]

Prints min and median wall time per call (a loaded machine inflates the median; the
minimum is the figure to compare with the 2 ms sample time of the paper).  The parts of the
output-feedback regulator (59), in the order of one sample (Fig. 5):

    pde_update     PDE observer (32) over one sample (MOC sub-step, injection P(z) e_eta)
    ref_step       reference observer (5)
    retarded       retarded observer (43) Heun step + prediction (55)/(56) (Heun) with S_o (B.7)
    pde_samples    estimate samples xh(z_j), j = 0..M (sensor model)
    regulator      state-feedback regulator (31) on the estimates: v_p, q~, GNVIDE (60)
    total          OutputFeedbackRegulator.control (all of the above + bookkeeping)

Issue 20 targets at M = 400: state feedback <= 0.2 ms, output feedback <= 0.4 ms.  Baseline
975c360 against wt-ctrlspeed, this script run 3 times per tree alternately (A B A B A B,
2026-12-25, load 1.3-1.4 of 2 cores; min over the runs of the min per call, ms):

    part            975c360   after
    pde_update        0.078   0.077
    ref_step          0.011   0.008
    retarded          0.159   0.125   (f_o, c_o get their buffers borrowed)
    pde_samples       0.015   0.011
    regulator         0.374   0.247   (predictor 1.9x: see hyperbolic/predictor.py)
    total             0.687   0.584
    state feedback    0.383   0.265

Same u bit for bit (tests/test_hyp_predictor_reuse.py; closed loops of automatica2023 and
both regulation feedbacks compared with 975c360).  What is left in the state feedback
(0.26 ms): the predictor 0.13 (about 1200 arrays returned by f, c, kappa per evaluation,
each an allocation), the dense Sin product 0.06 (386 x 1604, 45 % non-zero: the
backstepping Volterra term), the q~ nodes 0.04 (580 more returned arrays), checks 0.01.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from sbcontrol_core.examples import get_example, resolve_parameters
from _common import load, machine  # noqa: E402  benchmarks/_common.py


def _time(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * min(ts), 1e3 * float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--M", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=200)
    a = ap.parse_args()
    E = get_example("automatica2023-regulation")
    vals = resolve_parameters(E, {"feedback": "output"})
    ctl = E.make_controller(vals, a.M)
    plant = E.make_plant(vals)
    dt = 2e-3
    # run the loop past Delta_1^+ so that the retarded observer and its predictor are active
    for k in range(300):
        out = plant.outputs(a.M)
        u = ctl.control(k * dt, out["w"], out["x"])
        plant.step(u, dt)
    assert ctl.ode.active
    out = plant.outputs(a.M)
    x, w = out["x"], out["w"]
    state = ctl.get_state()
    k = [300]

    def total():
        ctl.control(k[0] * dt, w, x)
        k[0] += 1
    ode = ctl.ode
    parts = {
        "pde_update": lambda: ctl.pde.update(out["eta"], u, np.zeros(2), dt),
        "ref_step": lambda: ctl.ref.step(np.zeros(2), dt),
        "retarded": lambda: ode._core(ode.omega, ode._rhs, True, ode.Bx, ode.Bw, ode.Be, ode.lagD,
                                      ode.dlag, ode.Kp, ode.K, ode.rlast, ode.dt, ode.W1, ode.W2,
                                      True),
        "pde_samples": lambda: ctl.pde.outputs(a.M),
        "regulator": lambda: ctl.reg.control(0.7, w, x, np.array([0.4, 0.0, 0.25])),
    }
    print(f"automatica2023-regulation, M = {a.M}, tau grid {ctl.reg.taus.size} nodes, "
          f"observer buffers {ode.Nb} samples, retarded prediction {ode.K} steps")
    print(f"{'part':<14} {'min ms':>8} {'median ms':>10}")
    for name, fn in parts.items():
        s = ctl.get_state()
        mn, md = _time(fn, a.repeat)
        ctl.set_state(s)
        print(f"{name:<14} {mn:8.3f} {md:10.3f}")
    ctl.set_state(state)
    mn, md = _time(total, a.repeat)
    print(f"{'total':<14} {mn:8.3f} {md:10.3f}")
    sf = E.make_controller(resolve_parameters(E, {"feedback": "state"}), a.M)
    mn, md = _time(lambda: sf.control(0.7, w, x), a.repeat)
    print(f"{'state feedback (31)':<20} {mn:8.3f} {md:10.3f}")


if __name__ == "__main__":
    print(machine())
    main()
    print(f"after: {load()}")
