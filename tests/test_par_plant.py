"""Parabolic plant simulator: spectral accuracy, exact ZOH time stepping, RK4 order."""
import numpy as np
import pytest
from scipy.integrate import quad

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.parabolic.plant import ParabolicPlant
from sbcontrol_core.parabolic.system import ParabolicSystem

R = 20.0


def _modal_solution(bc0, u, t, z):
    """Closed form of x_t = x_zz + r x, x(1) = u const, x0 = sin(πz) or cos(πz/2)."""
    a = np.sqrt(R)
    if bc0 == "dirichlet":
        xs = lambda s: u * np.sin(a * s) / np.sin(a)                 # noqa: E731
        x0 = lambda s: np.sin(np.pi * s)                              # noqa: E731
        mode = lambda n, s: np.sin(n * np.pi * s)                     # noqa: E731
        lam = lambda n: (n * np.pi) ** 2                              # noqa: E731
    else:
        xs = lambda s: u * np.cos(a * s) / np.cos(a)                 # noqa: E731
        x0 = lambda s: np.cos(np.pi * s / 2)                          # noqa: E731
        mode = lambda n, s: np.cos((n - 0.5) * np.pi * s)             # noqa: E731
        lam = lambda n: ((n - 0.5) * np.pi) ** 2                      # noqa: E731
    out = xs(z)
    for n in range(1, 60):
        bn = 2 * quad(lambda s: (x0(s) - xs(s)) * mode(n, s), 0, 1, limit=200)[0]
        out = out + bn * np.exp((R - lam(n)) * t) * mode(n, z)
    return out, x0


@pytest.mark.parametrize("bc0", ["dirichlet", "neumann"])
def test_spatial_convergence_is_spectral(bc0):
    system = ParabolicSystem(R, lambda w, y: np.array([y]), 1, bc0)
    z = np.linspace(0, 1, 41)
    exact, x0 = _modal_solution(bc0, 0.7, 0.1, z)
    errors = {}
    for N in (6, 10, 14, 20):
        plant = ParabolicPlant(system, [0.0], x0, N=N)
        for _ in range(4):
            plant.step(0.7, 0.025)
        errors[N] = np.max(np.abs(plant.evaluate(z) - exact))
    # exponential convergence: each +4 (+6) nodes gains > 2.5 orders of magnitude
    assert errors[10] < errors[6] / 300 and errors[14] < errors[10] / 300
    assert errors[20] < 1e-10


def test_pde_step_is_exact_for_held_input():
    """ZOH exactness: one step of dt equals two steps of dt/2 (semigroup property)."""
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    a, b = ex.make_plant(p), ex.make_plant(p)
    a.step(0.4, 0.02)
    b.step(0.4, 0.01)
    b.step(0.4, 0.01)
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=1e-12 * np.abs(a.v).max())
    # no CFL limit: a huge step stays bounded and equals the steady state
    stable = ParabolicSystem(1.0, lambda w, y: -w + y, 1)
    big = ParabolicPlant(stable, [0.0], lambda z: np.sin(np.pi * z), N=30)
    big.step(1.0, 30.0)
    zz = np.linspace(0, 1, 11)
    np.testing.assert_allclose(big.evaluate(zz), np.sin(zz) / np.sin(1.0), atol=1e-9)


def test_ode_integration_is_fourth_order():
    # u = 0 keeps the data compatible at z = 1 (a held jump adds an h-independent
    # O(N^-4) spatial error at the jump instant, which would mask the order)
    ex = get_example("csl2024")
    p = resolve_parameters(ex)

    def run(h_max):
        plant = ex.make_plant(dict(p, h_max=h_max))
        for _ in range(10):
            plant.step(0.0, 0.02)
        return plant.w

    ref = run(2.5e-5)
    e1 = np.linalg.norm(run(4e-3) - ref)
    e2 = np.linalg.norm(run(2e-3) - ref)
    e3 = np.linalg.norm(run(1e-3) - ref)
    for ratio in (e1 / e2, e2 / e3):
        assert 12 < ratio < 20, (e1, e2, e3)


