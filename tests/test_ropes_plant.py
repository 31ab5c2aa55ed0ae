"""Heavy ropes (docs/ropes.md): block systems, block kernel, and the plant's invariants."""
import numpy as np
import pytest

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.hyperbolic.blocks import block_subsystem, solve_block_kernel
from sbcontrol_core.hyperbolic.kernel import solve_kernel
from sbcontrol_core.hyperbolic.plant import HyperbolicPlant
from sbcontrol_core.hyperbolic.ropes import (RopeModel, RopeParameters, RopePlant,
                                             clamped_rope_mode, rope_block_system)
from sbcontrol_core.hyperbolic.system import HyperbolicSystem

P = RopeParameters()
W0 = np.array([-0.25, 0.0, np.pi / 6, 0.0, 0.0, 0.0])


def _f(w, x, d):
    return np.zeros(0)


def _two_blocks(speeds, A_cross=0.0, blocks=(0, 1, 0, 1)):
    """Two 1+1 blocks (components 0, 2 and 1, 3) with constant speeds and couplings."""
    lam = lambda z: np.array(speeds, float)[:, None] + 0.1 * np.asarray(z)[None, :] * np.array([1, 1, -1, -1])[:, None]

    def A(z):
        z = np.atleast_1d(z)
        a = np.zeros((4, 4, z.size))
        a[0, 2], a[2, 0] = 0.4 + 0.2 * z, -0.3 * np.exp(z)
        a[1, 3], a[3, 1] = -0.5, 0.7 * z
        a[0, 1] = A_cross
        return a
    return HyperbolicSystem(2, 2, lam, A, -np.eye(2), [[0.5, 0.0], [0.0, -0.8]], _f,
                            lambda w, x, d: np.zeros(2), 0, blocks=blocks)


def test_blocks_allow_equal_speeds_only_without_cross_coupling():
    with pytest.raises(SbcontrolError, match="descending"):
        _two_blocks([2.0, 2.0, -2.0, -2.0], blocks=None)
    s = _two_blocks([2.0, 2.0, -2.0, -2.0])
    assert np.allclose(s.Delta_minus[0], s.Delta_minus[1])
    with pytest.raises(SbcontrolError, match="couple different blocks"):
        _two_blocks([2.0, 2.0, -2.0, -2.0], A_cross=0.1)
    with pytest.raises(SbcontrolError, match="no x_- component"):
        _two_blocks([2.0, 2.0, -2.0, -2.0], blocks=(0, 1, 2, 1))
    with pytest.raises(SbcontrolError, match="integer labels"):
        _two_blocks([2.0, 2.0, -2.0, -2.0], blocks=(0, 1))
    # the rope system: eight components, all four blocks with the same speeds
    s = RopeModel(P).system()
    assert s.block_ids.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(s.Delta_minus, P.Delta, rtol=1e-12)
    np.testing.assert_allclose(P.Delta, 2 * (np.sqrt(4.5) - np.sqrt(2.5)) / np.sqrt(9.81))


def test_block_kernel_equals_the_general_solver_when_speeds_are_ordered():
    """With globally ordered speeds the general solver applies too: same kernel, and the
    cross-block entries it computes vanish."""
    s = _two_blocks([3.0, 2.0, -2.0, -3.0])
    full = solve_kernel(s, 40)
    blk = solve_block_kernel(s, 40, use_cache=False)
    scale = np.max(np.abs(full.K))
    assert np.max(np.abs(full.K - blk.K)) < 1e-10 * scale
    assert np.max(np.abs(full.A0 - blk.A0)) < 1e-10 * max(1.0, np.max(np.abs(full.A0)))
    assert np.max(np.abs(full.H - blk.H)) < 1e-10 * max(1.0, np.max(np.abs(full.H)))
    assert np.max(np.abs(full.K[0, [1, 3]])) < 1e-12 * scale     # rows of block 0, cols of 1
    sub, im, ip = block_subsystem(s, 1)
    assert im.tolist() == [1] and ip.tolist() == [3]


def test_energy_conserved_without_input_and_converges_at_order_two():
    """Tricopters at rest (r' = 0): ropes + rod conserve E (docs/ropes.md Sec. 1); the
    relative drift over 10 s is below 2e-4 at h = 2 ms and falls ~4x per halving of h."""
    model = RopeModel(P)
    drifts = []
    for h in (4e-3, 2e-3):
        pl = RopePlant(model, W0, model.half_sine_deflection(0.05), h)
        E0 = pl.energy()
        assert E0 > 0.01
        drift = 0.0
        for _ in range(250):
            pl.step(np.zeros(4), 0.04)
            drift = max(drift, abs(pl.energy() - E0) / E0)
        drifts.append(drift)
        # the rope closes on the (fixed) tricopter: q(L, t) = r, to the same order
        assert np.max(np.abs(pl.closure_defect())) < 2e-5 * (h / 2e-3) ** 2
        assert np.all(pl.r == pl._r0)
        assert np.max(np.abs(pl.w[3:])) > 1e-3          # something moved
    assert drifts[1] < 2e-4
    assert drifts[0] / drifts[1] > 3.5


