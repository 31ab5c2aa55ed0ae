"""The predictor evaluates c once per tau node where the left and right limits agree.

``predictor._core`` used to call c(w, x_-(0), d) for both limits at every node; they
differ only at the branch switches tau = Delta_i^-.  Reusing the left value elsewhere is
exact for a pure c: the prediction must equal, bit for bit, the core that always calls c
(the same core with ``_same_bits`` bound to "never equal")."""
import math

import numpy as np
from numba import njit

from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.hyperbolic import predictor
from sbcontrol_core.hyperbolic.specialise import specialise


@njit
def _never(a, b):
    return False


def test_same_bits_tells_signed_zeros_and_nan_apart():
    same = predictor._same_bits
    assert same(np.array([1.0, 0.0]), np.array([1.0, 0.0]))
    assert not same(np.array([1.0, 0.0]), np.array([1.0, -0.0]))
    assert not same(np.array([math.nan]), np.array([math.nan]))
    assert not same(np.array([1.0, 2.0]), np.array([1.0, 2.0 + 1e-15]))


def _regulator_call(feedback):
    ex = get_example("automatica2023-regulation")
    p = resolve_parameters(ex, {"feedback": feedback})
    ctl, plant = ex.make_controller(p, 60), ex.make_plant(p)
    dt = 2e-3
    reg = getattr(ctl, "reg", ctl)
    calls = []
    inner = reg._predict
    for k in range(260):                     # past the start-up, predictor active
        out = plant.outputs(60)
        if k == 259:
            reg._predict = lambda *a: (calls.append(a), inner(*a))[1]
        u = ctl.control(k * dt, out["w"], out["x"])
        plant.step(u, dt)
    reg._predict = inner
    return reg, calls[-1]


def test_prediction_equals_the_core_that_always_calls_c():
    for feedback in ("state", "output"):
        reg, args = _regulator_call(feedback)
        f, c, kappa = reg.system.f, reg.system.c, reg.kappa
        always = njit(specialise(predictor._core, "predict_always_c", None,
                                 {"_F": f, "_C": c, "_KAP": kappa, "_same_bits": _never}))
        fast = reg._predict(*args)
        slow = always(*args)
        assert len(fast) == len(slow) == 3
        for a, b in zip(fast, slow):
            assert a.shape == b.shape and np.array_equal(a, b)
        # the regulator's grid has branch switches: there the two limits differ
        XL = fast[2]
        assert np.isfinite(XL).all() and XL.shape[0] == args[3].shape[0]
