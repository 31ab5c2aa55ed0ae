"""The parabolic controller's one compiled call equals its step-by-step reference path.

``ParabolicController.control`` runs the whole evaluation (matrix-vector product,
Taylor arithmetic, series) in one compiled call with reassociated sums;
``control_reference`` is the numpy / program-order path it replaced.  Both are
evaluated on the same samples along a closed-loop run, so every branch (ODE, no
ODE, tracking signals, Neumann actuation, input polynomial) is compared where
the loop actually goes, including t = 0 where the series is ill-conditioned.

Tolerance: 1e-12 relative to max(1, |u|), plus 2 ε Σ_k |ω_k c_k| — the rounding of
the series sum itself.  At csl2024's t = 0 the terms reach 1.7e6 and cancel to
u = -6.02, so *any* other summation order (numpy's own ``np.sum`` against its
``@``: 1.9e-10) moves u by ~1e-10; the reference is not more exact than that.
"""
import re

import numpy as np
import pytest

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example, resolve_parameters

CASES = [("csl2024", {}), ("csl2024-tracking", {}), ("thesis-neumann", {}),
         ("parabolic-linear-neumann", {}), ("thesis-rd", {}), ("rd-dirichlet", {}),
         ("rd-dirichlet", {"hold_order": 3, "hold_dt": 0.02}),
         # the generated recurrence (parabolic.taylor_code) to N = n_series + hold_order
         ("thesis-rd", {"hold_order": 3, "hold_dt": 0.02}), ("rd-dirichlet-tracking", {})]


EPS = np.finfo(float).eps


def _series_scale(ctrl, t, w, x, dt):
    """Σ_k |ω_k c_k| (both series of (3.15)) per output entry: what rounding scales with."""
    c, _ = ctrl.kappa_taylor_reference(t, w, x)
    k = ctrl.n_series + 1
    s = float(np.abs(ctrl._omega * c[:k]).sum() + np.abs(ctrl._omega_dz * c[:k]).sum())
    if not ctrl.hold_order:
        return np.array([s])
    D_x, D_c = ctrl._hold_data(dt)
    return s + np.abs(D_c) @ np.abs(c)


def _loop(name, overrides, steps, dt):
    ex = get_example(name)
    p = resolve_parameters(ex, overrides)
    plant, ctrl = ex.make_plant(p), ex.make_controller(p, 30)
    hold = ctrl.hold_order > 0
    dt = p["hold_dt"] if hold else dt
    for k in range(steps):
        out = plant.outputs(30)
        t = k * dt
        if hold:
            fast = ctrl.control_hold(t, out["w"], out["x"], dt)
            ref = ctrl.control_hold_reference(t, out["w"], out["x"], dt)
        else:
            fast = ctrl.control(t, out["w"], out["x"])
            ref = ctrl.control_reference(t, out["w"], out["x"])
        yield t, fast, ref, _series_scale(ctrl, t, out["w"], out["x"], dt)
        if hold:
            plant.step(fast[0], dt, fast[1:])
        else:
            plant.step(fast, dt)


@pytest.mark.parametrize("name, overrides", CASES)
def test_compiled_call_equals_reference_path(name, overrides):
    """Same u (and input polynomial) at every sample, to 1e-12 relative to max(1, |u|)
    beyond the rounding of the series sum (module docstring)."""
    worst, n = 0.0, 0
    for t, fast, ref, scale in _loop(name, overrides, steps=400, dt=5e-3):
        assert fast.shape == ref.shape
        bound = 1e-12 * np.maximum(1.0, np.abs(ref)) + 2 * EPS * scale
        worst = max(worst, float(np.max(np.abs(fast - ref) / bound)))
        n += 1
    assert n == 400
    assert worst <= 1.0, f"{name}: difference {worst:.2f} x the bound"


def test_compiled_call_keeps_the_input_checks():
    """Bad samples are named as before (checked only when the compiled call says NaN)."""
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    ctrl = ex.make_controller(p, 30)
    w, x = np.zeros(2), np.zeros(31)
    u = ctrl.control(0.0, w, x)
    assert u.shape == (1,) and np.isfinite(u[0])
    for bad_w, bad_x, what in ((w, np.r_[x[:-1], np.nan], "x contains non-finite"),
                               (np.array([np.inf, 0.0]), x, "w contains non-finite"),
                               (w, np.zeros(30), "M+1=31 samples"),
                               (np.zeros(3), x, "w must have length 2")):
        with pytest.raises(SbcontrolError, match=re.escape(what)):
            ctrl.control(0.0, bad_w, bad_x)
    # lists and integer arrays take the checked path and give the same u
    assert ctrl.control(0.0, [0, 0], [0] * 31)[0] == u[0]
    assert ctrl.control(0.0, w.astype(np.float32), x.astype(int))[0] == u[0]
