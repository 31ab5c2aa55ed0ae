"""Example ``automatica2023-regulation``: output regulation, Irscheid, Deutscher, Gehring,
Rudolph, Automatica 148 (2023), Section 6, with the signal model and the disturbance.

Plant (62)-(64) with d: the data of :mod:`.automatica2023` except

    f(w, x-, d) = (2 x-2 - w1, (1 + w1^2) x-1 - w2 + d, (1 + w1^2) x-1 - 2 w3 + d)   (64)
    y = x_-(0, t)  (G = I, g = 0 (63)),   eta = x_+(1, t)

signal model (65): v' = [[0, 5, 0], [-5, 0, 0], [0, 0, 0]] v, r = (v1, v2) (harmonic
reference, |r| = 2/5 for v(0) = (2/5, 0, 1/4) (68b)), d = v3 (constant disturbance; with
``d_step_time`` > 0 it jumps to ``d_step_value`` there).  k(w) (66) is
:func:`.automatica2023.kappa`.

Regulator equations: gamma of (21) is the cubic polynomial of
:func:`~sbcontrol_core.hyperbolic.regulator.solve_centre_manifold` (exact: residual ~1e-15),
gamma_1(v) = (5 v1 + v2) / 13.

``feedback=state``: the state-feedback regulator (31) (Theorem 12) reading w, the PDE
samples and v(t) (the controller generates v(t) from v(0) and the step parameters, the same
realisation the plant's disturbance comes from).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..hyperbolic.plant import HyperbolicPlant
from ..hyperbolic.regulator import StateFeedbackRegulator, solve_centre_manifold
from ..hyperbolic.signal_model import SignalModel, SignalSource
from ..hyperbolic.system import HyperbolicSystem
from . import Example, Parameter, register
from . import automatica2023 as base

__all__ = ["EXAMPLE", "system", "signal_model", "signal_source", "gamma", "f", "c", "g", "p", "q",
           "S_SIGNAL", "make_plant", "make_controller", "diagnostics"]

S_SIGNAL = np.array([[0.0, 5.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])    # (65)
V0 = (0.4, 0.0, 0.25)                                                        # (68b)
FEEDBACK = ("output", "state")


@njit(cache=True)
def f(w, xm0, d):
    """ODE (64) with the disturbance d (1,)."""
    out = np.empty(3)
    out[0] = 2.0 * xm0[1] - w[0]
    out[1] = (1.0 + w[0] ** 2) * xm0[0] - w[1] + d[0]
    out[2] = (1.0 + w[0] ** 2) * xm0[0] - 2.0 * w[2] + d[0]
    return out


@njit(cache=True)
def c(w, xm0, d):
    """Boundary nonlinearity (63) (independent of d and x_-(0))."""
    out = np.empty(2)
    out[0] = np.expm1(w[0])
    out[1] = 2.0 * w[1] + w[2]
    return out


@njit(cache=True)
def g(w, d):
    """Output nonlinearity g = 0 (63)."""
    return np.zeros(2)


@njit(cache=True)
def p(v):
    """Disturbance d = p(v) = v3 (65)."""
    out = np.empty(1)
    out[0] = v[2]
    return out


@njit(cache=True)
def q(v):
    """Reference r = q(v) = (v1, v2) (65)."""
    out = np.empty(2)
    out[0] = v[0]
    out[1] = v[1]
    return out


@njit(cache=True)
def s(v):
    """Signal model vector field (65)."""
    out = np.empty(3)
    out[0] = 5.0 * v[1]
    out[1] = -5.0 * v[0]
    out[2] = 0.0
    return out


_CACHE = {}


def system():
    """The :class:`HyperbolicSystem` (62)-(64) with d (n_d = 1), G = I, g = 0 (built once)."""
    if "system" not in _CACHE:
        _CACHE["system"] = HyperbolicSystem(2, 2, base.lam, base.A, -np.eye(2), -np.eye(2), f, c,
                                            n_w=3, n_d=1, G=np.eye(2), g=g, c_depends_on_xm0=False,
                                            name="automatica2023-regulation")
    return _CACHE["system"]


def signal_model():
    """Signal model (65): v_r = (v1, v2), v_d = v3."""
    if "signal" not in _CACHE:
        _CACHE["signal"] = SignalModel(s, p, q, n_vr=2, n_vd=1, S=S_SIGNAL)
    return _CACHE["signal"]


def gamma():
    """gamma(v) of the regulator equations (21), (22) (cubic, exact)."""
    if "gamma" not in _CACHE:
        _CACHE["gamma"] = solve_centre_manifold(system(), signal_model(), degree=3, radius=0.5)
    return _CACHE["gamma"]


def signal_source(params):
    """v(t) from v(0) = ``v0`` with the optional disturbance step."""
    ts = float(params.get("d_step_time", 0.0))
    steps = ((ts, (float(params.get("d_step_value", 0.0)),)),) if ts > 0.0 else ()
    return SignalSource(signal_model(), params.get("v0", V0), steps)


def make_plant(params):
    """MOC plant (62)-(64) with initial data (68) and d(t) = p(v(t))."""
    src = signal_source(params)
    return HyperbolicPlant(system(), x0=base.x0_profile(params.get("x0_amplitude", 0.4)),
                           w0=params.get("w0", (0.0, 0.1, -0.2)), h=params.get("plant_h", 2e-3),
                           d=src.d, sensor_average=bool(params.get("sensor_average", 1)))


def make_controller(params, M):
    """State-feedback regulator (31) (``feedback=state``)."""
    feedback = FEEDBACK[int(params.get("feedback", 1))]
    ker = base.make_kernel(params.get("kernel_N", 100))
    if feedback != "state":
        raise NotImplementedError("output feedback regulator: not yet")
    src = signal_source(params)
    return StateFeedbackRegulator(system(), ker, base.kappa, signal_model(), gamma(), M,
                                  dtau=params.get("dtau", 2e-3),
                                  cascaded=bool(params.get("cascaded", 1)), v_of_t=src.v,
                                  tag="automatica2023_regulation")


_SOURCES = {}


def _source_cached(params):
    key = (tuple(params.get("v0", V0)), float(params.get("d_step_time", 0.0)),
           float(params.get("d_step_value", 0.0)))
    if key not in _SOURCES:
        _SOURCES.clear()
        _SOURCES[key] = signal_source(params)
    return _SOURCES[key]


def diagnostics(t, outputs, u, params):
    """y = x_-(0) (G = I, g = 0), r = q(v(t)), e_y = max_i |y_i - r_i|."""
    y = np.asarray(outputs["y"], float)
    r = _source_cached(params).r(t)
    return {"y[1]": float(y[0]), "y[2]": float(y[1]), "r[1]": float(r[0]), "r[2]": float(r[1]),
            "e_y": float(np.max(np.abs(y - r)))}


EXAMPLE = register(Example(
    name="automatica2023-regulation",
    description="output regulation of the 4x4 hyperbolic PDE + nonlinear ODE with signal model "
                "(Automatica 2023, Sec. 6): harmonic reference, constant disturbance",
    parameters=(
        Parameter("w0", (0.0, 0.1, -0.2), "initial ODE state w(0) (68b)", target="plant"),
        Parameter("x0_amplitude", 0.4, "amplitude of the initial profile (68a)", target="plant"),
        Parameter("v0", V0, "initial signal model state v(0) (68b)", target="both"),
        Parameter("d_step_time", 0.0, "time of a disturbance step (s); 0: no step", unit="s",
                  target="both", lower=0.0),
        Parameter("d_step_value", 0.0, "value of d = v3 after the step", target="both"),
        Parameter("plant_h", 2e-3, "plant sub-step (s); the sample time must be a multiple",
                  unit="s", target="plant", lower=1e-5, upper=0.1),
        Parameter("sensor_average", 1, "1: cell-averaged PDE samples (anti-aliasing sensor)",
                  target="plant", lower=0, upper=1, integer=True),
        Parameter("feedback", 1, "regulator: 0 = output feedback (59) from eta and r, "
                  "1 = state feedback (31) from w, x and v", target="both", lower=0, upper=1,
                  integer=True, choices=FEEDBACK),
        Parameter("kernel_N", 100, "backstepping kernel grid N", target="controller",
                  lower=8, upper=2000, integer=True),
        Parameter("dtau", 2e-3, "predictor step (s)", unit="s", target="controller",
                  lower=1e-5, upper=0.05),
        Parameter("cascaded", 1, "1: paper's cascaded decoupling (26a), 0: minimum-time variant",
                  target="controller", lower=0, upper=1, integer=True),
    ),
    make_plant=make_plant,
    make_controller=make_controller,
    diagnostics=diagnostics,
    diagnostic_names=("y[1]", "y[2]", "r[1]", "r[2]", "e_y"),
    t_end=6.0,
    dt=2e-3,
    M=400,
    bundle_data=base.bundle_data,
    make_system=lambda params: system(),
    make_kappa=lambda params: base.kappa,
))
