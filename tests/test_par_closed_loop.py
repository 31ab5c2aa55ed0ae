"""Solution-based parabolic controller: linear-case equivalence and closed-loop invariants."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.examples import parabolic_linear as lin_ex
from sbcontrol_core.loop import run_closed_loop
from sbcontrol_core.parabolic.controller import SolutionBasedController
from sbcontrol_core.parabolic.kernel import Kernel, volterra_integral
from sbcontrol_core.parabolic.linear import LinearBacksteppingController, LinearTransformation
from sbcontrol_core.parabolic.plant import ParabolicPlant, chebyshev_grid
from sbcontrol_core.parabolic.system import ParabolicSystem


@pytest.fixture(scope="module")
def csl_run():
    """csl2024 closed loop at a fine sample time (ZOH error negligible)."""
    return run_closed_loop(get_example("csl2024"), t_end=1.2, dt=2.5e-4)


def _linear_pair(name, actuation="dirichlet"):
    ex = get_example(name)
    p = resolve_parameters(ex)
    base = ex.make_system(p)
    system = ParabolicSystem(base.r, base.f, base.n_w, base.boundary0, actuation)
    k = lin_ex.place_gains(p["k1"], p["k0"])
    sb = SolutionBasedController(system, ex.make_kappa(p), M=30)
    explicit = LinearBacksteppingController(system, lin_ex.F, lin_ex.b, k, M=30)
    plant = ParabolicPlant(system, p["w0"], ex.x0, N=40)
    return sb, explicit, plant


@pytest.mark.parametrize("name", ["parabolic-linear", "parabolic-linear-neumann"])
@pytest.mark.parametrize("actuation", ["dirichlet", "neumann"])
def test_linear_case_equals_explicit_backstepping(name, actuation):
    """Thesis (3.24)-(3.26) / CSL (25)-(26): same u over a closed-loop run (rel. 1e-6)."""
    sb, explicit, plant = _linear_pair(name, actuation)
    dt, diffs, us = 1e-3, [], []
    for k in range(1500):
        out = plant.outputs(30)
        u = sb.control(k * dt, out["w"], out["x"])
        u_bs = explicit.control(k * dt, out["w"], out["x"])
        us.append(u_bs[0])
        if k * dt >= 0.1:      # after the sin³(2πz) content beyond the fit order has decayed
            diffs.append(abs(u[0] - u_bs[0]))
        plant.step(u, dt)
    assert max(diffs) <= 1e-6 * max(np.abs(us))
    assert np.linalg.norm(plant.w) < np.linalg.norm(plant._initial[0])


@pytest.mark.parametrize("bc", ["dirichlet", "neumann"])
def test_linear_inverse_transformation_inverts_forward(bc):
    """(3.28)-(3.30): x̄ -> x̌ -> x̄ is the identity."""
    system = ParabolicSystem(20.0, lin_ex.f, 2, bc)
    tr = LinearTransformation(system, lin_ex.F, lin_ex.b, lin_ex.place_gains(5.0, 6.0))
    w = np.array([0.7, -0.4])

    def xbar(z):
        return np.sin(3 * z) * (z if bc == "dirichlet" else 1.0) + np.cos(z) - 1

    def xcheck(z):
        return tr.forward(w, xbar, np.ravel(z)).reshape(np.shape(z))

    z = np.linspace(0.0, 1.0, 9)
    np.testing.assert_allclose(tr.inverse(w, xcheck, z), xbar(z), atol=1e-11)


def test_csl2024_closed_loop_converges():
    res = run_closed_loop(get_example("csl2024"), t_end=5.0, dt=1e-3)
    assert np.linalg.norm(res.w[-1]) < 1e-3 < np.linalg.norm(res.w[0])
    assert res.x_inf[-1] < 2e-3
    varpi = res.diagnostics["varpi"]
    assert np.max(np.abs(varpi[res.time > 1.0])) < 2e-3        # ϖ ≈ 0 for t > 1 (CSL Fig. 2)
    assert np.all(np.isfinite(res.u)) and np.max(np.abs(res.u)) < 10


def test_varpi_decays_at_target_rate_dirichlet(csl_run):
    """Target system (22): ϖ = x̌_z(0) decays like exp(-π² t)."""
    t, v = csl_run.time, csl_run.diagnostics["varpi"]
    m = (t >= 0.5) & (t <= 1.0)
    rate = -np.polyfit(t[m], np.log(np.abs(v[m])), 1)[0]
    assert rate == pytest.approx(np.pi ** 2, rel=0.03)


def test_varpi_decays_at_target_rate_neumann():
    """Target system (3.38): ϖ = x̌(0) decays like exp(-π²/4 t)."""
    res = run_closed_loop(get_example("thesis-neumann"), t_end=2.5, dt=5e-4)
    t, v = res.time, res.diagnostics["varpi"]
    m = (t >= 1.0) & (t <= 2.5)
    rate = -np.polyfit(t[m], np.log(np.abs(v[m])), 1)[0]
    assert rate == pytest.approx(np.pi ** 2 / 4, rel=0.01)
    assert np.linalg.norm(res.w[-1]) < 0.2 * np.linalg.norm(res.w[0])


def test_ode_obeys_linearised_dynamics_driven_by_varpi(csl_run):
    """κ (31) makes (22a) equivalent to w1'' + 5 w1' + 6 w1 = ϖ (32)."""
    t, v, w = csl_run.time, csl_run.diagnostics["varpi"], csl_run.w
    forcing = CubicSpline(t, v)
    w10, w20 = w[0]
    sol = solve_ivp(lambda s, q: [q[1], forcing(s) - 5 * q[1] - 6 * q[0]], (0, t[-1]),
                    [w10, w10 * np.sin(2 * w10) + w20], t_eval=t, rtol=1e-11, atol=1e-12,
                    max_step=1e-3)
    assert np.max(np.abs(sol.y[0] - w[:, 0])) < 1e-6


