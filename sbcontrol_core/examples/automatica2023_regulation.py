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

``feedback=output`` (default): the output-feedback regulator (59)/(60) (Theorem 16) with the
reference observer (5) (eigenvalues -20, -20), the PDE observer (32) with the observer kernel
(38), the retarded ODE observer (43) with (67) (L0: -7/2, -4, -9/2, -19) and its predictor
(55)/(56); it reads only eta = x_+(1) (the samples x[2:, M]) and r(t).
``feedback=state``: the state-feedback regulator (31) (Theorem 12) reading w, the PDE
samples and v(t).  The plant generates d(t) = p(v(t)) and the controller r(t) (resp. v(t))
from its own copy of the signal model (same v(0) and step parameters); splitting the signal
generator into its own FMU is left to the FMU layer.
"""
from __future__ import annotations

import os

import numpy as np

from . import Diagnostic, Example, FmuRole, Parameter, Port, register, resolve_parameters
from . import automatica2023 as base
from ._hyperbolic import X0_MAX, HyperbolicParts, hyperbolic_parameters, kernel_path

__all__ = ["EXAMPLE", "system", "signal_model", "signal_source", "gamma", "f", "c", "g", "p", "q",
           "S_SIGNAL", "make_plant", "make_controller", "diagnostics"]

S_SIGNAL = np.array([[0.0, 5.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])    # (65)
V0 = (0.4, 0.0, 0.25)                                                        # (68b)
FEEDBACK = ("output", "state")


# The numba functions f (64), g, p, q, s (65), f_o, c_o, fbar_o (67) and the observer data
# A_O, C_O, OBSERVER_POLES, L0 live in _automatica2023_regulation_jit, imported on first
# use: registering the example imports no numba; ``automatica2023_regulation.f`` still works.
_JIT_NAMES = ("f", "g", "p", "q", "s", "f_o", "c_o", "fbar_o", "A_O", "C_O",
              "OBSERVER_POLES", "L0")
REFERENCE_POLES = (-20.0, -20.0 - 1e-6)       # (5): Luenberger, double eigenvalue -20


def _jit():
    from . import _automatica2023_regulation_jit
    return _automatica2023_regulation_jit


def __getattr__(name):
    if name in _JIT_NAMES:
        return getattr(_jit(), name)
    if name == "c":                 # boundary nonlinearity (63), independent of d and x_-(0)
        return base.c
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_CACHE = {}


def system():
    """The :class:`HyperbolicSystem` (62)-(64) with d (n_d = 1), G = I, g = 0 (built once).

    Returns
    -------
    HyperbolicSystem
        The same object on every call.
    """
    if "system" not in _CACHE:
        from ..hyperbolic.system import HyperbolicSystem
        j = _jit()
        _CACHE["system"] = HyperbolicSystem(2, 2, base.lam, base.A, -np.eye(2), -np.eye(2), j.f,
                                            base.c, n_w=3, n_d=1, G=np.eye(2), g=j.g, c_depends_on_xm0=False,
                                            name="automatica2023-regulation")
    return _CACHE["system"]


# kernel, plant (with model error lambda_factor) and controller options as in every
# hyperbolic example; the kernel is automatica2023's (same Lambda, A, Q0, Q1)
PARTS = HyperbolicParts(system, "automatica2023")


def signal_model():
    """Signal model (65): v_r = (v1, v2), v_d = v3.

    Returns
    -------
    SignalModel
        Linear (S = :data:`S_SIGNAL`); built once.
    """
    if "signal" not in _CACHE:
        from ..hyperbolic.signal_model import SignalModel
        j = _jit()
        _CACHE["signal"] = SignalModel(j.s, j.p, j.q, n_vr=2, n_vd=1, S=S_SIGNAL)
    return _CACHE["signal"]


def gamma():
    """gamma(v) of the regulator equations (21), (22) (cubic, exact).

    Returns
    -------
    PolynomialMap
        From :func:`~sbcontrol_core.hyperbolic.regulator.solve_centre_manifold`
        (degree 3, radius 0.5); built once.
    """
    if "gamma" not in _CACHE:
        from ..hyperbolic.regulator import solve_centre_manifold
        _CACHE["gamma"] = solve_centre_manifold(system(), signal_model(), degree=3, radius=0.5)
    return _CACHE["gamma"]


def _resolved(params):
    """``params`` with every missing parameter at its default (the defaults live only in
    the :class:`Parameter` objects of :data:`EXAMPLE`), every value validated."""
    return resolve_parameters(EXAMPLE, params)


def signal_source(params=None):
    """v(t) from v(0) = ``v0`` with the optional disturbance step.

    Parameters
    ----------
    params : dict or None
        Parameter overrides; missing ones take their defaults (validated).
        ``d_step_time`` > 0 steps v_d to ``d_step_value`` there.

    Returns
    -------
    SignalSource

    Raises
    ------
    SbcontrolError
        A rejected parameter.
    """
    from ..hyperbolic.signal_model import SignalSource
    p = _resolved(params)
    ts = float(p["d_step_time"])
    steps = ((ts, (float(p["d_step_value"]),)),) if ts > 0.0 else ()
    return SignalSource(signal_model(), p["v0"], steps)


def make_plant(params=None):
    """MOC plant (62)-(64) with initial data (68) and d(t) = p(v(t)) (defaults filled in).

    Parameters
    ----------
    params : dict or None
        Parameter overrides; missing ones take their defaults (validated).

    Returns
    -------
    HyperbolicPlant
        d sampled and held over every step (``d_hold=True``).

    Raises
    ------
    SbcontrolError
        A rejected parameter.
    """
    p = _resolved(params)
    return PARTS.plant(p, base.x0_profile(p["x0_amplitude"]), d=signal_source(p).d,
                       d_hold=True)                  # d sampled and held, as an FMU master


def observer_kernel_file(N=50, folder=None):
    """Shipped observer kernel ``.npz`` (may not exist: then the cache or a solve is used)."""
    return kernel_path("automatica2023_regulation_observer", N, folder)


def make_observer_kernel(N=50):
    """Observer kernel (38) of the example (shipped, cached on disk or solved, ~10 s at N = 50)."""
    from ..hyperbolic.observer_kernel import load_or_solve_observer_kernel
    return load_or_solve_observer_kernel(system(), int(N), shipped=observer_kernel_file(N))


def bundle_data(core_dir, params=None):
    """Write the controller kernel (2.10) and the observer kernel (38) into the staged package
    of an FMU (``core_dir``/examples/data)."""
    p = _resolved(params)
    folder = os.path.join(core_dir, "examples", "data")
    os.makedirs(folder, exist_ok=True)
    PARTS.bundle_data(core_dir, p)
    N = int(p["observer_kernel_N"])
    path = observer_kernel_file(N, folder)
    make_observer_kernel(N).save(path)
    return path


def make_controller(params, M):
    """Output-feedback regulator (59) (``feedback=output``, default) or the state-feedback
    regulator (31) (``feedback=state``) on M+1 samples (observer sample time ``observer_dt``;
    defaults filled in).

    Parameters
    ----------
    params : dict or None
        Parameter overrides; missing ones take their defaults (validated).
    M : int
        Samples at z_j = j/M.

    Returns
    -------
    OutputFeedbackRegulator or StateFeedbackRegulator

    Raises
    ------
    SbcontrolError
        A rejected parameter or M.
    """
    from ..hyperbolic.observer import LinearReferenceObserver, PDEObserver, RetardedObserver
    from ..hyperbolic.regulator import OutputFeedbackRegulator, StateFeedbackRegulator
    p = _resolved(params)
    src = signal_source(p)
    options = PARTS.controller_options(p)
    reg = StateFeedbackRegulator(system(), options.pop("kernel"), base.kappa, signal_model(),
                                 gamma(), M, v_of_t=src.v, tag="automatica2023_regulation",
                                 **options)
    if FEEDBACK[int(p["feedback"])] == "state":
        return reg
    dt = float(p["observer_dt"])
    okr = make_observer_kernel(p["observer_kernel_N"])
    pde = PDEObserver(system(), okr, h=dt, sensor_average=bool(p["sensor_average"]))
    ref = LinearReferenceObserver(S_SIGNAL[:2, :2], np.eye(2), REFERENCE_POLES)
    j = _jit()
    ode = RetardedObserver(system(), okr, j.f_o, j.c_o, j.fbar_o, 4, dt,
                           tag="automatica2023_regulation")
    return OutputFeedbackRegulator(reg, pde, ref, ode, j.c_o, r_of_t=src.r)


# ---------------------------------------------------------------- FMU roles
PLANT_FMU_PARAMETERS = ("w0", "x0_amplitude", "lambda_factor", "plant_h", "sensor_average")
CONTROLLER_FMU_PARAMETERS = ("sensor_average", "observer_kernel_N", "observer_dt", "kernel_N",
                             "dtau", "cascaded", "euler", "average")
SIGNAL_FMU_PARAMETERS = ("v0", "d_step_time", "d_step_value")


def _plant_fmu_step(plant, t, dt, inputs):
    """Plant FMU: u and d held over [t, t + dt]."""
    plant.step(inputs["u"], dt, d=np.atleast_1d(inputs["d"]))


def _make_regulator_fmu(params, M):
    """Controller FMU core: always the output-feedback regulator (59) (reads eta and r only)."""
    return make_controller(dict(params, feedback=0), M)


def _regulator_fmu_evaluate(reg, t, inputs, params):
    """u = control_measured(t, eta, r) (59) and the estimates (monitoring outputs)."""
    u = reg.control_measured(t, inputs["eta"], inputs["r"])
    est = reg.estimates()
    nvd = reg.reg.signal.n_vd
    return {"u": u, "w_hat": est["w_hat"], "d_hat": est["w_o_hat"][:nvd],
            "v_hat": est["v_hat"][:reg.reg.signal.n_vr], "x_hat": est["x_hat"]}


def _regulator_fmu_estimates(outputs, M):
    """The controller FMU's monitoring outputs as ``OutputFeedbackRegulator.estimates()``."""
    return {"w_o_hat": np.concatenate([outputs["d_hat"], outputs["w_hat"]]),
            "w_hat": np.asarray(outputs["w_hat"], float),
            "v_hat": np.concatenate([outputs["v_hat"], outputs["d_hat"]]),
            "x_hat": np.asarray(outputs["x_hat"], float).reshape(4, int(M) + 1)}