def test_energy_balance_with_input():
    """With a tricopter velocity the energy changes by the power the tricopters put in:
    dE/dt = sum r' . T(L) q_zeta(L) (checked by the trapezoid rule over the run)."""
    model = RopeModel(P)
    pl = RopePlant(model, W0, model.half_sine_deflection(0.05), 1e-3)
    v = np.array([0.3, -0.2, 0.1, 0.25])
    dt = 5e-3
    E = [pl.energy()]
    power = []
    T_L = P.rho * P.g * P.sL
    for _ in range(200):
        xL = pl.evaluate([1.0])
        power.append(float(v @ (T_L * model.rope_slope(xL, [1.0])[:, 0])))
        pl.step(v, dt)
        E.append(pl.energy())
    # the power is continuous in time except the jump at t = 0 (r' switched on)
    xL = pl.evaluate([1.0])
    power.append(float(v @ (T_L * model.rope_slope(xL, [1.0])[:, 0])))
    work = np.sum(0.5 * (np.array(power[1:]) + np.array(power[:-1]))) * dt
    assert abs((E[-1] - E[0]) - work) < 2e-2 * abs(E[-1] - E[0])
    np.testing.assert_allclose(pl.r, pl._r0 + v * 1.0, rtol=0, atol=1e-13)
    # the switched-on velocity is a jump in x_-(1) travelling down the rope; the plant
    # places it to within half a sub-step: closure defect <= |r'| h / 2
    assert np.max(np.abs(pl.closure_defect())) < 0.6 * np.max(np.abs(v)) * 1e-3


def test_clamped_rope_frequency_is_a_bessel_root_and_matches_finite_differences():
    """omega_1 of g (s X')' + omega^2 X = 0, X(s0) = X(sL) = 0, against an independent
    second-order finite-difference eigenvalue solve (Richardson-extrapolated)."""
    om, X, dX = clamped_rope_mode(P, 1)
    assert abs(X(P.s0)) < 1e-12 and abs(X(P.sL)) < 1e-10
    ests = []
    for n in (400, 800):
        s = np.linspace(P.s0, P.sL, n + 1)
        hs = s[1] - s[0]
        sp, sm = s[1:-1] + hs / 2, s[1:-1] - hs / 2
        D = (np.diag(-(sp + sm)) + np.diag(sp[:-1], 1) + np.diag(sm[1:], -1)) * P.g / hs ** 2
        ests.append(np.sqrt(-np.max(np.linalg.eigvals(D).real)))
    richardson = (4 * ests[1] - ests[0]) / 3
    assert abs(richardson - om) < 1e-6 * om
    om2, _, _ = clamped_rope_mode(P, 2)
    assert 1.8 < om2 / om < 2.2                           # nearly harmonic (c varies by 34 %)


def test_one_rope_with_fixed_load_follows_the_bessel_mode():
    """One rope direction, load held (c = 0) and tricopter at rest: the plant started on
    the first Bessel mode stays on q = X(s) cos(omega t) for 5 s (7 periods); the error
    falls at order 2 with the plant sub-step."""
    om, X, dX = clamped_rope_mode(P, 1)

    def exact(z, t):
        s, cz = P.s(z), P.speed(z)
        v, qz = -om * X(s) * np.sin(om * t), dX(s) * np.cos(om * t)
        return np.vstack([s ** 0.25 * (v + cz * qz), s ** 0.25 * (v - cz * qz)])
    system = rope_block_system(P)
    z = np.linspace(0.0, 1.0, 301)
    scale = np.max(np.abs(exact(z, 0.0)))
    errs = []
    for h in (4e-3, 2e-3, 1e-3):
        pl = HyperbolicPlant(system, [], lambda zz: exact(zz, 0.0), h)
        err = 0.0
        for _ in range(100):
            pl.step([0.0], 0.05)
            err = max(err, np.max(np.abs(pl.evaluate(z) - exact(z, pl.t))) / scale)
        errs.append(err)
    assert errs[-1] < 2e-5
    assert errs[0] / errs[1] > 3.3 and errs[1] / errs[2] > 3.3
