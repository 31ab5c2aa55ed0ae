"""Solution-based controller (2.21) with online predictor (2.33) on example automatica2023."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import automatica2023 as ex
from sbcontrol_core.examples import get_example
from sbcontrol_core.loop import run_closed_loop

EXAMPLE = get_example("automatica2023")
# long refinement studies: deselected by default (pyproject addopts), run with -m slow
slow = pytest.mark.slow


def _run(t_end, dt, M, N=100, h=None, dtau=None, **extra):
    params = {"kernel_N": N, "plant_h": h or dt, "dtau": dtau or dt, **extra}
    return run_closed_loop(EXAMPLE, t_end=t_end, dt=dt, M=M, params=params)


def _inv(r):
    return np.abs(np.column_stack([r.diagnostics["inv[1]"], r.diagnostics["inv[2]"]]))


@pytest.fixture(scope="module")
def paper_run():
    """Paper settings: sample time 2e-3 (plant sub-step = sample time), 3 s."""
    return _run(3.0, 2e-3, 400)


def test_reference_norms(paper_run):
    r = paper_run
    for t, ref in ex.REFERENCE_W_NORM.items():
        k = int(round(t / 2e-3))
        assert abs(np.linalg.norm(r.w[k]) - ref) / ref < 0.03, (t, np.linalg.norm(r.w[k]), ref)


def test_invariant_after_delta2(paper_run):
    """x_-(0, t) = kappa(w(t)) for t > Delta_2^- (thesis (2.24), x~(0) = x(0))."""
    r = paper_run
    t, inv = r.time, _inv(r)
    early = (t >= 0.4) & (t <= 1.1)         # initial jumps still inside the domain
    late = t >= 1.3
    assert inv[early].max() < 1e-2
    assert np.median(inv[early]) < 1e-3
    assert inv[late].max() < 3e-4
    assert np.median(inv[late]) < 1e-5
    # and it is violated before Delta_2^- (the invariant is not trivially satisfied)
    assert inv[(t > 0.05) & (t < 0.3)].max() > 0.1


def test_w_follows_target_ode(paper_run):
    """w equals an independent integration of w' = f(w, kappa(w)) once the invariant holds."""
    r = paper_run
    rhs = lambda t, w: ex.f(w, ex.kappa(t, w), np.zeros(0))
    for t0, tol in ((0.4, 1e-4), (1.3, 3e-6)):
        k0 = int(round(t0 / 2e-3))
        sol = solve_ivp(rhs, (t0, 3.0), r.w[k0], t_eval=r.time[k0:], method="DOP853",
                        rtol=1e-12, atol=1e-14)
        err = np.abs(sol.y.T - r.w[k0:]).max()
        assert err < tol, (t0, err)


def test_invariant_refinement(paper_run):
    """Halving sample time, plant step and predictor step shrinks the invariant error."""
    r1 = paper_run
    r2 = _run(2.0, 1e-3, 800)
    w1 = (r1.time >= 1.3) & (r1.time <= 2.0)
    w2 = (r2.time >= 1.3) & (r2.time <= 2.0)
    m1, m2 = np.median(_inv(r1)[w1]), np.median(_inv(r2)[w2])
    assert m1 / m2 > 3.0, (m1, m2)
    e1 = (r1.time >= 0.4) & (r1.time <= 1.1)
    e2 = (r2.time >= 0.4) & (r2.time <= 1.1)
    assert np.median(_inv(r1)[e1]) / np.median(_inv(r2)[e2]) > 1.5


@slow
def test_invariant_refinement_slow():
    meds = []
    for dt, M, N in ((2e-3, 400, 100), (1e-3, 800, 100), (5e-4, 1600, 200)):
        r = _run(2.0, dt, M, N=N)
        meds.append(np.median(_inv(r)[r.time >= 1.3]))
    orders = np.log2(np.array(meds[:-1]) / np.array(meds[1:]))
    assert np.all(orders > 1.6), (meds, orders)