def test_open_loop_is_unstable():
    """u = 0: PDE eigenvalue r - π² > 0 (CSL Sec. V) and ODE linearisation eigenvalues 0, 6."""
    ex = get_example("csl2024")
    p = resolve_parameters(ex)
    plant = ex.make_plant(p)
    assert np.max(np.linalg.eigvals(plant.A).real) == pytest.approx(R - np.pi ** 2, rel=1e-9)
    # sin³(2πz) holds only the stable modes 2 and 6; any sin(πz) content grows at r - π²
    system = ex.make_system(p)
    plant = ParabolicPlant(system, p["w0"], lambda z: np.sin(2 * np.pi * z) ** 3
                           + 1e-3 * np.sin(np.pi * z), N=40)
    xinf = []
    for _ in range(40):
        plant.step(0.0, 0.025)
        xinf.append(plant.outputs(30)["x_inf"])
    rate = np.log(xinf[-1] / xinf[-11]) / 0.25
    assert rate == pytest.approx(R - np.pi ** 2, rel=1e-3)
    f = ex.make_system(p).f
    h = 1e-6
    J = np.column_stack([(f(np.eye(2)[i] * h, 0.0) - f(-np.eye(2)[i] * h, 0.0)) / (2 * h)
                         for i in range(2)])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(J).real), [0.0, 6.0], atol=1e-8)


def test_snapshot_restore_and_bad_input_lose_nothing():
    ex = get_example("csl2024")
    plant = ex.make_plant(resolve_parameters(ex))
    plant.step(0.3, 0.01)
    snap = plant.get_state()
    plant.step(-0.2, 0.01)
    first = plant.outputs(30)
    plant.set_state(snap)
    plant.step(-0.2, 0.01)
    second = plant.outputs(30)
    for key in ("w", "x", "y"):
        assert np.array_equal(first[key], second[key])
    before = plant.get_state()
    for bad in (np.nan, np.inf):
        with pytest.raises(SbcontrolError, match="non-finite"):
            plant.step(bad, 0.01)
    for dt in (0.0, -1.0, np.nan):
        with pytest.raises(SbcontrolError, match="dt"):
            plant.step(0.0, dt)
    with pytest.raises(SbcontrolError, match="length 1"):
        plant.step([0.0, 1.0], 0.01)
    after = plant.get_state()
    assert after["t"] == before["t"] and np.array_equal(after["v"], before["v"])


def test_bad_definitions_are_rejected():
    with pytest.raises(SbcontrolError, match="boundary0"):
        ParabolicSystem(1.0, lambda w, y: w, 1, "robin")
    with pytest.raises(SbcontrolError, match="finite"):
        ParabolicSystem(np.nan, lambda w, y: w, 1)
    sys2 = ParabolicSystem(1.0, lambda w, y: np.array([y]), 2)
    with pytest.raises(SbcontrolError, match="length 2"):
        ParabolicPlant(sys2, [0.0, 0.0], lambda z: 0 * z)           # f returns 1 value
    sys1 = ParabolicSystem(1.0, lambda w, y: w / 0.0, 1)
    with pytest.raises(SbcontrolError, match="non-finite"):
        ParabolicPlant(sys1, [1.0], lambda z: 0 * z)
    ok = ParabolicSystem(1.0, lambda w, y: -w, 1)
    with pytest.raises(SbcontrolError, match="w0"):
        ParabolicPlant(ok, [np.nan], lambda z: 0 * z)


@pytest.mark.parametrize("M", [0, -3, 2.5, "30", None])
def test_outputs_reject_bad_sample_count(M):
    ex = get_example("csl2024")
    plant = ex.make_plant(resolve_parameters(ex))
    with pytest.raises(SbcontrolError, match="integer"):
        plant.outputs(M)
