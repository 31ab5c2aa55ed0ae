"""rope-transport: refining each resolution knob on its own (slow, ~7 min; `-m slow`).

Error = max over t of |pose - pose of the finest run| over the whole 12 s and over the
last 4 s (no late growth).  The sample time dt (plant sub-step and predictor step tied to
it) is first order (zero-order hold: x_-(1) - chi(1) = O(dt u')); M (sensor cells),
kernel_N and dtau alone are second order.  Measured (benchmarks/bench_ropes.py):
dt 1.41e-3 / 4.75e-4, M 2.3e-5 / 4.2e-6, kernel_N 6.7e-7 / 1.4e-7, dtau 1.8e-5 / 3.7e-6.
"""
import numpy as np
import pytest

from sbcontrol_core.examples import get_example
from sbcontrol_core.loop import run_closed_loop

EX = get_example("rope-transport")

KNOBS = {
    "dt": ([dict(dt=d, plant_h=d, dtau=d) for d in (1e-2, 5e-3, 2.5e-3)], 2.4),
    "M": ([dict(M=m) for m in (25, 50, 100)], 3.5),
    "kernel_N": ([dict(kernel_N=n) for n in (50, 100, 200)], 3.5),
    "dtau": ([dict(dtau=d) for d in (1e-2, 5e-3, 2.5e-3)], 3.5),
}


def _pose(settings):
    s = dict(settings)
    dt, M = s.pop("dt", EX.dt), s.pop("M", EX.M)
    res = run_closed_loop(EX, dt=dt, M=M, params=s)
    d = res.diagnostics
    return res.time, np.column_stack([d["x_m"], d["y_m"], d["theta"]]), d["e_pose"][-1]


@pytest.mark.slow
@pytest.mark.parametrize("knob", list(KNOBS))
def test_each_knob_converges(knob):
    settings, ratio = KNOBS[knob]
    runs = [_pose(s) for s in settings]
    tf, pf, _ = runs[-1]
    late = tf >= 8.0
    errs, late_errs = [], []
    for t, p, e_end in runs[:-1]:
        pi = np.column_stack([np.interp(tf, t, p[:, j]) for j in range(3)])
        errs.append(np.max(np.abs(pi - pf)))
        late_errs.append(np.max(np.abs(pi - pf)[late]))
        assert e_end <= 1e-3
    assert errs[0] / errs[1] > ratio, errs
    assert late_errs[1] < late_errs[0], late_errs
    assert errs[1] < 1e-3
