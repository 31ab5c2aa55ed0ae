"""The predictor evaluates c only where its arguments change.

``predictor._core`` used to call c(w, x_-(0), d) at every fixed-point sweep and for both
limits at every node.  The limits differ only at the branch switches tau = Delta_i^-, and
for c = c(w, d) (the paper's class, ``c_depends_on_xm0=False``) the sweeps and the left
limit share the stage's w.  Reusing the values is exact for a pure c: the prediction must
equal, bit for bit, the core that always calls c (the same core with ``_C_XM0`` True and
``_rows_same`` bound to "never equal")."""
import math

import numpy as np
from numba import njit

from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.hyperbolic import predictor
from sbcontrol_core.hyperbolic.controller import _c_reads_xm0
from sbcontrol_core.hyperbolic.specialise import specialise


@njit
def _never(A, B, k):
    return False


def test_rows_same_tells_signed_zeros_and_nan_apart():
    same = lambda a, b: predictor._rows_same(a[None], b[None], 0)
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
                                 {"_F": f, "_C": c, "_KAP": kappa, "_C_XM0": True,
                                  "_rows_same": _never}))
        fast = reg._predict(*args)
        slow = always(*args)
        assert len(fast) == len(slow) == 3
        for a, b in zip(fast, slow):
            assert a.shape == b.shape and np.array_equal(a, b)
        assert np.isfinite(fast[2]).all() and fast[2].shape[0] == args[3].shape[0]
    # the example's c reads w only: its predictor takes the c(w) path
    assert not _c_reads_xm0(reg.system)


def test_c_that_reads_xm0_keeps_the_general_path():
    """A system that says c is independent of x_-(0) but whose c reads it is probed."""
    class Liar:
        c_depends_on_xm0, n_w, n_d, n_minus = False, 1, 0, 1

        @staticmethod
        def c(w, xm0, d):
            return np.array([w[0] + xm0[0]])
    assert _c_reads_xm0(Liar)
    Liar.c = staticmethod(lambda w, xm0, d: np.array([2.0 * w[0]]))
    assert not _c_reads_xm0(Liar)
    Liar.c_depends_on_xm0 = True
    assert _c_reads_xm0(Liar)


@njit
def _c_view(w, xm0, d):
    return w[1:3]                                  # a view of its argument


@njit
def _c_copy(w, xm0, d):
    return w[1:3].copy()


@njit
def _kappa_view(t, w):
    return w[0:2]


@njit
def _kappa_copy(t, w):
    return w[0:2].copy()


def test_user_functions_returning_views_of_their_arguments():
    """The cores hand f, c, kappa borrowed buffers (specialise.borrow) and write them again
    at the next node: a function returning a view of its argument (w[1:3]) must give the
    numbers of one returning a copy, bit for bit (each result is used before the buffer
    is written again)."""
    from sbcontrol_core.examples import automatica2023 as a
    from sbcontrol_core.hyperbolic.controller import HyperbolicController
    from sbcontrol_core.hyperbolic.plant import HyperbolicPlant
    from sbcontrol_core.hyperbolic.system import HyperbolicSystem
    s, u = a.system(), {}
    for name, c, kappa in (("view", _c_view, _kappa_view), ("copy", _c_copy, _kappa_copy)):
        sys_ = HyperbolicSystem(s.n_minus, s.n_plus, s.lam, s.A, s.Q0, s.Q1, s.f, c, s.n_w,
                                s.n_d, s.G, s.g, False, f"views-{name}")
        ctrl = HyperbolicController(sys_, kappa, 20, kernel=a.make_kernel(), tag=None)
        plant = HyperbolicPlant(sys_, (0.0, 0.1, -0.2), a.x0_profile(0.4), h=2e-3)
        rows = []
        for _ in range(60):
            out = plant.outputs(20)
            rows.append(ctrl.control(plant.t, np.asarray(out["w"]), np.asarray(out["x"])))
            plant.step(rows[-1], 2e-3)
        u[name] = np.array(rows)
    assert np.all(np.isfinite(u["view"])) and np.max(np.abs(u["view"])) > 0.1
    assert np.array_equal(u["view"], u["copy"])
