"""Hyperbolic class (2.1): system validation and the MOC plant simulator."""
import numpy as np
import pytest

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import automatica2023 as ex
from sbcontrol_core.hyperbolic.plant import HyperbolicPlant
from sbcontrol_core.hyperbolic.system import HyperbolicSystem


def _f(w, x, d):
    return -w


def _c(w, x, d):
    return np.zeros(1)


def _lam2(z):
    z = np.asarray(z, float)
    return np.array([1.0 + 0 * z, -1.0 + 0 * z])


def _A2(z):
    z = np.atleast_1d(np.asarray(z, float))
    a = np.zeros((2, 2, z.size))
    a[0, 1] = 0.5
    return a


def test_delays_match_paper():
    s = ex.system()
    np.testing.assert_allclose(s.Delta_minus, [0.3083, 0.3812], atol=5e-5)
    np.testing.assert_allclose(s.Delta_minus, [2 * np.log(7 / 6), 4 * np.log(1.1)], rtol=1e-13)
    np.testing.assert_allclose(s.Delta_minus.sum(), 0.6895, atol=5e-5)
    z = np.linspace(0, 1, 101)
    for k in range(4):
        assert np.max(np.abs(s.psi(k, s.phi(k, z)) - z)) < 1e-12
    # closed form of (2.4a) for lambda_1^- = 3 + z/2
    np.testing.assert_allclose(s.phi(0, z), 2 * np.log((3 + z / 2) / 3), atol=1e-13)


@pytest.mark.parametrize("lam, msg", [
    (lambda z: np.array([1.0 + 0 * z, 2.0 + 0 * z, -1.0 + 0 * z]), "descending"),
    (lambda z: np.array([1.0 + 0 * z, -0.5 + 0 * z, -1.0 + 0 * z]), "positive"),
    (lambda z: np.array([2.0 + 0 * z, 1.0 + 0 * z, 1.0 + 0 * z]), "negative"),
])
def test_unordered_speeds_rejected(lam, msg):
    A = lambda z: np.zeros((3, 3, np.size(z)))
    with pytest.raises(SbcontrolError, match=msg):
        HyperbolicSystem(2, 1, lam, A, np.zeros((1, 2)), np.zeros((2, 1)), _f,
                         lambda w, x, d: np.zeros(1), 1)


def test_bad_definitions_rejected():
    ok = dict(n_minus=1, n_plus=1, lam=_lam2, A=_A2, Q0=[[1.0]], Q1=[[1.0]], f=_f, c=_c, n_w=1)
    HyperbolicSystem(**ok)
    with pytest.raises(SbcontrolError, match="zero diagonal"):
        HyperbolicSystem(**{**ok, "A": np.array([[0.1, 0.5], [0.0, 0.0]])})
    with pytest.raises(SbcontrolError, match="shape"):
        HyperbolicSystem(**{**ok, "Q0": np.zeros((2, 1))})
    with pytest.raises(SbcontrolError, match="non-finite"):
        HyperbolicSystem(**{**ok, "Q1": [[np.nan]]})
    with pytest.raises(SbcontrolError, match="shape"):
        HyperbolicSystem(**{**ok, "lam": lambda z: np.ones((3, np.size(z)))})
    with pytest.raises(SbcontrolError, match="f must return"):
        HyperbolicSystem(**{**ok, "f": lambda w, x, d: np.zeros(2)})
    with pytest.raises(SbcontrolError, match="non-finite"):
        HyperbolicSystem(**{**ok, "A": lambda z: np.full((2, 2, np.size(z)), np.inf)})


def test_plant_input_checks_and_state_roundtrip():
    p = ex.make_plant({"plant_h": 2e-3})
    with pytest.raises(SbcontrolError, match="dt must be finite and positive"):
        p.step(np.zeros(2), 0.0)
    with pytest.raises(SbcontrolError, match="dt must be finite and positive"):
        p.step(np.zeros(2), -1e-3)
    with pytest.raises(SbcontrolError, match="smallest sub-step"):
        p.step(np.zeros(2), 1e-6)
    with pytest.raises(SbcontrolError, match="u must have length 2"):
        p.step(np.zeros(3), 2e-3)
    with pytest.raises(SbcontrolError, match="non-finite"):
        p.step(np.array([np.nan, 0.0]), 2e-3)
    p.step(np.array([0.1, -0.2]), 4e-3)
    snap = p.get_state()
    o1 = None
    for _ in range(5):
        p.step(np.array([0.3, 0.1]), 2e-3)
    o1 = p.outputs(40)
    p.set_state(snap)
    for _ in range(5):
        p.step(np.array([0.3, 0.1]), 2e-3)
    o2 = p.outputs(40)
    assert np.array_equal(o1["x"], o2["x"]) and np.array_equal(o1["w"], o2["w"])
    assert o1["x"].shape == (4, 41) and o1["eta"].shape == (2,) and o1["y"].shape == (2,)
    p.reset()
    assert p.t == 0.0 and np.allclose(p.outputs(10)["w"], [0, 0.1, -0.2])


def _open_loop(h, T=0.6):
    p = ex.make_plant({"plant_h": h, "sensor_average": 0})
    K = int(round(T / 0.012))
    for _ in range(K):
        p.step(np.zeros(2), 0.012)
    o = p.outputs(24)
    return o["w"], o["x"]


def test_plant_second_order():
    """u = 0 keeps the paper's initial data (68) compatible: smooth solution, order 2."""
    hs = [4e-3, 2e-3, 1e-3]
    sol = [_open_loop(h) for h in hs]
    ew = [np.max(np.abs(a[0] - b[0])) for a, b in zip(sol, sol[1:])]
    exx = [np.max(np.abs(a[1] - b[1])) for a, b in zip(sol, sol[1:])]
    order_w = np.log2(ew[0] / ew[1])
    order_x = np.log2(exx[0] / exx[1])
    assert order_w > 1.8, (ew, order_w)
    assert order_x > 1.5, (exx, order_x)
    assert ew[1] < 2e-5 and exx[1] < 1e-4


