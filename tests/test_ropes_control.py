"""rope-transport: kappa (Assumption 2.2), the reference, and the closed and open loops."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.examples.rope_transport import model_of
from sbcontrol_core.hyperbolic.ropes import RopeModel, RopeParameters
from sbcontrol_core.loop import run_closed_loop

EX = get_example("rope-transport")
PARAMS = resolve_parameters(EX)
MODEL = model_of(PARAMS)


def _forces(model, t, w):
    """Rope forces F_i = Z0 (s0^{-1/4} kappa_i - p_i'(w)) that kappa asks for."""
    P = model.P
    return P.Z0 * (P.s0 ** -0.25 * model.kappa(t, w) - model.pdot(w))


def test_kappa_assigns_the_error_dynamics_with_minimum_norm_forces():
    """f(w, kappa(t, w)) gives e'' = -k1 e' - k0 e for x_m, y_m, theta exactly, for any w
    (global), and the forces have no component along the rod (minimum norm: orthogonal
    to the null space (cos, sin, -cos, -sin) of the force-to-wrench map)."""
    model = RopeModel(RopeParameters(L=3.0, rho=0.3, m=2.0, l=1.5), k0=3.0, k1=5.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        t = rng.uniform(-1.0, 10.0)
        w = rng.normal(size=6) * np.array([3, 3, 10, 2, 2, 5])
        pos, vel, acc = model.pose_reference(t)
        wd = model.f(w, model.kappa(t, w), np.zeros(0))
        np.testing.assert_allclose(wd[:3], w[3:], rtol=0, atol=0)
        target = acc - 5.0 * (w[3:] - vel) - 3.0 * (w[:3] - pos)
        np.testing.assert_allclose(wd[3:], target, rtol=1e-12, atol=1e-12)
        F = _forces(model, t, w)
        null = np.array([np.cos(w[2]), np.sin(w[2]), -np.cos(w[2]), -np.sin(w[2])])
        assert abs(F @ null) < 1e-12 * max(1.0, np.linalg.norm(F))


def test_reference_is_rest_to_rest_and_consistent():
    pos, vel, acc = MODEL.pose_reference(2.0)
    np.testing.assert_array_equal(pos, [0.0, 0.0, 0.0])
    pos, vel, acc = MODEL.pose_reference(8.0)
    np.testing.assert_allclose(pos, [1.0, 2.0, -np.pi / 2], rtol=0, atol=1e-15)
    assert np.all(vel == 0) and np.all(acc == 0)
    # pos and vel are the integrals of vel and acc (Simpson on a fine grid; finite
    # differences would measure the round-off of the polynomial near tau = 1 instead)
    from scipy.integrate import cumulative_simpson
    ts = np.linspace(1.5, 8.5, 14001)
    R = [MODEL.pose_reference(t) for t in ts]
    pos, vel, acc = (np.array([r[i] for r in R]) for i in range(3))
    np.testing.assert_allclose(cumulative_simpson(vel, x=ts, axis=0, initial=0), pos - pos[0],
                               atol=1e-11)
    np.testing.assert_allclose(cumulative_simpson(acc, x=ts, axis=0, initial=0), vel - vel[0],
                               atol=1e-10)
    # clockwise quarter turn, monotone (theta_r' <= 0), the centre on the straight line
    assert np.all(vel[:, 2] <= 0) and np.all(vel[:, :2] >= 0)
    np.testing.assert_allclose(pos[:, 1], 2 * pos[:, 0], atol=1e-15)


def test_ode_with_kappa_follows_the_closed_form_error():
    """The rod driven by x_-(0) = kappa(t, w) (immediate actuation): each pose error is
    (e0 + (e0' + 2 e0) t) e^{-2t} (double pole -2 of the default k0 = k1 = 4)."""
    w0 = np.array(PARAMS["w0"])
    sol = solve_ivp(lambda t, w: MODEL.f(w, MODEL.kappa(t, w), np.zeros(0)), (0, 12), w0,
                    rtol=1e-11, atol=1e-13, dense_output=True, method="DOP853")
    for t in np.linspace(0, 12, 49):
        e = sol.sol(t)[:3] - MODEL.pose_reference(t)[0]
        e0 = w0[:3] - MODEL.pose_reference(0.0)[0]
        de0 = w0[3:] - MODEL.pose_reference(0.0)[1]
        np.testing.assert_allclose(e, (e0 + (de0 + 2 * e0) * t) * np.exp(-2 * t), atol=1e-9)


def test_rope_model_rejects_bad_data():
    with pytest.raises(SbcontrolError, match="t0 < t1"):
        RopeModel(t0=3.0, t1=2.0)
    with pytest.raises(SbcontrolError, match="positive"):
        RopeParameters(L=-1.0)
    with pytest.raises(SbcontrolError, match="length 4"):
        EX.make_plant(PARAMS).step(np.zeros(3), 5e-3)
    with pytest.raises(SbcontrolError, match="non-finite"):
        EX.make_plant(PARAMS).step(np.array([0, np.nan, 0, 0]), 5e-3)


@pytest.fixture(scope="module")
def closed():
    return run_closed_loop(EX, M=EX.M)


@pytest.fixture(scope="module")
def open_loop():
    return run_closed_loop(EX, M=EX.M, params={"loop": "open"})


def test_closed_loop_pose_error_decays_and_follows_the_assigned_dynamics(closed):
    """Thesis (2.23): after the travel time Delta the boundary value x_-(0, t) equals
    kappa(t, w(t)) (up to the sampling error), so from then on the pose error obeys the
    assigned e'' + 4 e' + 4 e = 0; at t = 12 s the pose error is <= 1e-3."""
    d = closed.diagnostics
    e = np.column_stack([d["x_m"] - d["x_m_ref"], d["y_m"] - d["y_m_ref"],
                         d["theta"] - d["theta_ref"]])
    assert d["e_pose"][0] > 0.5
    assert d["e_pose"][-1] <= 1e-3
    t = closed.time
    Delta = MODEL.P.Delta
    inv = np.array([np.abs(closed.x[k, :4, 0] - MODEL.kappa(t[k], closed.w[k])).max()
                    for k in range(t.size)])
    assert inv[t < 0.5 * Delta].max() > 0.05           # not before the travel time
    assert inv[t > Delta + 0.05].max() < 2e-2 * inv[t < 0.5 * Delta].max()
    # error from t_a on = the closed form of the assigned dynamics from (e, e')(t_a)
    ka = int(np.searchsorted(t, 0.6))
    ta = t[ka]
    ref_vel = np.array([MODEL.pose_reference(tt)[1] for tt in t])
    de = closed.w[:, 3:] - ref_vel
    for k in range(ka, min(ka + 400, t.size)):
        s = t[k] - ta
        pred = (e[ka] + (de[ka] + 2 * e[ka]) * s) * np.exp(-2 * s)
        np.testing.assert_allclose(e[k], pred, atol=3e-3 * np.abs(e[ka]).max())


def test_open_loop_does_not_converge(open_loop, closed):
    """The nominal input (zero initial errors) leaves the initial error in place: the
    error stays above 0.2 over the last 2 s while the closed loop's is below 1e-3."""
    d = open_loop.diagnostics
    last = open_loop.time >= 10.0
    assert d["e_pose"][last].min() > 0.2
    assert closed.diagnostics["e_pose"][last].max() < 1e-3
    # the open-loop input is the closed loop's input of the nominal (error-free) plant:
    # the same reference, so both end at rest with the same tricopter displacement
    np.testing.assert_allclose(open_loop.u[-1], 0.0, atol=1e-5)
    assert np.max(np.abs(open_loop.u)) > 0.5


def test_generated_model_module_survives_an_unwritable_cache(tmp_path, monkeypatch):
    """The per-parameter module of f, c, kappa goes to $SBCONTROL_CACHE/ropes, or to a
    private temporary folder when that cannot be written (e.g. inside a read-only FMU host)."""
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    monkeypatch.setenv("SBCONTROL_CACHE", str(blocker))
    model = RopeModel(k0=4.25)                   # a parameter set not generated before
    import sys
    path = sys.modules[model.tag].__file__
    assert not path.startswith(str(blocker)) and path.endswith(model.tag + ".py")
    with open(path) as fh:
        assert "k0, k1 = 2.0, 6.0, 4.25, 4.0" in fh.read()


def test_generated_module_with_other_text_is_rewritten(tmp_path, monkeypatch):
    """A generated file whose text differs from the template's (tampered, truncated) is
    rewritten before the import: only our own source is ever executed."""
    import hashlib
    from sbcontrol_core.generated import load_generated
    monkeypatch.setenv("SBCONTROL_CACHE", str(tmp_path))
    src = f"VALUE = {float(tmp_path.stat().st_ino)!r}\n"
    name = "sbcontrol_rope_" + hashlib.sha256(src.encode()).hexdigest()[:16]
    (tmp_path / "ropes").mkdir()
    (tmp_path / "ropes" / f"{name}.py").write_text("raise SystemExit('tampered')\n")
    mod = load_generated(src, "sbcontrol_rope_", "ropes")
    assert mod.VALUE == float(tmp_path.stat().st_ino)
    assert (tmp_path / "ropes" / f"{name}.py").read_text() == src
