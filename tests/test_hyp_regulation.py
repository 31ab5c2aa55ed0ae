"""Output regulation (Automatica 2023): signal model (4), regulator equations (20)-(22),
state-feedback regulator (31) (Theorem 12) on the example of Section 6."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import automatica2023 as base
from sbcontrol_core.examples import automatica2023_regulation as ex
from sbcontrol_core.examples import get_example
from sbcontrol_core.hyperbolic.controller import SolutionBasedController
from sbcontrol_core.hyperbolic.regulator import StateFeedbackRegulator
from sbcontrol_core.hyperbolic.signal_model import SignalSource
from sbcontrol_core.loop import run_closed_loop

EXAMPLE = get_example("automatica2023-regulation")


def test_gamma_closed_form_and_invariance():
    """gamma_1 = (5 v1 + v2)/13 by hand from (21); w = gamma(v) is invariant under (64) with
    x_-(0) = q(v) (y = r, G = I, g = 0) along the flow of (65) (independent integration)."""
    gam = ex.gamma()
    assert gam.residual < 1e-12
    rng = np.random.default_rng(5)
    V = rng.normal(size=(20, 3)) * 0.4
    assert np.allclose(gam(V)[:, 0], (5 * V[:, 0] + V[:, 1]) / 13, atol=1e-13, rtol=0)
    S = ex.S_SIGNAL
    v0 = np.array([0.4, 0.0, 0.25])

    def rhs(t, w):
        v = expm(S * t) @ v0
        return ex.f(w, v[:2].copy(), v[2:].copy())
    ts = np.linspace(0.0, 3.0, 31)
    sol = solve_ivp(rhs, (0, 3.0), gam(v0), t_eval=ts, rtol=1e-12, atol=1e-14, method="DOP853")
    ref = np.array([gam(expm(S * t) @ v0) for t in ts])
    assert np.abs(sol.y.T - ref).max() < 1e-9


def test_q_tilde_solves_the_output_equation():
    """StateFeedbackRegulator.q_tilde is q~(v) of (22): 0 = G (q~(v) + k(gamma(v))) +
    g(gamma(v), p(v)) - q(v); here G = I and g = 0, so q~ = q(v) - k(gamma(v))."""
    reg = ex.make_controller({"feedback": "state"}, 20)
    gam, rng = ex.gamma(), np.random.default_rng(7)
    for v in rng.normal(size=(5, 3)) * 0.4:
        w = gam(v[None])[0]
        q = np.asarray(ex.q(v.copy()), float)
        k = np.asarray(base.kappa(0.0, w), float)
        np.testing.assert_allclose(reg.q_tilde(0.0, v), q - k, rtol=0, atol=1e-13)


def test_signal_source_step():
    src = SignalSource(ex.signal_model(), (0.4, 0.0, 0.25), steps=((1.0, (-0.1,)),))
    assert np.allclose(src.v(0.5), [0.4 * np.cos(2.5), -0.4 * np.sin(2.5), 0.25], atol=1e-14)
    assert src.d(0.999)[0] == 0.25 and src.d(1.0)[0] == -0.1
    assert np.allclose(src.r(2.0), [0.4 * np.cos(10.0), -0.4 * np.sin(10.0)], atol=1e-13)
    with pytest.raises(SbcontrolError):
        src.v(-1.0)


@pytest.mark.parametrize("cascaded", [True, False])
def test_reduces_to_controller_for_v_zero(cascaded):
    """v = 0, d = 0: the regulator (31) is bit for bit today's automatica2023 controller."""
    ker = base.make_kernel(100)
    M = 60
    reg = StateFeedbackRegulator(ex.system(), ker, base.kappa, ex.signal_model(), ex.gamma(), M,
                                 dtau=2e-3, cascaded=cascaded, tag="automatica2023_regulation")
    ctl = SolutionBasedController(base.system(), base.kappa, M, kernel=ker, dtau=2e-3,
                                  cascaded=cascaded, tag="automatica2023")
    rng = np.random.default_rng(2)
    for k in range(4):
        w = rng.normal(size=3) * 0.2
        x = rng.normal(size=(4, M + 1)) * 0.2
        np.testing.assert_array_equal(reg.control(0.1 * k, w, x, np.zeros(3)), ctl.control(0.1 * k, w, x))
    # and v != 0 changes the input (the regulator part pi_-(1, v) (19) is not trivially zero)
    assert np.abs(reg.control(0.0, w, x, np.array([0.4, 0.0, 0.25])) - ctl.control(0.0, w, x)).max() > 1e-2


