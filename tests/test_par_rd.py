"""Pure reaction-diffusion loops (n_w = 0, thesis 3.1 / A.1.2), Gevrey tracking, and
PDE-ODE tracking with a time-varying kappa(t, w)."""
import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import quad, solve_ivp
from scipy.interpolate import CubicSpline

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.examples import rd_dirichlet as rd
from sbcontrol_core.examples import thesis_rd
from sbcontrol_core.loop import run_closed_loop
from sbcontrol_core.parabolic.controller import SolutionBasedController
from sbcontrol_core.parabolic.plant import ParabolicPlant
from sbcontrol_core.parabolic.reference import GevreyStep
from sbcontrol_core.parabolic.system import ParabolicSystem


# --- n_w = 0 ---------------------------------------------------------------------------
def test_no_ode_system_plant_controller_validate_input():
    system = ParabolicSystem(5.0, None, 0, "neumann")
    plant = ParabolicPlant(system, None, lambda z: np.cos(np.pi * z / 2), N=16)
    out = plant.outputs(10)
    assert out["w"].shape == (0,) and out["y"][0] == pytest.approx(1.0, abs=1e-12)
    ctrl = SolutionBasedController(system, None, M=10, n_fit=4)
    assert np.isfinite(ctrl.control(0.0, out["w"], out["x"])[0])
    with pytest.raises(SbcontrolError, match="non-negative integer"):
        ParabolicSystem(5.0, None, -1)
    with pytest.raises(SbcontrolError, match="required"):
        ParabolicSystem(5.0, None, 1)
    with pytest.raises(SbcontrolError, match="kappa"):
        SolutionBasedController(ParabolicSystem(5.0, lambda w, y: -w + y, 1), None, M=10,
                                n_fit=4)
    with pytest.raises(SbcontrolError, match="n_w = 0"):
        SolutionBasedController(ParabolicSystem(5.0, lambda w, y: -w + y, 1),
                                lambda t, w: -w[0], M=10, n_fit=4, hold_order=2)
    snap = plant.get_state()
    with pytest.raises(SbcontrolError, match="derivatives"):
        plant.step(0.1, 0.01, [np.nan])
    assert plant.get_state()["t"] == snap["t"] and np.array_equal(plant.v, snap["v"])


def test_input_polynomial_step_is_exact():
    """A polynomial input held over dt equals the same input over two half steps."""
    system = ParabolicSystem(20.0, None, 0, "dirichlet")
    a = ParabolicPlant(system, (), lambda z: np.sin(np.pi * z), N=20)
    b = ParabolicPlant(system, (), lambda z: np.sin(np.pi * z), N=20)
    d = np.array([0.3, -1.0, 2.0, 5.0])               # u, u', u'', u'''
    a.step(d[0], 0.02, d[1:])
    s = 0.01                                           # Taylor shift to the half step
    d_mid = np.array([sum(d[m + j] * s ** j / math.factorial(j) for j in range(4 - m))
                      for m in range(4)])
    b.step(d[0], s, d[1:])
    b.step(d_mid[0], s, d_mid[1:])
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=1e-12 * np.abs(a.v).max())
    assert a.u_last == pytest.approx(d_mid[0] + d_mid[1] * s + d_mid[2] * s ** 2 / 2
                                     + d_mid[3] * s ** 3 / 6, abs=1e-14)