def test_predictor_second_order():
    """Control value for one fixed (smooth) state versus the predictor step: order >= 1.8.

    The state is the paper's initial data (68) (smooth, compatible) and a scaled copy with a
    larger ODE state, so that the nonlinearities and both branches of (2.32) matter."""
    p = ex.make_plant({"plant_h": 2e-3, "sensor_average": 0})      # point samples
    o = p.outputs(400)
    cases = [(o["w"], o["x"]), (3 * o["w"] + 0.1, 1.5 * o["x"])]
    ctrls = {d: ex.make_controller({"kernel_N": 100, "dtau": d}, 400)
             for d in (8e-3, 4e-3, 2e-3, 2.5e-4)}
    for w, x in cases:
        us = {d: c.control(0.0, w, x) for d, c in ctrls.items()}
        e = [np.abs(us[d] - us[2.5e-4]).max() for d in (8e-3, 4e-3, 2e-3)]
        orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        assert np.all(orders > 1.8), (e, orders)
        assert e[-1] < 1e-4
    # the paper's explicit Euler predictor: first order, far less accurate at the same step
    w, x = cases[0]
    ref = ctrls[2.5e-4].control(0.0, w, x)
    eu = [np.abs(ex.make_controller({"kernel_N": 100, "dtau": d, "euler": 1}, 400).control(0.0, w, x)
                 - ref).max() for d in (4e-3, 2e-3)]
    assert 0.8 < np.log2(eu[0] / eu[1]) < 1.3, eu
    assert eu[1] > 100 * np.abs(ctrls[2e-3].control(0.0, w, x) - ref).max()


def test_anti_aliasing():
    """Plant resolved finer than the tau grid (plant 1e-3, dtau 4e-3): point sampling the
    state at the tau nodes destabilises the loop, cell averaging does not."""
    good = _run(1.5, 1e-3, 800, dtau=4e-3, average=1)
    bad = _run(1.5, 1e-3, 800, dtau=4e-3, average=0)
    # same decay as the paper run at t = 1.5 (x_inf about 0.08, |w| about 0.016)
    assert good.x_inf[-1] < 0.1 and np.linalg.norm(good.w[-1]) < 0.03, (good.x_inf[-1], good.w[-1])
    assert np.max(good.x_inf[good.time > 1.0]) < 0.3
    # without averaging an oscillation grows (x_inf far above its initial 0.4)
    assert bad.x_inf[-1] > 2.0 and bad.x_inf[-1] > 20 * good.x_inf[-1], (bad.x_inf[-1], good.x_inf[-1])


def test_sample_aliasing_small_M():
    """FMU split with few samples (M = 30, plant grid ~190 nodes per component): point
    samples alias and the loop diverges; the aperture sensor (sensor_average=1) is fine."""
    from sbcontrol_core.loop import ClosedLoopDiverged
    good = _run(3.0, 2e-3, 30, sensor_average=1)
    # the diverging loop stops at the first sample beyond 100x its initial size (issue
    # 21; it used to run on to t = 3 s, x_inf = 1.8e3)
    with pytest.raises(ClosedLoopDiverged, match="closed loop unstable: x_inf") as info:
        _run(3.0, 2e-3, 30, sensor_average=0)
    bad = info.value.result
    assert abs(np.linalg.norm(good.w[-1]) - 3.3e-4) < 2e-5 and good.x_inf[-1] < 2e-3
    assert np.median(_inv(good)[good.time >= 1.3]) < 2e-5
    assert bad.x_inf[-1] > 100 * bad.x_inf[0] and bad.time[-1] < 3.0, bad.x_inf[-1]


def test_cascaded_variant_slower():
    """Remark 2.3: the paper's cascaded decoupling reaches x_-(0) = kappa(w) only after
    Delta_1 + Delta_2, the thesis' minimum-time variant already after Delta_2."""
    fast = _run(1.0, 2e-3, 400, cascaded=0)
    slow = _run(1.0, 2e-3, 400, cascaded=1)
    t = fast.time
    gap = (t > 0.40) & (t < 0.65)
    after = (t > 0.75) & (t < 1.0)
    assert np.median(_inv(fast)[gap, 1]) < 2e-3
    assert np.median(_inv(slow)[gap, 1]) > 0.05
    assert np.median(_inv(slow)[after]) < 2e-3
    assert np.median(_inv(fast)[after]) < 2e-3


def test_controller_input_checks():
    c = ex.make_controller({"kernel_N": 100}, 40)
    x = np.zeros((4, 41))
    w = np.zeros(3)
    assert np.allclose(c.control(0.0, w, x), 0.0)          # origin is an equilibrium
    with pytest.raises(SbcontrolError, match=r"x must have shape \(n, M\+1\)"):
        c.control(0.0, w, np.zeros((4, 40)))
    with pytest.raises(SbcontrolError, match="w must have length 3"):
        c.control(0.0, np.zeros(2), x)
    with pytest.raises(SbcontrolError, match="w contains non-finite"):
        c.control(0.0, np.array([np.nan, 0, 0]), x)
    with pytest.raises(SbcontrolError, match="t must be finite"):
        c.control(np.inf, w, x)
    with pytest.raises(SbcontrolError, match=r"dtau=0.0 is out of range"):
        ex.make_controller({"kernel_N": 100, "dtau": 0.0}, 40)
    assert c.get_state() == {}