def test_regulator_rejects_bad_input():
    ker = base.make_kernel(100)
    reg = StateFeedbackRegulator(ex.system(), ker, base.kappa, ex.signal_model(), ex.gamma(), 20,
                                 dtau=2e-3, tag="automatica2023_regulation")
    with pytest.raises(SbcontrolError):
        reg.control(0.0, np.zeros(3), np.zeros((4, 21)), np.array([np.nan, 0, 0]))
    with pytest.raises(SbcontrolError):
        reg.control(0.0, np.zeros(3), np.zeros((4, 20)), np.zeros(3))


@pytest.fixture(scope="module")
def state_run():
    return run_closed_loop(EXAMPLE, t_end=4.0, dt=2e-3, M=100, params={"feedback": "state"})


def test_state_feedback_regulation(state_run):
    """y - r -> 0 (Theorem 12) and w -> w_ref = gamma(v) (centre manifold)."""
    r = state_run
    t, e = r.time, r.diagnostics["e_y"]
    assert e[t < 0.3].max() > 0.3                 # not trivially regulated
    assert e[t >= 2.0].max() < 1e-3
    assert e[t >= 3.0].max() < 2e-4
    src = ex.signal_source({"v0": ex.V0})
    ew = np.array([np.linalg.norm(r.w[k] - ex.gamma()(src.v(tk))) for k, tk in enumerate(t)])
    assert ew[t >= 3.0].max() < 1e-4
    assert ew[t < 0.5].max() > 0.1


def test_state_feedback_disturbance_step():
    """A step of d at t = 1.5 disturbs y - r, and the regulator rejects it again (the error
    decays with the closed-loop ODE modes -3, -4 of (64) with k (66))."""
    r = run_closed_loop(EXAMPLE, t_end=4.5, dt=2e-3, M=100,
                        params={"feedback": "state", "d_step_time": 1.5, "d_step_value": -0.3})
    t, e = r.time, r.diagnostics["e_y"]
    assert e[(t > 1.3) & (t < 1.5)].max() < 1e-2
    peak = e[(t >= 1.5) & (t < 2.5)].max()
    assert peak > 0.5
    assert e[t >= 4.2].max() < 1e-3 * peak
    # exponential decay: the error shrinks by > e^(-2) per second late after the step
    a, b = e[(t >= 3.0) & (t < 3.05)].max(), e[(t >= 4.0) & (t < 4.05)].max()
    assert b < np.exp(-2.0) * a


@pytest.mark.slow
@pytest.mark.parametrize("feedback,e_max", [("state", 1e-4), ("output", 1e-4)])
def test_regulation_error_refinement(feedback, e_max):
    """Halving the sample time (plant sub-step, predictor and observer steps with it) from
    4 ms to 2 ms quarters the late tracking error e_y at M = 400 (measured output feedback
    1.73e-4 -> 4.80e-5, order 1.85; docs/sampling.md §4); at M = 100 the M part of the error
    (~2.4e-5) masks it."""
    errs = []
    for dt in (4e-3, 2e-3):
        r = run_closed_loop(EXAMPLE, t_end=8.0, dt=dt, M=400, params={"feedback": feedback})
        errs.append(r.diagnostics["e_y"][r.time >= 6.0].max())
    assert errs[1] < e_max, errs
    assert 1.5 < np.log2(errs[0] / errs[1]) < 2.5, errs