# --- Gevrey reference --------------------------------------------------------------------
def test_gevrey_step_taylor_coefficients_match_sympy():
    g = GevreyStep(-1.0, 2.0, T=2.0, sigma=1.25, t0=0.5)
    t = sp.symbols("t")
    tau = (t - sp.Rational(1, 2)) / 2
    h = sp.exp(-(tau * (1 - tau)) ** sp.Rational(-5, 4))
    dh = [h]                                            # h, h', ..., h^(6), derived once
    for _ in range(6):
        dh.append(sp.diff(dh[-1], t))
    for tt in (0.62, 1.1, 1.7, 2.35):
        c = g.taylor(tt, 7)
        # 30 digits at exactly the float tt (sp.Rational(tt) is its binary value): the
        # numbers of evalf(30, subs={t: tt}), ~8x faster
        ref = [3.0 * float(dh[k - 1].subs(t, sp.Rational(tt)).evalf(30)) / (2 * g._norm)
               / math.factorial(k) for k in range(1, 8)]
        np.testing.assert_allclose(c[1:], ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(ref)))
        phi = quad(g._scalar_h, 0.0, (tt - 0.5) / 2, epsabs=0, epsrel=1e-13, limit=200)[0]
        assert c[0] == pytest.approx(-1.0 + 3.0 * phi / g._norm, abs=1e-13)
    # rest to rest: constant outside the transition, all derivatives zero
    np.testing.assert_array_equal(g.taylor(0.4, 5), [-1.0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(g.taylor(2.6, 5), [2.0, 0, 0, 0, 0, 0])
    with pytest.raises(SbcontrolError, match="sigma"):
        GevreyStep(sigma=1.0)


def test_gevrey_step_is_continuous_where_its_coefficients_underflow():
    """Near τ = 0 the Taylor coefficients are cut to zero once h underflows: the
    first retained coefficients are already negligible (smooth join)."""
    g = GevreyStep(0.0, 1.0, T=1.0, sigma=1.1)
    taus = np.linspace(1e-3, 0.05, 400)
    first = next(tt for tt in taus if np.any(g.taylor(tt, 60)[1:] != 0))
    k = np.arange(61)
    w = np.exp([math.lgamma(kk + 1) - math.lgamma(2 * kk + 2) for kk in k])
    assert abs(w @ g.taylor(first, 60)) < 1e-150


@pytest.mark.parametrize("T", [0.5, 1.5])
def test_feedforward_series_33_converges(T):
    """Σ_{k<=N} y_r^(k)/(2k)! (the series (3.3) at z = 1): the truncation error of
    N = 60 (the default n_series) is below 1e-13 of the sum, the terms decay
    super-geometrically (Gevrey order 1 + 1/σ < 2)."""
    g = GevreyStep(0.0, 1.0, T=T, sigma=1.1)
    k = np.arange(161)
    weights = np.exp([math.lgamma(kk + 1) - math.lgamma(2 * kk + 1) for kk in k])
    for tt in np.linspace(0.05, 0.95, 10) * T:
        terms = weights * g.taylor(tt, 160)
        full = terms.sum()
        err = [abs(terms[: n + 1].sum() - full) for n in (10, 20, 40, 60)]
        assert err[3] <= 1e-13 * max(1.0, abs(full))
        assert err[2] <= err[0] or err[0] < 1e-15


# --- exact solution of the peers' problem and the target heat equation ---------------------
def _fine_run(example, dt, params, t_end=5.0):
    ex = get_example(example)
    p = resolve_parameters(ex, params)
    plant, ctrl = ex.make_plant(p), ex.make_controller(p, ex.M)
    z = np.linspace(0.0, 1.0, 201)
    sup, l2 = 0.0, 0.0
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        x, xe = plant.evaluate(z), rd.exact_solution(t, z)
        sup = max(sup, np.max(np.abs(x - xe)) / rd.X0_INF)
        if t <= 1.0:
            l2 = max(l2, np.sqrt(np.mean((x - xe) ** 2) / np.mean(xe ** 2)))
        out = plant.outputs(ex.M)
        if ctrl.hold_order:
            d = ctrl.control_hold(t, out["w"], out["x"], dt)
            plant.step(d[0], dt, d[1:])
        else:
            plant.step(ctrl.control(t, out["w"], out["x"]), dt)
    return sup, l2


def test_rd_dirichlet_matches_exact_solution():
    """x(t) = e^{-π² t} T⁻¹[sin πz]: sup error (z in [0,1], t <= 5) <= 1e-6 of ||x0||
    and L2 error relative to the current state (t <= 1) <= 1e-5 with the cubic input
    polynomial at dt = 10 ms (measured 8e-8 / 4e-7)."""
    sup, l2 = _fine_run("rd-dirichlet", 0.01, {"hold_order": 3})
    assert sup <= 1e-6 and l2 <= 1e-5


def test_zero_order_hold_error_is_first_order_in_dt():
    """The ZOH error is the hold's O(dt), not a modelling error: halving dt halves it."""
    e1, _ = _fine_run("rd-dirichlet", 2e-3, {}, t_end=0.3)
    e2, _ = _fine_run("rd-dirichlet", 1e-3, {}, t_end=0.3)
    assert e1 / e2 == pytest.approx(2.0, rel=0.1)
    assert e2 < 1e-2


def test_rd_dirichlet_diagnostic_column():
    res = run_closed_loop(get_example("rd-dirichlet"), dt=0.01, params={"hold_order": 3})
    assert res.w.shape == (501, 0)
    assert np.max(res.diagnostics["e_exact"]) < 1e-6
    np.testing.assert_allclose(res.diagnostics["y"], np.pi * np.exp(-np.pi ** 2 * res.time)
                               * rd.x0(np.array([0.0, 1e-6]))[1] / (1e-6 * np.pi),
                               rtol=1e-4, atol=1e-9)


@pytest.mark.parametrize("name", ["thesis-rd", "rd-dirichlet-tracking"])
def test_tracking_error_obeys_target_heat_equation(name):
    """(3.8)/(A.12): e_y = y - y_r is the boundary trace of the target heat equation from
    x̃0 = T[x0] (y_r at rest at t = 0): the closed-form modal solution, during and after
    the Gevrey transition of y_r (to 1e-6 with the cubic input polynomial, dt = 10 ms)."""
    res = run_closed_loop(get_example(name), dt=0.01, params={"hold_order": 3})
    t, e = res.time, res.diagnostics["e_y"]
    if name == "thesis-rd":     # x̃(0, t) = Σ b_n e^{-μ_n² t}, φ_n = cos(μ_n z)
        modal = sum(b * np.exp(-mu ** 2 * t) for b, mu in thesis_rd.MODES)
    else:                        # ∂z x̃(0, t) for x̃0 = sin(πz)
        modal = np.pi * np.exp(-np.pi ** 2 * t)
    assert np.max(np.abs(e - modal)) < 1e-6
    y, y_ref = res.diagnostics["y"], res.diagnostics["y_ref"]
    assert y_ref[0] == 0.0 and y_ref[-1] == 1.0 and abs(y[-1] - 1.0) < 1e-5
    assert np.max(np.abs(np.diff(y_ref))) > 0.005          # the reference really moves


def test_tracking_with_zero_order_hold_converges_in_dt():
    errs = []
    for dt in (2e-3, 1e-3):
        res = run_closed_loop(get_example("thesis-rd"), t_end=2.5, dt=dt)
        t = res.time
        modal = sum(b * np.exp(-mu ** 2 * t) for b, mu in thesis_rd.MODES)
        errs.append(np.max(np.abs(res.diagnostics["e_y"] - modal)))
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.15) and errs[1] < 2e-3


# --- PDE-ODE tracking with kappa(t, w) ------------------------------------------------------
@pytest.fixture(scope="module")
def csl_tracking():
    return run_closed_loop(get_example("csl2024-tracking"), t_end=4.0, dt=2.5e-4)


def test_csl_tracking_error_obeys_linear_ode_driven_by_varpi(csl_tracking):
    """κ(t, w) makes e = w1 - w_r obey e'' + 5e' + 6e = ϖ (32) through the transition."""
    res = csl_tracking
    t, v, w = res.time, res.diagnostics["varpi"], res.w
    e = w[:, 0] - res.diagnostics["w_ref[1]"]
    p = resolve_parameters(get_example("csl2024-tracking"))
    from sbcontrol_core.examples.csl2024 import make_reference
    w_r = make_reference(p)
    de0 = (w[0, 0] * np.sin(2 * w[0, 0]) + w[0, 1]) - w_r.derivative(1)(0.0)
    forcing = CubicSpline(t, v)
    sol = solve_ivp(lambda s, q: [q[1], forcing(s) - 5 * q[1] - 6 * q[0]], (0, t[-1]),
                    [e[0], de0], t_eval=t, rtol=1e-11, atol=1e-12, max_step=1e-3)
    assert np.max(np.abs(sol.y[0] - e)) < 1e-6


def test_csl_tracking_varpi_decays_and_w_follows_reference(csl_tracking):
    res = csl_tracking
    t, v, ew = res.time, res.diagnostics["varpi"], res.diagnostics["e_w"]
    m = (t >= 0.5) & (t <= 1.0)                         # before the transition
    rate = -np.polyfit(t[m], np.log(np.abs(v[m])), 1)[0]
    assert rate == pytest.approx(np.pi ** 2, rel=0.03)
    assert ew[-1] < 1e-2 * np.max(ew[(t > 1.5) & (t < 3.0)]) and ew[-1] < 5e-3
    assert res.diagnostics["w_ref[1]"][-1] == 1.0


def test_csl_tracking_varpi_decays_at_target_rate_during_the_transition():
    """With the transition starting at t = 0.3, ϖ = x̌_z(0) still decays like e^{-π² t}
    (the target system does not see the reference) until it meets the O(dt) floor
    of the sampled input."""
    res = run_closed_loop(get_example("csl2024-tracking"), t_end=0.8, dt=2.5e-4,
                          params={"t_ref": 0.3})
    t, v = res.time, res.diagnostics["varpi"]
    m = (t >= 0.4) & (t <= 0.8)
    rate = -np.polyfit(t[m], np.log(np.abs(v[m])), 1)[0]
    assert rate == pytest.approx(np.pi ** 2, rel=0.03)


@pytest.mark.parametrize("bc0", ["neumann", "dirichlet"])
def test_neumann_actuation_tracking_error_obeys_robin_target(bc0):
    """Remark 3.2, (3.15) with γ = 1 and y_r a Gevrey step: x̃ = T[x] - χ_r solves the
    heat equation with x̃_z(1) + γ x̃(1) = 0, so from x̃0 = φ_1 - φ_2/2 (Robin modes
    cos(μz), μ tan μ = γ, or sin(μz), μ cot μ = -γ) the tracking error is
    e_y = Σ b_n φ_n'(0 or 0) e^{-μ_n² t}; the zero-order hold adds O(dt) (halving dt
    halves the deviation)."""
    from scipy.optimize import brentq

    from sbcontrol_core.examples._parabolic import inverse_profile
    if bc0 == "neumann":
        mus = [brentq(lambda m: m * np.tan(m) - 1.0, a, b) for a, b in ((0.1, 1.5), (3.2, 4.6))]
        mode = lambda zz, m: np.cos(m * zz)                                  # noqa: E731
        trace = [1.0, 1.0]                                  # φ_n(0): y = x(0)
    else:
        mus = [brentq(lambda m: m * np.cos(m) + np.sin(m), a, b) for a, b in ((1.6, 3.1),
                                                                             (4.7, 6.2))]
        mode = lambda zz, m: np.sin(m * zz)                                  # noqa: E731
        trace = list(mus)                                   # φ_n'(0): y = x_z(0)
    b = [1.0, -0.5]
    r = 10.0
    x0 = inverse_profile(r, bc0, lambda zz: b[0] * mode(zz, mus[0]) + b[1] * mode(zz, mus[1]))
    system = ParabolicSystem(r, None, 0, bc0, "neumann")
    y_r = GevreyStep(0.0, 1.0, T=1.5, sigma=1.1, t0=0.5)
    devs = []
    for dt in (1e-3, 5e-4):
        plant = ParabolicPlant(system, (), x0, N=24)
        ctrl = SolutionBasedController(system, lambda t, w: y_r(t), M=30, gamma=1.0)
        dev = 0.0
        for k in range(int(round(2.5 / dt)) + 1):
            t = k * dt
            out = plant.outputs(30)
            modal = sum(bn * tr * np.exp(-m ** 2 * t) for bn, tr, m in zip(b, trace, mus))
            dev = max(dev, abs(out["y"][0] - y_r(t) - modal))
            plant.step(ctrl.control(t, out["w"], out["x"]), dt)
        devs.append(dev)
    assert devs[0] / devs[1] == pytest.approx(2.0, rel=0.15)
    assert devs[1] < 5e-3


def _loop_matrix(dt, p, M=30, N=24):
    """The sampled closed loop of rd-dirichlet as a linear map of (v, u_last) per period."""
    ex = get_example("rd-dirichlet")
    par = resolve_parameters(ex, {"N_plant": N, "hold_order": p})
    plant, ctrl = ex.make_plant(par), ex.make_controller(par, M)
    n = plant.v.size + 1
    cols = []
    for i in range(n):
        e = np.eye(n)[i]
        plant.v, plant.u_last = e[:-1].copy(), e[-1]
        out = plant.outputs(M)
        if p:
            d = ctrl.control_hold(0.0, out["w"], out["x"], dt)
            plant.step(d[0], dt, d[1:])
        else:
            plant.step(ctrl.control(0.0, out["w"], out["x"]), dt)
        cols.append(np.append(plant.v, plant.u_last))
    return np.array(cols).T


@pytest.mark.parametrize("dt", [0.01, 0.02])
def test_sampled_loop_with_input_polynomial_has_the_continuous_spectral_radius(dt):
    """With the cubic input polynomial the sampled loop's slowest eigenvalue is that of
    the continuous target system, e^{-π² dt} (to 1e-7); the zero-order hold's is not."""
    rho = max(abs(np.linalg.eigvals(_loop_matrix(dt, 3))))
    assert rho == pytest.approx(np.exp(-np.pi ** 2 * dt), rel=1e-7)
    rho0 = max(abs(np.linalg.eigvals(_loop_matrix(dt, 0))))
    assert abs(rho0 - np.exp(-np.pi ** 2 * dt)) > 1e-3


def test_user_given_reference_is_tracked_exactly():
    """y_r(t) = a sin(ωt) written by the user inside κ(t, w) (traced with t' = 1): its
    heat-flat parameterisation is χ_r(z, t) = a Im[e^{iωt} cosh(√(iω) z)], so from
    x0 = T⁻¹[cos(πz/2) + χ_r(., 0)] the error is exactly e_y = e^{-π² t/4}."""
    from sbcontrol_core.examples._parabolic import inverse_profile
    from sbcontrol_core.loop import CoreIO
    a, om, r = 0.3, 2.0, 10.0
    chi0 = lambda zz: a * np.imag(np.cosh(np.sqrt(1j * om) * zz))          # noqa: E731
    x0 = inverse_profile(r, "neumann", lambda zz: np.cos(np.pi * zz / 2) + chi0(zz))
    system = ParabolicSystem(r, None, 0, "neumann")
    plant = ParabolicPlant(system, (), x0, N=24)
    ctrl = SolutionBasedController(system, lambda t, w: a * np.sin(om * t), M=30, hold_order=3)
    dt, ts, es = 0.01, [], []
    io = CoreIO(plant, ctrl, 30, dt)
    for k in range(301):
        out = io.outputs()
        ts.append(k * dt)
        es.append(out.y[0] - a * np.sin(om * k * dt))
        io.step(k * dt, io.control(k * dt, out), dt)
    np.testing.assert_allclose(es, np.exp(-np.pi ** 2 * np.array(ts) / 4), rtol=0, atol=1e-6)