class _SignalFmuCore:
    """Signal-source FMU core: the stateless :class:`SignalSource` of the parameters."""

    def __init__(self, params):
        self.source = signal_source(params)

    def get_state(self):
        return {}

    def set_state(self, state):
        pass


def _signals_fmu_evaluate(core, t, inputs, params):
    return {"r": core.source.r(t), "d": core.source.d(t)}


FMU_ROLES = (
    FmuRole("plant", inputs=(Port("u", "boundary input u(t)", size=2),
                             Port("d", "disturbance d(t) (64)")),
            plant_outputs=True, make=lambda params, M: make_plant(params),
            step=_plant_fmu_step, parameters=PLANT_FMU_PARAMETERS),
    FmuRole("controller",
            inputs=(Port("eta", "measurement eta(t) = x_+(1, t)", size=2),
                    Port("r", "reference r(t)", size=2)),
            outputs=(Port("u", "control input u(t_k) (59), held over the step", size=2),
                     Port("w_hat", "ODE state estimate wh(t_k) (43)", size=3),
                     Port("d_hat", "disturbance model state estimate vh_d(t_k) (43) (d = p(v) = v3)"),
                     Port("v_hat", "reference model state estimate vh_r(t_k) (5)", size=2),
                     Port("x_hat", "PDE state estimate xh(z_j, t_k) (32)", shape=(4, None))),
            make=_make_regulator_fmu, evaluate=_regulator_fmu_evaluate,
            parameters=CONTROLLER_FMU_PARAMETERS, estimates=_regulator_fmu_estimates),
    FmuRole("signals", outputs=(Port("r", "reference r(t) = q(v(t)) (65)", size=2),
                                Port("d", "disturbance d(t) = p(v(t)) (65)")),
            make=lambda params, M: _SignalFmuCore(params), evaluate=_signals_fmu_evaluate,
            parameters=SIGNAL_FMU_PARAMETERS),
)