@pytest.mark.slow
def test_output_feedback_converges_under_refinement_without_late_growth():
    """The output-feedback loop with every internal step at the sample time (the default),
    M = 400: the late error shrinks monotonically from 4 ms to 0.5 ms at an order >= 1.5
    overall (measured 1.73e-4, 4.80e-5, 1.47e-5, 6.5e-6: 1.58), and it does not grow (the
    0.5 ms loop used to break at 3.99 s, when its running-sum clock skipped a sample;
    docs/sampling.md).  ~15 min."""
    dts = (4e-3, 2e-3, 1e-3, 5e-4)
    late, early = [], []
    for dt in dts:
        r = run_closed_loop(EXAMPLE, t_end=8.0, dt=dt, M=400)
        e = r.diagnostics["e_y"]
        early.append(e[(r.time >= 4.0) & (r.time < 6.0)].max())
        late.append(e[r.time >= 6.0].max())
    assert late[1] < 1e-4, late
    assert all(b < a for a, b in zip(late, late[1:])), late
    assert np.log(late[0] / late[-1]) / np.log(dts[0] / dts[-1]) >= 1.5, late
    for a, b in zip(early, late):
        assert b < 1.1 * a, (early, late)           # no late growth


@pytest.mark.slow
@pytest.mark.parametrize("feedback", ["output", "state"])
def test_regulation_has_no_late_growth_to_20_s(feedback):
    """dt = 2 ms to t = 20 s (the old clock skipped its sample at 15.97 s): the error of
    [16, 20] s is that of [6, 8) s, once the transient has decayed (output feedback:
    measured 6.99e-5 in both; 4 ms: 1.96e-4 in both)."""
    r = run_closed_loop(EXAMPLE, t_end=20.0, dt=2e-3, M=100, params={"feedback": feedback})
    e = r.diagnostics["e_y"]
    a, b = e[(r.time >= 6.0) & (r.time < 8.0)].max(), e[r.time >= 16.0].max()
    assert a < 1e-4
    assert b < 1.05 * a, (a, b)


def test_nonlinear_flow_and_choices():
    """The RK4 flow of a signal model given by s(v) only matches the closed form of (65);
    enumeration parameters accept their names and reject others."""
    from sbcontrol_core.hyperbolic.signal_model import SignalModel
    from sbcontrol_core.examples import resolve_parameters
    m = SignalModel(ex.s, ex.p, ex.q, n_vr=2, n_vd=1)
    taus = np.linspace(0.0, 0.4, 41)
    v0 = np.array([0.4, 0.0, 0.25])
    ref = np.array([expm(ex.S_SIGNAL * t) @ v0 for t in taus])
    assert np.abs(m.flow(v0, taus) - ref).max() < 1e-11          # RK4, h = 1e-3
    assert np.abs(ex.signal_model().flow(v0, taus) - ref).max() < 1e-13
    assert resolve_parameters(EXAMPLE, {"feedback": "state"})["feedback"] == 1
    assert resolve_parameters(EXAMPLE, {"feedback": 0})["feedback"] == 0
    with pytest.raises(SbcontrolError):
        resolve_parameters(EXAMPLE, {"feedback": "bogus"})
    with pytest.raises(SbcontrolError):
        resolve_parameters(EXAMPLE, {"dtau": "fast"})


def test_estimates_reuse_the_pde_estimate_of_the_last_control_call():
    """estimates()["x_hat"] (the FMU's monitoring output) is the PDE observer's current
    estimate, also when it reuses the samples computed by control_measured."""
    from sbcontrol_core.examples import get_example, resolve_parameters
    ex = get_example("automatica2023-regulation")
    p = resolve_parameters(ex)
    plant, c = ex.make_plant(p), ex.make_controller(p, 40)
    for k in range(60):
        o = plant.outputs(40)
        u = c.control(k * 2e-3, o.w, o.x)
        np.testing.assert_array_equal(c.estimates()["x_hat"], c.pde.outputs(40)["x"])
        plant.step(u, 2e-3)
    state = c.get_state()
    c.set_state(state)
    np.testing.assert_array_equal(c.estimates()["x_hat"], c.pde.outputs(40)["x"])