def test_preliminary_transformation_yields_heat_equation():
    """Target property of (6): x̄ = x - ∫k x of the simulated plant solves x̄_t = x̄_zz."""
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    plant = ex.make_plant(p)
    plant.step(-1.0, 0.05)
    kernel = Kernel(p["r"], "dirichlet")
    z, D = chebyshev_grid(40)

    def xbar():
        return plant.evaluate(z) - volterra_integral(kernel, plant.evaluate, z, order=64)

    # one-sided 2nd-order time difference from exact ZOH steps with the same input
    delta = 1e-4
    snap = plant.get_state()
    x0 = xbar()
    plant.step(-1.0, delta)
    x1 = xbar()
    plant.set_state(snap)
    plant.step(-1.0, 2 * delta)
    x2 = xbar()
    dxdt = (-3 * x0 + 4 * x1 - x2) / (2 * delta)
    dzz = D @ D @ x0
    interior = slice(2, -2)
    assert np.max(np.abs(dxdt[interior] - dzz[interior])) < 1e-4 * np.max(np.abs(dzz))


def test_controller_rejects_bad_input():
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    ctrl = ex.make_controller(p, 30)
    x = np.zeros(31)
    with pytest.raises(SbcontrolError, match="non-finite"):
        ctrl.control(0.0, [1.0, np.nan], x)
    bad = x.copy()
    bad[3] = np.inf
    with pytest.raises(SbcontrolError, match="non-finite"):
        ctrl.control(0.0, [1.0, 0.0], bad)
    with pytest.raises(SbcontrolError, match="M\\+1=31"):
        ctrl.control(0.0, [1.0, 0.0], np.zeros(30))
    with pytest.raises(SbcontrolError, match="length 2"):
        ctrl.control(0.0, [1.0], x)
    system = ex.make_system(p)
    with pytest.raises(SbcontrolError, match="one value|scalar"):
        SolutionBasedController(system, lambda t, w: w, M=30)
    with pytest.raises(SbcontrolError, match="n_fit"):
        SolutionBasedController(system, ex.make_kappa(p), M=10, n_fit=12)


@pytest.mark.parametrize("bc0,root", [
    ("dirichlet", lambda m: m * np.cos(m) + np.sin(m)),    # sin(μz): μ cos μ + γ sin μ = 0
    ("neumann", lambda m: m * np.tan(m) - 1.0),             # cos(μz): μ tan μ = γ
])
def test_neumann_actuation_varpi_decays_at_robin_target_rate(bc0, root):
    """Neumann actuation (Remark 3.2, (3.15)), γ = 1: target x̌_z(1) + γ x̌(1) = 0,
    so ϖ decays at μ², μ the first root of the Robin eigenvalue equation."""
    from scipy.optimize import brentq
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    system = ParabolicSystem(20.0, ex.make_system(p).f, 2, bc0, "neumann")
    kappa = ex.make_kappa(p)
    ctrl = SolutionBasedController(system, kappa, M=30, gamma=1.0)
    plant = ParabolicPlant(system, p["w0"], ex.x0, N=40)
    dt, ts, vs = 5e-4, [], []
    for k in range(int(1.5 / dt) + 1):
        out = plant.outputs(30)
        ts.append(k * dt)
        vs.append(out["y"][0] - kappa(k * dt, out["w"]))
        plant.step(ctrl.control(k * dt, out["w"], out["x"]), dt)
    ts, vs = np.array(ts), np.array(vs)
    m = ts >= 0.5
    rate = -np.polyfit(ts[m], np.log(np.abs(vs[m])), 1)[0]
    mu = brentq(root, 0.1, 1.5) if bc0 == "neumann" else brentq(root, 1.6, 3.1)
    assert rate == pytest.approx(mu ** 2, rel=0.01)


def test_neumann_actuation_exposes_the_robin_gain_of_the_target_system():
    """gamma of (3.15) is a parameter of a Neumann-actuated example (validated > 0) and
    reaches the controller; Dirichlet-actuated examples have no such parameter."""
    from sbcontrol_core.base import SbcontrolError
    from sbcontrol_core.examples import get_example, resolve_parameters
    from sbcontrol_core.examples import parabolic_linear as lin
    from sbcontrol_core.examples._parabolic import parabolic_example
    ex = parabolic_example("neumann-actuated", "test", lin.f, lin.make_kappa,
                           boundary0="dirichlet", actuation="neumann", w0=(1.0, -1.0))
    assert ex.make_controller(resolve_parameters(ex, {"gamma": 2.5}), 20).gamma == 2.5
    with pytest.raises(SbcontrolError, match="gamma"):
        resolve_parameters(ex, {"gamma": 0.0})
    assert "gamma" not in {p.name for p in get_example("parabolic-linear").parameters}