_SOURCES = {}


def _source_cached(params):
    """The signal source of ``params`` (diagnostics run per step: one source per parameter
    set; missing parameters take their defaults)."""
    key = tuple((name, repr(params.get(name))) for name in SIGNAL_FMU_PARAMETERS)
    if key not in _SOURCES:
        _SOURCES.clear()
        _SOURCES[key] = signal_source({k: params[k] for k in SIGNAL_FMU_PARAMETERS
                                       if k in params})
    return _SOURCES[key]


def diagnostics(t, outputs, u, params, estimates=None):
    """y = x_-(0) (G = I, g = 0), r = q(v(t)), e_y = max_i |y_i - r_i|; with the observer's
    ``estimates`` (``OutputFeedbackRegulator.estimates()``) also e_wo = ||w_o - wh_o||
    (w_o = col(v_d(t), w)) and e_x = max |x - xh| over the samples.  Without estimates
    (state feedback) e_wo and e_x do not apply and are left out (no NaN column).

    Parameters
    ----------
    t : float
        Time (s).
    outputs : PlantOutputs
    u : array_like
        Input (unused).
    params : dict
        Resolved parameters (they select the signal source).
    estimates : dict, optional
        Needs ``w_o_hat`` (4,) and ``x_hat`` (4, M + 1).

    Returns
    -------
    dict
        ``y[1]``, ``y[2]``, ``r[1]``, ``r[2]``, ``e_y`` (and ``e_wo``, ``e_x``) -> float.
    """
    y = np.asarray(outputs["y"], float)
    src = _source_cached(params)
    r = src.r(t)
    out = {"y[1]": float(y[0]), "y[2]": float(y[1]), "r[1]": float(r[0]), "r[2]": float(r[1]),
           "e_y": float(np.max(np.abs(y - r)))}
    est = estimates
    if est is not None:
        w_o = np.concatenate([src.v(t)[2:], np.asarray(outputs["w"], float)])
        out["e_wo"] = float(np.linalg.norm(w_o - est["w_o_hat"]))
        out["e_x"] = float(np.max(np.abs(np.asarray(outputs["x"], float) - est["x_hat"])))
    return out