@pytest.fixture(scope="module")
def counting_regulator():
    """The output-feedback regulator with its numerics replaced by counters: what is
    left is its sample clock."""
    from sbcontrol_core.examples import get_example, resolve_parameters
    ex = get_example("automatica2023-regulation")
    c = ex.make_controller(resolve_parameters(ex), 10)
    calls = {"advance": 0, "sample": []}

    def advance(eta_end):
        calls["advance"] += 1

    def sample(t):
        calls["sample"].append(t)
    c._advance, c._sample = advance, sample
    c.reg = type("Reg", (), {"control": staticmethod(lambda t, w, x, v: np.zeros(2)),
                             "signal": c.reg.signal})()
    c.pde = type("Pde", (), {"outputs": staticmethod(lambda M: {"x": np.zeros((4, M + 1))}),
                             "reset": staticmethod(lambda: None)})()
    return c, calls


@pytest.mark.parametrize("dt", [5e-4, 2e-3, 1e-5])
def test_sample_clock_never_skips_a_sample(counting_regulator, dt):
    """A loop at t_k = k dt samples once per call for 40 000 calls: the grid instants are
    t_0 + m dt, not a running sum (8000 sums of 5e-4 drifted past the tolerance, skipped
    the sample at t = 3.992 s and broke the 0.5 ms loop; docs/sampling.md)."""
    c, calls = counting_regulator
    c.t0, c.m, c.dt = None, 0, dt
    calls["advance"], calls["sample"] = 0, []
    eta, r = np.zeros(2), np.zeros(2)
    K = 40000
    for k in range(K):
        c.control_measured(k * dt, eta, r)
        if k % 997 == 0:
            assert calls["advance"] == k
            assert c.m == k
    assert calls["advance"] == K - 1 and len(calls["sample"]) == K
    assert np.allclose(np.diff(calls["sample"]), dt, rtol=1e-9, atol=0)
    assert abs(c.t - (K - 1) * dt) <= 1e-12 * K * dt


def test_sample_clock_holds_between_instants_and_tolerates_master_rounding(counting_regulator):
    """A master three times faster than the sample time gets the held input between the
    grid instants; a master whose times carry relative rounding of 1e-12 hits every
    instant; a time before the last instant is rejected."""
    c, calls = counting_regulator
    dt = 1e-3
    c.t0, c.m, c.dt = None, 0, dt
    calls["advance"], calls["sample"] = 0, []
    eta, r = np.zeros(2), np.zeros(2)
    for k in range(3000):
        c.control_measured(k * dt / 3 * (1 - 1e-12), eta, r)
        assert c.m == k // 3
    assert len(calls["sample"]) == 1000
    with pytest.raises(SbcontrolError, match="before the last sample"):
        c.control_measured(c.t - 0.5 * dt, eta, r)


def test_output_feedback_tolerates_only_a_tiny_speed_error():
    """docs/sweeps.md: the output-feedback regulator tolerates < 0.4 % error in the plant's
    transport speeds (lambda_factor), its error growing like ~12 |lambda_factor - 1|; the
    state feedback stays bounded at 10 %.  Measured: |e_y| on [7, 8] s 2.4e-2 at 1.002; at
    1.004 |w|, x_inf grow past 10x their start at t = 8 s, at 1.005 the loop reaches its
    bound (x_inf > 100x) at 7.5 s; state feedback at 1.1: |e_y(6)| = 4.7e-2."""
    from sbcontrol.results import assess
    from sbcontrol_core.loop import ClosedLoopDiverged
    example = get_example("automatica2023-regulation")
    r = run_closed_loop(example, t_end=8.0, plant_params={"lambda_factor": 1.002})
    late = np.abs(r.diagnostics["e_y"][r.time >= 7.0])
    assert assess(r) == ("ok", "") and 1e-2 < late.max() < 5e-2, late.max()
    try:                             # stopped at the loop's bound, or grown past the check's
        status = assess(run_closed_loop(example, t_end=8.0,
                                        plant_params={"lambda_factor": 1.005}))[0]
    except ClosedLoopDiverged:
        status = "diverged"
    assert status == "diverged"
    r = run_closed_loop(example, t_end=6.0, params={"feedback": "state"},
                        plant_params={"lambda_factor": 1.1})
    assert assess(r) == ("ok", "") and np.abs(r.diagnostics["e_y"][-1]) < 0.1
