"""The generated straight-line recurrence (``parabolic.taylor_code``) equals the
interpreted program-order one (``taylor.taylor_kernel``) on every opcode, and the
controller uses it (or falls back to the interpreter where it cannot be generated)."""
import numpy as np
import pytest

from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.parabolic import ParabolicController, taylor, taylor_code
from sbcontrol_core.parabolic.reference import GevreyStep
from sbcontrol_core.parabolic.taylor import TaylorODE

Y_R = GevreyStep(0.0, 1.0, T=1.0, sigma=1.2, t0=0.0)


def _f(w, y):
    """Every elementary function of the tape on a two-state ODE."""
    return np.array([np.sin(w[0]) * np.cosh(0.3 * w[1]) + np.sqrt(2.0 + w[0] ** 2) - y / (3.0 + w[1] ** 2),
                     np.tanh(w[1]) - np.arctan(w[0]) + np.log1p(0.5 * w[0] ** 2) + 0.1 * np.tan(0.2 * w[1])])


def _kappa(t, w):
    return (np.exp(-0.2 * w[0]) * np.cos(w[1]) - np.sinh(0.1 * w[0]) + np.log(2.0 + w[1] ** 2)
            + (1.5 + w[0] ** 2) ** 1.5 / (2.0 + w[1] ** 2) - 1.0 / (4.0 + w[0]) + (3.0 - w[1])
            - (-w[0]) + Y_R(t) * w[1])


OPS_USED = {taylor.OP_ADD, taylor.OP_SUB, taylor.OP_MUL, taylor.OP_DIV, taylor.OP_ADDC,
            taylor.OP_MULC, taylor.OP_RSUBC, taylor.OP_RDIVC, taylor.OP_EXP, taylor.OP_LOG,
            taylor.OP_LOG1P, taylor.OP_POWC, taylor.OP_SIN, taylor.OP_COS, taylor.OP_SINH,
            taylor.OP_COSH, taylor.OP_TANH, taylor.OP_ARCTAN, taylor.OP_TAN, taylor.OP_NEG,
            taylor.OP_SIGNAL}


@pytest.mark.parametrize("t0", [0.0, 0.4])
def test_generated_recurrence_equals_the_interpreted_one(t0):
    N = 40
    ode = TaylorODE(_f, _kappa, 2, N)
    code, cs = ode._arrays
    assert set(code[:, 0].tolist()) == OPS_USED          # the test covers every opcode
    w0, ycoef = np.array([0.3, -0.7]), np.array([0.2, -0.5, 0.3, 0.1, -0.05])
    ref = ode.coefficients(w0, ycoef, t0)                 # program order, interpreted
    src, n_rows = taylor_code.generate(code, cs, 2, ode.f_slots, ode.kappa_slot)
    mod = taylor_code.load(src)
    P = taylor_code.row_length(N)
    sig = np.array([Y_R.taylor(t0, N)])
    c = mod.taylor(np.full(n_rows * P, np.nan), P, N, w0, ycoef, t0, sig, np.empty(N + 1))
    # workspace entries are written before they are read (NaN-filled workspace: no NaN out)
    assert np.isfinite(c).all()
    scale = np.maximum(np.abs(ref), np.abs(ref).max() * 1e-3)
    assert np.max(np.abs(c - ref) / scale) < 1e-12


def test_load_reuses_the_file_and_module():
    ode = TaylorODE(_f, _kappa, 2, 10)
    code, cs = ode._arrays
    src, _ = taylor_code.generate(code, cs, 2, ode.f_slots, ode.kappa_slot)
    assert taylor_code.load(src) is taylor_code.load(src)


def test_generate_rejects_what_it_cannot_write():
    code = np.array([[20, 0, 0, 3, 0]], dtype=np.int64)
    with pytest.raises(ValueError, match="opcode 20"):
        taylor_code.generate(code, np.zeros(1), 1, np.array([0]), 3)
    code = np.array([[taylor.OP_MULC, 0, 0, 3, 0]], dtype=np.int64)
    with pytest.raises(ValueError, match="constant"):
        taylor_code.generate(code, np.array([np.inf]), 1, np.array([0]), 3)
    n = taylor_code.MAX_OPS + 1                          # too long to compile quickly
    code = np.array([[taylor.OP_MULC, 0, 0, 3 + i, 0] for i in range(n)], dtype=np.int64)
    with pytest.raises(ValueError, match="tape entries"):
        taylor_code.generate(code, np.ones(n), 1, np.array([0]), 3)


@pytest.mark.parametrize("name", ["csl2024", "csl2024-tracking", "thesis-neumann",
                                  "rd-dirichlet"])
def test_examples_use_the_generated_recurrence(name):
    ex = get_example(name)
    ctrl = ex.make_controller(resolve_parameters(ex), 30)
    assert ctrl.generated == (ctrl.taylor is not None)


def _interpreted(ctrl):
    return ParabolicController(ctrl.system, ctrl.kappa, M=ctrl.M, n_fit=ctrl.n_fit,
                               n_series=ctrl.n_series, gamma=ctrl.gamma, generate=False)


def test_controller_falls_back_to_the_interpreter(monkeypatch):
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    fast = ex.make_controller(p, 30)

    def refuse(*args):
        raise ValueError("not generated")
    monkeypatch.setattr(taylor_code, "generate", refuse)
    slow = ex.make_controller(p, 30)
    assert fast.generated and not slow.generated and not _interpreted(fast).generated
    w, x = np.array([0.4, -0.3]), np.sin(np.linspace(0.0, 3.0, 31))
    u_fast, u_slow = fast.control(0.2, w, x)[0], slow.control(0.2, w, x)[0]
    u_ref = slow.control_reference(0.2, w, x)[0]
    for u in (u_fast, u_slow):
        assert abs(u - u_ref) <= 1e-12 * max(1.0, abs(u_ref))


EPS = np.finfo(float).eps


@pytest.mark.parametrize("name", ["csl2024", "csl2024-tracking", "thesis-neumann"])
def test_generated_call_equals_the_interpreted_call_along_the_loop(name):
    """u of the generated call against the interpreted compiled call it replaced, along a
    closed loop from t = 0 (the ill-conditioned series): 1e-12 relative to max(1, |u|)
    beyond the rounding of the series sum (as tests/test_par_controller_compiled.py)."""
    ex = get_example(name)
    p = resolve_parameters(ex)
    plant, fast = ex.make_plant(p), ex.make_controller(p, 30)
    slow = _interpreted(fast)
    assert fast.generated and not slow.generated
    worst = 0.0
    for k in range(300):
        out = plant.outputs(30)
        t = k * 5e-3
        u = fast.control(t, out["w"], out["x"])
        u_old = slow.control(t, out["w"], out["x"])[0]
        c, _ = slow.kappa_taylor(t, out["w"], out["x"])
        K = slow.n_series + 1
        scale = np.abs(slow._omega * c[:K]).sum() + np.abs(slow._omega_dz * c[:K]).sum()
        bound = 1e-12 * max(1.0, abs(u_old)) + 2 * EPS * scale
        worst = max(worst, abs(u[0] - u_old) / bound)
        plant.step(u, 5e-3)
    assert worst <= 1.0, f"{name}: difference {worst:.2f} x the bound"