def _linear_open_loop_rate(N):
    """Dominant eigenvalue of a first-order upwind discretisation (N cells) of the
    open loop (u = 0) linearised at 0: x_t = Lambda x_z + A x, x_-(1) = Q1 x_+(1),
    x_+(0) = Q0 x_-(0) + c_w w with c_w = dc/dw(0) = [[1, 0, 0], [0, 2, 1]],
    w' = F w + B x_-(0) with F = df/dw(0), B = df/dx_-(0) - independent of the MOC plant."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla
    h = 1.0 / N
    z = np.arange(N + 1) * h
    lam, Az = ex.lam(z), ex.A(z)
    idx = {}
    for k in range(4):
        for i in (range(0, N) if k < 2 else range(1, N + 1)):
            idx[(k, i)] = len(idx)
    W = len(idx)
    entries = []

    def node(k, i):          # (column, coefficient) list of x_k(z_i), boundaries eliminated
        if k < 2 and i == N:
            return [(idx[(k + 2, N)], -1.0)]                       # Q1 = -I
        if k >= 2 and i == 0:
            cw = [(W, 1.0)] if k == 2 else [(W + 1, 2.0), (W + 2, 1.0)]
            return [(idx[(k - 2, 0)], -1.0)] + cw                  # Q0 = -I
        return [(idx[(k, i)], 1.0)]

    for (k, i), r in idx.items():
        a, b = ((i + 1, i) if k < 2 else (i, i - 1))                # upwind side
        entries += [(r, c, v * lam[k, i] / h) for c, v in node(k, a)]
        entries += [(r, c, -v * lam[k, i] / h) for c, v in node(k, b)]
        entries += [(r, c, Az[k, j, i] * v) for j in range(4) if Az[k, j, i] != 0
                    for c, v in node(j, i)]
    F = np.diag([-1.0, -1.0, -2.0])
    B = np.array([[0.0, 2.0], [1.0, 0.0], [1.0, 0.0]])
    entries += [(W + a, W + a, F[a, a]) for a in range(3)]
    entries += [(W + a, idx[(j, 0)], B[a, j]) for a in range(3) for j in range(2) if B[a, j]]
    r, c, v = map(np.array, zip(*entries))
    mat = sp.csc_matrix((v, (r, c)), shape=(W + 3, W + 3))
    ev = sla.eigs(mat, k=4, sigma=1.2, return_eigenvectors=False)
    return float(ev.real.max())


def test_open_loop_growth_rate_is_the_linear_eigenvalue():
    """u = 0 from tiny initial data: the plant's state grows like exp(lambda t) with
    lambda the dominant eigenvalue of the linearised system (computed independently by
    an upwind discretisation, Richardson-extrapolated in N): 0.9825 for (62)-(64)."""
    lam1, lam2 = _linear_open_loop_rate(1000), _linear_open_loop_rate(2000)
    lam = 2 * lam2 - lam1
    assert 0.9 < lam < 1.1
    p = ex.make_plant({"plant_h": 4e-3, "x0_amplitude": 1e-8, "w0": (0.0, 1e-8, -2e-8),
                       "sensor_average": 1})
    norms = {}
    for k in range(1, 501):
        p.step(np.zeros(2), 0.02)
        if k in (400, 500):
            norms[k] = np.linalg.norm(p.X)
    rate = np.log(norms[500] / norms[400]) / 2.0
    assert rate == pytest.approx(lam, rel=2e-3), (rate, lam)


def test_sensor_average():
    """Aperture sensor: cell averages of the (piecewise-linear) state, point values at the ends."""
    p = ex.make_plant({"plant_h": 1e-3, "sensor_average": 1})
    x_avg = p.outputs(20)["x"]
    zf = np.linspace(0, 1, 200001)
    xf = p.evaluate(zf, cubic=False)
    for j in (1, 7, 13):
        m = np.abs(zf - j / 20) <= 0.025
        np.testing.assert_allclose(x_avg[:, j], xf[:, m].mean(axis=1), atol=2e-5)
    np.testing.assert_allclose(x_avg[:, [0, -1]], p.evaluate([0.0, 1.0]), atol=1e-14)
    # for a smooth state the average is the point value up to O(1/M^2)
    pt = ex.make_plant({"plant_h": 1e-3, "sensor_average": 0}).outputs(400)["x"]
    assert np.abs(p.outputs(400)["x"] - pt).max() < 5e-4


def test_pure_transport_exact():
    """A = 0, Q0 = 0: x_-(0, t) = x_-(psi(t), 0) exactly (the shift is exact)."""
    lam = lambda z: np.array([2.0 + np.asarray(z, float), -1.5 + 0 * np.asarray(z, float)])
    s = HyperbolicSystem(1, 1, lam, np.zeros((2, 2)), [[0.0]], [[0.0]], _f, _c, 1)
    x0 = lambda z: np.array([np.sin(3 * np.asarray(z, float)), 0 * np.asarray(z, float)])
    p = HyperbolicPlant(s, [0.0], x0, h=1e-3)
    for _ in range(200):
        p.step(np.zeros(1), 1e-3)
    # characteristic from z0 reaches z = 0 after phi(z0) = ln((2 + z0)/2) = t
    z0 = 2 * np.exp(p.t) - 2
    assert abs(p.outputs(10)["y"][0] - np.sin(3 * z0)) < 1e-6
