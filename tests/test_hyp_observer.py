"""Observer from eta = x_+(1) (Automatica 2023, Section 4, reconstructed in
docs/automatica2023_observer.md) and the output-feedback regulator (59) on the example."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import automatica2023_regulation as ex
from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.hyperbolic.observer import LinearReferenceObserver, PDEObserver
from sbcontrol_core.loop import run_closed_loop

EXAMPLE = get_example("automatica2023-regulation")
DT = 2e-3


def test_ode_observer_error_dynamics():
    """(67) with exact inputs x_-(0) and c_o(w_o): the error obeys e' = (A_o + L0 C) e with the
    eigenvalues -7/2, -4, -9/2, -19 (independent integration of plant ODE and observer)."""
    assert np.allclose(np.sort(np.linalg.eigvals(ex.A_O + ex.L0 @ ex.C_O).real),
                       sorted(ex.OBSERVER_POLES), atol=1e-8)

    def xm(t):
        return np.array([0.3 * np.sin(3 * t), 0.2 * np.cos(2 * t)])

    def rhs(t, y):
        wo, wh = y[:4], y[4:]
        return np.concatenate([ex.f_o(wo, xm(t)), ex.fbar_o(wh, xm(t), ex.c_o(wo))])
    y0 = np.array([0.25, 0.1, -0.1, 0.2, 0, 0, 0, 0])
    ts = np.linspace(0, 8, 161)
    sol = solve_ivp(rhs, (0, 8), y0, t_eval=ts, rtol=1e-11, atol=1e-13, method="DOP853")
    e = sol.y[:4] - sol.y[4:]
    ref = np.array([expm((ex.A_O + ex.L0 @ ex.C_O) * t) @ (y0[:4] - y0[4:]) for t in ts]).T
    assert np.abs(e - ref).max() < 1e-9
    # fitted decay rate: the slowest mode -7/2 once the close modes -4, -9/2 have decayed
    late = ts >= 4.0
    slope = np.polyfit(ts[late], np.log(np.linalg.norm(e[:, late], axis=0)), 1)[0]
    assert abs(slope + 3.5) < 0.05, slope


@pytest.mark.parametrize("hold,order", [("zoh", 1.0), ("foh", 2.0)])
def test_reference_observer_order(hold, order):
    """(5) with eigenvalues -20, -20 tracks v_r of the harmonic model (65); the sampled
    reference costs O(dt) (held) or O(dt^2) (first-order hold)."""
    S = ex.S_SIGNAL[:2, :2]
    errs = []
    for dt in (2e-3, 1e-3):
        obs = LinearReferenceObserver(S, np.eye(2), ex.REFERENCE_POLES, hold=hold)
        v0 = np.array([0.4, 0.0])
        e = []
        for k in range(int(round(2.0 / dt)) + 1):
            t = k * dt
            vr = expm(S * t) @ v0
            if t >= 1.0:
                e.append(np.linalg.norm(obs.v - vr))
            obs.step(vr, dt)
        errs.append(max(e))
    rate = np.log2(errs[0] / errs[1])
    assert abs(rate - order) < 0.2, (errs, rate)
    assert errs[0] < (3e-3 if hold == "zoh" else 3e-5)


def _pde_observer_error(dt, both_ends=False):
    """Error of the PDE observer (32) fed with the exact c_o(w_o(t)): min over t < 0.6 and
    max over [1.2, 2] of the RMS over the characteristic-grid nodes (the jumps of the
    incompatible initial data leave sample-short pulses in the sup norm).  ``both_ends``:
    each update also gets eta and c_o at its end (as :class:`OutputFeedbackRegulator` does);
    otherwise they are held over the sample, as in the paper."""
    params = resolve_parameters(EXAMPLE, {"feedback": "state", "plant_h": dt, "dtau": dt})
    plant = EXAMPLE.make_plant(params)
    ctl = EXAMPLE.make_controller(params, 60)
    src = ex.signal_source(params)
    obs = PDEObserver(ex.system(), ex.make_observer_kernel(50), h=dt)
    early, late = [], []
    for k in range(int(round(2.0 / dt)) + 1):
        t = k * dt
        out = plant.outputs(60)
        u = ctl.control(t, out["w"], out["x"])
        err = np.sqrt(np.mean((plant.X - obs.X) ** 2))      # same characteristic grids
        (early if t < 0.6 else late if t >= 1.2 else []).append(err)
        c = ex.c(plant.w, None, src.d(t))
        plant.step(u, dt)
        if both_ends:
            obs.update(out["eta"], u, c, dt, eta_end=plant.outputs(60)["eta"],
                       c_end=ex.c(plant.w, None, src.d(t + dt)))
        else:
            obs.update(out["eta"], u, c, dt)
    return min(early), max(late)


def test_pde_observer_finite_time():
    """With the exact ODE output the PDE observer error drops from ~0.1 to the (first order)
    discretisation error of the sampled eta and c_o held over the sample (finite-time
    convergence of (37))."""
    e0, e1 = _pde_observer_error(2e-3)
    f0, f1 = _pde_observer_error(1e-3)
    assert e0 > 0.05 and f0 > 0.05
    assert e1 < 0.03 * e0
    assert 1.6 < e1 / f1 < 2.6, (e1, f1)


def test_pde_observer_has_no_first_order_term_with_both_ends():
    """Given eta and c_o at both ends of each update (eta linear, injection (32a) at the
    state, Heun), the dt part of the PDE observer's error is gone: at 4 ms and at 2 ms the
    late error is the observer kernel's floor (measured 5.1e-6, 3.5e-6 at N = 50; 1.6e-6
    at N = 100), against 3.8e-3, 2.1e-3 with the inputs held."""
    e0, e1 = _pde_observer_error(4e-3, both_ends=True)
    f0, f1 = _pde_observer_error(2e-3, both_ends=True)
    assert e0 > 0.05 and f0 > 0.05
    assert max(e1, f1) < 1e-5, (e1, f1)
    assert f1 < e1 < 2.0 * f1, (e1, f1)            # no term that halves with dt is left


def test_observer_kernel_structure():
    okr = ex.make_observer_kernel(50)
    nm = 2
    assert np.all(okr.Ab0[:, 0, nm:] == 0.0) and np.all(okr.Ab0[:, 1, nm + 1:] == 0.0)
    assert np.abs(okr.Ab0[:, 1, nm]).max() > 1e-2        # the free strictly-lower entry
    # (38b) on the diagonal: Kb_ij(z, z) = a_ij / (lambda_j - lambda_i)
    z = np.arange(okr.N + 1) / okr.N
    lam, A = ex.system().speeds(z), ex.system().coupling(z)
    for i, j in ((0, 1), (0, 3), (2, 1), (3, 2)):
        kd = okr.K[i, j, np.arange(okr.N + 1), np.arange(okr.N + 1)]
        assert np.abs(kd - A[i, j] / (lam[j] - lam[i])).max() < 1e-8


def _weak_target_residual(okr):
    """max_z | int_0^z (L T eb - T Lambda eb') ds | for a smooth eb with eb_-(1) = 0, where
    T eb = eb - int_z^1 Kb eb (36) and L e = Lambda e_z + A e - P e_+(1) is the error operator
    of (33): (38) and (35) are exactly the condition L T = T Lambda d_z, i.e. that (36) maps
    the target (37a) into (33).  Integrated once (by parts for Lambda e_z) so that the jump
    lines of Kb do not enter through a difference quotient."""
    from scipy.integrate import cumulative_trapezoid
    s = ex.system()
    N, nm = okr.N, s.n_minus
    z = np.arange(N + 1) / N
    eb = np.array([(1 - z) * np.sin(1 + z), (1 - z) * np.cos(2 * z), np.cos(2 * z + 1),
                   np.sin(3 * z) + 0.5])
    deb = np.array([-np.sin(1 + z) + (1 - z) * np.cos(1 + z),
                    -np.cos(2 * z) - 2 * (1 - z) * np.sin(2 * z), -2 * np.sin(2 * z + 1),
                    3 * np.cos(3 * z)])
    lam, A = s.speeds(z), s.coupling(z)
    dlam = np.array([[0.5], [0.25], [-0.25], [-0.5]]) * np.ones_like(z)     # Lambda'(z)

    def T(f):
        out = f.copy()
        for p in range(N):
            g = np.einsum("ijq,jq->iq", okr.K[:, :, p, p:], f[:, p:])
            out[:, p] -= np.trapezoid(g, z[p:], axis=1)
        return out
    e = T(eb)
    P = np.transpose(okr.P, (1, 2, 0))
    integrand = (-dlam * e + np.einsum("ijp,jp->ip", A, e)
                 - np.einsum("ilp,l->ip", P, e[nm:, -1]) - T(lam * deb))
    R = lam * e - (lam * e)[:, :1] + cumulative_trapezoid(integrand, z, axis=1, initial=0)
    return np.abs(R).max()


def test_observer_kernel_target_identity():
    """The observer kernel makes (36) map the target system (37a) into the error system (33):
    weak residual ~0.02 at N = 50, shrinking at first order (jump lines not tracked)."""
    r25 = _weak_target_residual(ex.make_observer_kernel(25))
    r50 = _weak_target_residual(ex.make_observer_kernel(50))
    assert r50 < 0.03
    assert 1.6 < r25 / r50 < 2.6, (r25, r50)


@pytest.fixture(scope="module")
def output_run():
    """Output-feedback regulator (59) on the paper data, 5 s, with the estimates logged."""
    params = resolve_parameters(EXAMPLE, {"feedback": "output"})
    plant = EXAMPLE.make_plant(params)
    ctl = EXAMPLE.make_controller(params, 100)
    src = ex.signal_source(params)
    D1 = float(ex.system().Delta_plus[0])
    rows = []
    hist = {}
    for k in range(int(round(5.0 / DT)) + 1):
        t = k * DT
        out = plant.outputs(100)
        u = ctl.control(t, out["w"], out["x"])
        est = ctl.estimates()
        wo = np.concatenate([src.v(t)[2:], plant.w])
        hist[k] = wo
        kr = k - int(round(D1 / DT))
        # retarded error w_o(t - Delta_1^+) - omega_hat(t) (linear interpolation in time)
        lag = D1 / DT - int(D1 / DT)
        e_om = np.full(4, np.nan)
        if kr - 1 >= 0:
            k0 = k - int(D1 / DT)
            w_ret = (1 - lag) * hist[k0] + lag * hist[k0 - 1]
            e_om = w_ret - ctl.ode.omega
        rows.append((t, np.abs(out["y"] - src.r(t)).max(), np.linalg.norm(wo - est["w_o_hat"]),
                     np.abs(out["x"] - est["x_hat"]).max(), *e_om))
        plant.step(u, DT)
    return np.array(rows), ctl


def test_output_feedback_regulation(output_run):
    """y - r -> 0 (Theorem 16) with eta and r only."""
    R, _ = output_run
    t, ey = R[:, 0], R[:, 1]
    assert ey[t < 1.5].max() > 0.3
    assert ey[t >= 4.5].max() < 2e-4               # measured 7.0e-5 (the paper's Euler: 6e-3)


def test_observer_errors(output_run):
    """e_wo large before Delta_2^- + Delta_1^+ ~ 0.76 (delta_1, delta_2 != 0), after that the
    retarded error omega_o - omega_hat_o follows the assigned linear error dynamics
    e' = (A_o + L0 C) e (eigenvalues -7/2, -4, -9/2, -19, (67)) to 2 % of its size, down to
    the discretisation floor (1.3e-5 at dt = 2e-3; 3e-3 with the paper's Euler); eps = x - xh
    -> 0."""
    R, _ = output_run
    t, ewo, exx, E = R[:, 0], R[:, 2], R[:, 3], R[:, 4:]
    assert ewo[t < 0.76].min() > 0.2
    assert ewo[t >= 2.5].max() < 5e-3
    assert ewo[t >= 4.5].max() < 4e-5
    assert exx[t < 0.4].min() > 0.3 and exx[t >= 2.5].max() < 1e-2
    F = ex.A_O + ex.L0 @ ex.C_O

    def mismatch(t0, span):
        k0, k1 = int(round(t0 / DT)), int(round((t0 + span) / DT))
        return np.linalg.norm(E[k1] - expm(F * span) @ E[k0]), np.linalg.norm(E[k0])
    for span in (0.1, 0.2, 0.4, 0.6):
        mis, size = mismatch(0.78, span)
        assert size > 0.5 and mis < 0.02 * size, (span, mis, size)
    # before 0.76 the retarded observer's inputs are still wrong: no such agreement
    assert mismatch(0.45, 0.3)[0] > 0.1


def test_state_roundtrip(output_run):
    """get_state/set_state cover every buffer: a restored controller repeats its inputs."""
    _, ctl = output_run
    t0 = 5.0
    snap = ctl.get_state()
    x = np.zeros((4, 101))
    x[2:, -1] = [0.01, -0.02]
    u1 = [ctl.control(t0 + DT * (m + 1), None, x) for m in range(5)]
    ctl.set_state(snap)
    u2 = [ctl.control(t0 + DT * (m + 1), None, x) for m in range(5)]
    np.testing.assert_array_equal(np.array(u1), np.array(u2))
    with pytest.raises(SbcontrolError):
        ctl.control(t0, None, x)                     # before the last sample instant


def test_any_calling_step():
    """Called every dt/2, the controller holds u between its samples and equals the one called
    every dt at the sample instants; a step of 1.5 dt is accepted too."""
    params = resolve_parameters(EXAMPLE, {"feedback": "output"})

    def meas(t):
        return np.array([0.1 * np.sin(3 * t), -0.05 * np.cos(2 * t)])
    x = np.zeros((4, 31))
    a = EXAMPLE.make_controller(params, 30)
    b = EXAMPLE.make_controller(params, 30)
    ua, ub = [], []
    for k in range(500):
        t = k * DT / 2
        x[2:, -1] = meas(t)
        if k % 2 == 0:
            ua.append(a.control(t, None, x))
        ub.append(b.control(t, None, x))
    np.testing.assert_array_equal(np.array(ua), np.array(ub)[::2])
    np.testing.assert_array_equal(np.array(ub)[1::2], np.array(ub)[::2])
    c = EXAMPLE.make_controller(params, 30)
    for k in range(200):
        x[2:, -1] = meas(1.5 * k * DT)
        assert np.all(np.isfinite(c.control(1.5 * k * DT, None, x)))


def test_output_feedback_disturbance_step():
    """A step of d at t = 3 is rejected again by the output-feedback regulator."""
    r = run_closed_loop(EXAMPLE, t_end=7.0, dt=DT, M=100,
                        params={"feedback": "output", "d_step_time": 3.0, "d_step_value": -0.2})
    t, e = r.time, r.diagnostics["e_y"]
    assert list(r.columns())[:14] == ["time", "u[1]", "u[2]", "w[1]", "w[2]", "w[3]", "x_inf",
                                      "y[1]", "y[2]", "r[1]", "r[2]", "e_y", "e_wo", "e_x"]
    assert e[(t > 2.6) & (t < 3.0)].max() < 2e-2
    assert e[(t >= 3.0) & (t < 4.0)].max() > 0.1
    assert e[t >= 6.0].max() < 1e-2
    ewo = r.diagnostics["e_wo"]
    assert ewo[(t > 3.0) & (t < 3.5)].max() > 0.05          # v_d estimate re-converges
    assert ewo[t >= 6.0].max() < 5e-3


@pytest.mark.parametrize("dt", [2e-3, 5e-4])
def test_retarded_quadrature_resolves_the_sample_grid(dt):
    """The zeta integrals of C_1 (50) and C_2 (53) over e_eta(s - phi_j^+(zeta)) are taken at
    the resolution of the e_eta samples (issue 15, item 2): for an e_eta history that
    oscillates at 1/8 of the sample rate they equal a dense quadrature of the same model
    (kernel linear between its N + 1 nodes, e_eta linear between samples) to 1e-3 of its
    scale.  On the kernel's 51 zeta nodes alone (spacing ~15 samples at dt = 5e-4) the
    oscillation aliased into C_1, C_2 and the output-feedback loop stopped converging when
    dt was refined."""
    from sbcontrol_core.hyperbolic.observer import RetardedObserver
    sys_ = ex.system()
    okr = ex.make_observer_kernel(50)
    obs = RetardedObserver(sys_, okr, ex.f_o, ex.c_o, ex.fbar_o, 4, dt)
    nm, npl = sys_.n_minus, sys_.n_plus
    D = obs.W1.shape[2]
    k = np.arange(D + 2)
    hist = np.cos(2 * np.pi * k / 8.0) + 0.3 * np.sin(2 * np.pi * k / 5.0)   # e_j(s - k dt)
    zd = np.linspace(0.0, 1.0, 40001)
    zk = np.arange(okr.N + 1) / okr.N
    for j in range(npl):
        lag = -sys_.phi(nm + j, zd) / dt                       # phi_j^+(zeta) / dt
        e = np.interp(lag, k, hist)
        for i in range(npl):
            ref = np.trapezoid(np.interp(zd, zk, okr.Ab0[:, i, nm + j]) * e, zd)
            got = obs.W1[i, j] @ hist[:D]
            scale = np.abs(okr.Ab0[:, i, nm + j]).max()
            assert abs(got - ref) <= 1e-3 * max(scale, 1e-12), (i, j, got, ref)
        for i in range(nm):
            ref = np.trapezoid(np.interp(zd, zk, okr.K0m[:, i, nm + j]) * e, zd)
            got = obs.W2[i, j] @ hist[:D]
            scale = np.abs(okr.K0m[:, i, nm + j]).max()
            assert abs(got - ref) <= 1e-3 * max(scale, 1e-12), (i, j, got, ref)


def _observer_error(dt, t_end, M=100):
    """max ||w_o - wh_o|| per 0.5 s window of the observers of (59) running alongside the
    state-feedback regulator (31) that drives the plant (aligned grids, internal steps dt)."""
    steps = {"observer_dt": dt, "plant_h": dt, "dtau": 2e-3}
    vs = resolve_parameters(EXAMPLE, dict(steps, feedback="state"))
    vo = resolve_parameters(EXAMPLE, dict(steps, feedback="output"))
    plant, sf, ob = EXAMPLE.make_plant(vo), EXAMPLE.make_controller(vs, M), EXAMPLE.make_controller(vo, M)
    src = ex.signal_source(vo)
    K = int(round(t_end / dt))
    T, E = [], []
    for k in range(K + 1):
        t = k * dt
        out = plant.outputs(M)
        u = sf.control(t, out.w, out.x)
        est = ob.observe(t, out.x[2:, -1], src.r(t), u)
        T.append(t)
        E.append(np.linalg.norm(np.concatenate([src.v(t)[2:], out.w]) - est["w_o_hat"]))
        if k < K:
            plant.step(u, dt)
    T, E = np.array(T), np.array(E)
    return [E[(T >= a) & (T < a + 0.5)].max() for a in np.arange(2.0, t_end - 1e-9, 0.5)]


def test_observe_runs_the_observers_of_control_measured():
    """observe(t, eta, r, u) with u = the controller's own output is control_measured."""
    p = resolve_parameters(EXAMPLE, {"feedback": "output"})
    a, b = EXAMPLE.make_controller(p, 30), EXAMPLE.make_controller(p, 30)
    for k in range(450):
        t = k * DT
        eta, r = np.array([0.1 * np.sin(3 * t), -0.05 * np.cos(2 * t)]), np.array([np.cos(t), 0.0])
        u = a.control_measured(t, eta, r)
        est = b.observe(t, eta, r, u)
        np.testing.assert_array_equal(est["w_o_hat"], a.estimates()["w_o_hat"])
    with pytest.raises(SbcontrolError, match="one sample time"):
        b.observe(450.5 * DT, eta, r, u)


def _observer_orders(dts, t_end):
    errs = [_observer_error(dt, t_end) for dt in dts]
    late = [max(e[-2:]) for e in errs]
    for e in errs:
        assert e[-1] < 1.3 * e[-2], errs           # no growth over the last second
    return late, [np.log2(a / b) / np.log2(da / db)
                  for a, b, da, db in zip(late, late[1:], dts, dts[1:])]


def test_observer_error_is_second_order():
    """The observers' own discretisation error (plant driven by the state feedback, aligned
    grids) drops fourfold from dt = 4 ms to 2 ms once the error dynamics have decayed
    (measured 5.2e-5, 1.28e-5 on [4.5, 5.5] s; the paper's Euler scheme gave 6.1e-3,
    3.1e-3: first order, docs/sampling.md §4)."""
    late, orders = _observer_orders((4e-3, 2e-3), 5.5)
    assert late[1] < 2.5e-5, late
    assert 1.7 < orders[0] < 2.4, (late, orders)


@pytest.mark.slow
def test_observer_error_refinement():
    """As above, down to 0.5 ms and to 8 s (measured 5.2e-5, 1.28e-5, 3.1e-6 at 4, 2, 1 ms)."""
    late, orders = _observer_orders((4e-3, 2e-3, 1e-3, 5e-4), 8.0)
    assert late[1] < 2.5e-5, late
    assert all(1.7 < p < 2.4 for p in orders), (late, orders)