EXAMPLE = register(Example(
    name="automatica2023-regulation",
    description="output regulation of the 4x4 hyperbolic PDE + nonlinear ODE with signal model "
                "(Automatica 2023, Sec. 6): harmonic reference, constant disturbance",
    parameters=hyperbolic_parameters(
        (0.0, 0.1, -0.2), x0_amplitude=0.4, cascaded=1,          # (68), (26a)
        extra_parameters=(
            Parameter("v0", V0, "initial signal model state v(0) (68b)", target="both",
                      lower=-X0_MAX, upper=X0_MAX),
            Parameter("d_step_time", 0.0, "time of a disturbance step (s); 0: no step",
                      unit="s", target="both", lower=0.0, upper=1e3),
            Parameter("d_step_value", 0.0, "value of d = v3 after the step", target="both",
                      lower=-X0_MAX, upper=X0_MAX),
            Parameter("feedback", 0, "regulator: 0 = output feedback (59) from eta and r, "
                      "1 = state feedback (31) from w, x and v", target="both", lower=0,
                      upper=1, integer=True, choices=FEEDBACK),
            Parameter("observer_kernel_N", 50, "observer kernel (38) grid N",
                      target="controller", lower=8, upper=400, integer=True),
            Parameter("observer_dt", 2e-3, "observer sample time (s); unset: the sample "
                      "time; an integer multiple n dt samples every n-th instant (u held "
                      "between)", unit="s", target="controller", lower=1e-5, upper=0.05,
                      step="multiple"))),
    make_plant=make_plant,
    make_controller=make_controller,
    diagnostics=diagnostics,
    diagnostic_names=("y[1]", "y[2]", "r[1]", "r[2]", "e_y", "e_wo", "e_x"),
    diagnostic_info=(
        Diagnostic("y[1]", "y_1", kind="signal", description="controlled output x_-(0)"),
        Diagnostic("y[2]", "y_2", kind="signal", description="controlled output x_-(0)"),
        Diagnostic("r[1]", "r_1", kind="signal", reference_of="y[1]", description="reference"),
        Diagnostic("r[2]", "r_2", kind="signal", reference_of="y[2]", description="reference"),
        Diagnostic("e_y", r"\max_i |y_i - r_i|", kind="error", description="tracking error"),
        Diagnostic("e_wo", r"\|w_o - \hat w_o\|", kind="estimate",
                   description="ODE observer error (43)"),
        Diagnostic("e_x", r"\max_j |x - \hat x|", kind="estimate",
                   description="PDE observer error (32) at the samples")),
    t_end=6.0,
    dt=2e-3,
    # the accuracy at dt = 2 ms needs no more (docs/sampling.md §5): max|y - r| on [6, 8] s
    # 7.0e-5 at M = 100, 4.8e-5 at 400 (the dt part), 1.3e-4 at 50; the controller's cost
    # grows with M
    M=100,
    bundle_data=bundle_data,
    make_system=lambda params: system(),
    make_kappa=lambda params: base.kappa,
    fmu_roles=FMU_ROLES,
))
