"""Tracking (Assumption 2.2): flat reference, spatial Cauchy problem (2.6), closed loop."""
import numpy as np
import pytest

from sbcontrol_core.examples import automatica2023 as ex
from sbcontrol_core.examples import get_example
from sbcontrol_core.hyperbolic.plant import HyperbolicPlant
from sbcontrol_core.loop import run_closed_loop


@pytest.fixture(scope="module")
def ref():
    return ex.reference(0.0, 3.0, dt=2e-3, N=40)


def test_flat_reference_solves_ode():
    d0 = np.zeros(0)
    for t in np.linspace(0.0, 3.0, 13):
        h = 1e-5
        dw = (ex.flat_reference(t + h)[0] - ex.flat_reference(t - h)[0]) / (2 * h)
        w, v = ex.flat_reference(t)
        assert np.abs(dw - ex.f(w, v, d0)).max() < 1e-8          # (2.6a)
        assert np.abs(ex.kappa_tracking(t, w) - v).max() < 1e-15   # kappa(t, w_r) = x_-r(0)


def test_reference_satisfies_plant(ref):
    """Feedforward: the plant started at (x_r(., 0), w_r(0)) and driven by u_r stays on w_r
    (and x_r), although it is open-loop unstable."""
    p = HyperbolicPlant(ex.system(), ref.w[0], ref.profile(0.0), h=2e-3)
    err_w = 0.0
    for _ in range(300):
        w_r, u_r, _ = ref.at(p.t)
        err_w = max(err_w, np.abs(p.outputs(10)["w"] - w_r).max())
        p.step(u_r, 2e-3)
    w_r, _, x_r = ref.at(p.t)
    x = p.evaluate(ref.z)
    assert err_w < 5e-5, err_w
    assert np.abs(x[:, :-1] - x_r[:, :-1]).max() < 2e-3
    # (2.6b) holds at z = 0 by construction; check the z-refinement of the reference
    coarse = ex.reference(1.0, 1.2, dt=2e-3, N=20)
    fine = ex.reference(1.0, 1.2, dt=2e-3, N=40)
    assert np.abs(coarse.x - fine.x[:, ::2]).max() < 2e-4
    assert np.abs(coarse.u - fine.u).max() < 2e-4


def test_closed_loop_tracking(ref):
    r = run_closed_loop(get_example("automatica2023"), t_end=3.0, dt=2e-3, M=400,
                        params={"tracking": 1})
    errs = []
    for t in (1.0, 2.0, 3.0):
        k = int(round(t / 2e-3))
        w_r, u_r, x_r = ref.at(t)
        # z <= 0.95: at z = 1, x_-(1, t_k) is the left limit of the held input (and the
        # cubic output spline spreads it over the last plant cell)
        zs = np.arange(381) / 400
        x_int = np.array([np.interp(zs, ref.z, x_r[i]) for i in range(4)])
        errs.append((np.abs(r.w[k] - w_r).max(), np.abs(r.u[k] - u_r).max(),
                     np.abs(r.x[k][:, :381] - x_int).max()))
    errs = np.array(errs)
    assert np.all(np.diff(errs[:, 0]) < 0) and errs[-1, 0] < 5e-4, errs
    assert errs[-1, 1] < 3e-3 and errs[-1, 2] < 1e-3 and np.all(np.diff(errs[:, 2]) < 0), errs
    inv = np.abs(np.column_stack([r.diagnostics["inv[1]"], r.diagnostics["inv[2]"]]))
    assert np.median(inv[r.time >= 1.3]) < 1e-4
    # the reference is not trivial: w_r moves by much more than the final error
    assert np.abs(ref.w).max() > 100 * errs[-1, 0]
