"""Example ``rope-transport``: a rigid rod carried by two heavy ropes from two tricopters
(thesis Sec. 4.3, Figs. 4.1-4.4); model, parameters and measured numbers in docs/ropes.md.

Plant input u = the tricopter velocities (r1x, r1y, r2x, r2y)' (m/s); w = (x_m, y_m, theta,
x_m', y_m', theta'); x = the eight scaled Riemann variables (x_- rope 1 x, 1 y, 2 x, 2 y,
then x_+).  The reference moves the rod rest to rest from (0, 0, 0) to (1, 2, -pi/2) on
[t0, t1] = [2, 8] s; the plant starts with the pose error of Fig. 4.4 and a half-sine rope
deflection.  ``loop=closed``: the solution-based controller (thesis Ch. 2, block-diagonal
kernel); ``loop=open``: the nominal input for zero initial errors.
"""
from __future__ import annotations

import numpy as np

from . import Diagnostic, Example, Parameter, register, resolve_parameters
from ._hyperbolic import bundle_kernel, kernel_path

# The numerics (numba, scipy) are imported by the builders when a loop is built, never when
# the example is registered: `sbcontrol list`, `show` and input errors stay light.

__all__ = ["EXAMPLE", "model_of", "DEFLECTION_Z", "diagnostic_names"]

NAME = "rope-transport"
DEFLECTION_Z = (0.25, 0.5, 1.0)          # zeta / L of the rope deflections in result.csv
_ROPES = ("1x", "1y", "2x", "2y")

PARAMETERS = (
    Parameter("L", 2.0, "rope length", unit="m", lower=0.2, upper=20.0),
    Parameter("rho", 0.2, "rope linear density", unit="kg/m", lower=0.01, upper=10.0),
    Parameter("m", 1.0, "rod mass (each rope carries m/2)", unit="kg", lower=0.05, upper=100.0),
    Parameter("l", 1.0, "rod length (J = m l^2/12)", unit="m", lower=0.05, upper=10.0),
    Parameter("g", 9.81, "gravity", unit="m/s2", lower=1.0, upper=30.0),
    Parameter("k0", 4.0, "assigned pose error dynamics e'' + k1 e' + k0 e = 0", unit="1/s2",
              target="controller", lower=0.01, upper=100.0),
    Parameter("k1", 4.0, "assigned pose error dynamics e'' + k1 e' + k0 e = 0", unit="1/s",
              target="controller", lower=0.01, upper=100.0),
    Parameter("t0", 2.0, "start of the rest-to-rest transition (needs t0 < t1)", unit="s",
              target="controller", lower=0.0, upper=1000.0),
    Parameter("t1", 8.0, "end of the rest-to-rest transition", unit="s", target="controller",
              lower=0.01, upper=1000.0),
    Parameter("w0", (-0.25, 0.0, float(np.pi / 6), 0.0, 0.0, 0.0),
              "initial rod state (x_m, y_m, theta, x_m', y_m', theta') (m, rad, m/s, rad/s)",
              target="plant", lower=-10.0, upper=10.0),
    Parameter("x0_amplitude", 0.05, "initial half-sine deflection of each rope (direction "
              "(1, 1)/sqrt 2, at rest)", unit="m", target="plant", lower=0.0, upper=0.5),
    Parameter("plant_h", 5e-3, "plant sub-step (s); any communication step >= plant_h/16 is "
              "accepted; unset: the sample time", unit="s", target="plant", lower=1e-4, upper=0.05,
              step="free"),
    Parameter("sensor_average", 1, "1: x samples averaged over the sample cells, 0: point "
              "samples", target="plant", lower=0, upper=1, integer=True),
    Parameter("kernel_N", 100, "backstepping kernel grid N (one 2x2 block solved)",
              target="controller", lower=8, upper=400, integer=True),
    Parameter("dtau", 5e-3, "predictor step (s); unset: the sample time", unit="s",
              target="controller", lower=1e-4, upper=0.05, step="free"),
    Parameter("cascaded", 0, "1: paper's cascaded variant (15), 0: thesis minimum-time variant",
              target="controller", lower=0, upper=1, integer=True),
    Parameter("loop", 0, "closed: solution-based feedback; open: the nominal input for zero "
              "initial errors (ignores the measurements)", target="controller", lower=0,
              upper=1, integer=True, choices=("closed", "open")),
    Parameter("nominal_h", 5e-3, "sub-step of the nominal plant of loop=open (s); unset: "
              "the sample time", unit="s", target="controller", lower=1e-4, upper=0.05,
              step="free"),
)

_MODELS: dict = {}


def model_of(params) -> RopeModel:
    """The :class:`RopeModel` of the (resolved) parameters (one per parameter set).

    Parameters
    ----------
    params : dict
        Resolved parameters (``L``, ``rho``, ``m``, ``l``, ``g``, ``k0``, ``k1``, ``t0``,
        ``t1`` are read).

    Returns
    -------
    RopeModel
        Cached: the same object for the same numbers (at most 17 kept).
    """
    p = params
    key = tuple(float(p[k]) for k in ("L", "rho", "m", "l", "g", "k0", "k1", "t0", "t1"))
    model = _MODELS.get(key)
    if model is None:
        from ..hyperbolic.ropes import RopeModel, RopeParameters
        P = RopeParameters(L=p["L"], rho=p["rho"], m=p["m"], l=p["l"], g=p["g"])
        model = RopeModel(P, t0=p["t0"], t1=p["t1"], k0=p["k0"], k1=p["k1"])
        if len(_MODELS) > 16:
            _MODELS.clear()
        _MODELS[key] = model
    return model


def _kernel(p):
    from ..hyperbolic.blocks import load_or_solve_block_kernel
    N = int(p["kernel_N"])
    return load_or_solve_block_kernel(model_of(p).system(), N, shipped=kernel_path(NAME, N))


def make_plant(p):
    from ..hyperbolic.ropes import RopePlant
    model = model_of(p)
    return RopePlant(model, p["w0"], model.half_sine_deflection(p["x0_amplitude"]),
                     h=p["plant_h"], sensor_average=bool(p["sensor_average"]))


def make_controller(p, M):
    from ..hyperbolic.ropes import NominalInputController, RopeController
    options = dict(dtau=p["dtau"], cascaded=bool(p["cascaded"]))
    if int(p["loop"]) == 1:
        return NominalInputController(model_of(p), M, _kernel(p), h=p["nominal_h"], **options)
    return RopeController(model_of(p), M, _kernel(p), **options)


def diagnostic_names():
    """Names of the result columns: pose, its reference, pose error, tricopter positions
    and the rope deflections at :data:`DEFLECTION_Z`.

    Returns
    -------
    tuple of str
    """
    defl = [f"dq{r}@{z:g}" for z in DEFLECTION_Z for r in _ROPES]
    return ("x_m", "y_m", "theta", "x_m_ref", "y_m_ref", "theta_ref", "e_pose",
            "r1x", "r1y", "r2x", "r2y", *defl)


def diagnostic_info():
    """What the columns of :func:`diagnostic_names` are (figures, ``sbcontrol show``)."""
    pose = (("x_m", "x_m", "m"), ("y_m", "y_m", "m"), ("theta", r"\theta", "rad"))
    info = [Diagnostic(n, lab, unit, "signal", description="rod pose") for n, lab, unit in pose]
    info += [Diagnostic(f"{n}_ref", lab + r"_{\mathrm{ref}}", unit, "signal", reference_of=n,
                        description="reference") for n, lab, unit in pose]
    info.append(Diagnostic("e_pose", r"\|(x_m, y_m, \theta) - (x_m, y_m, \theta)_{\mathrm{ref}}\|",
                           kind="error", description="pose error (m and rad mixed)"))
    info += [Diagnostic(f"r{k}", f"r_{{{k}}}", "m", "signal",
                        description="tricopter position") for k in _ROPES]
    info += [Diagnostic(f"dq{k}@{z:g}", rf"\Delta q_{{{k}}}({z:g}L)", "m", "signal",
                        description="rope deflection q(zeta) - q(0)")
             for z in DEFLECTION_Z for k in _ROPES]
    return tuple(info)


def diagnostics(t, outputs, u, p):
    """Pose and reference, e_pose = |pose - pose_r| (m and rad mixed, Euclidean), the
    tricopter positions r = p(w) + int_0^L q_zeta and the rope deflections
    dq(zeta) = q(zeta) - q(0) at zeta/L in DEFLECTION_Z (m), all from the plant outputs."""
    model = model_of(p)
    w = np.asarray(outputs["w"], dtype=float)
    x = np.asarray(outputs["x"], dtype=float)
    ref = model.w_reference(t)
    z = np.linspace(0.0, 1.0, x.shape[1])
    off = model.rope_offsets(x, z)
    r = model.attachment_points(w).ravel() + off[:, -1]
    out = {"x_m": w[0], "y_m": w[1], "theta": w[2], "x_m_ref": ref[0], "y_m_ref": ref[1],
           "theta_ref": ref[2], "e_pose": float(np.linalg.norm(w[:3] - ref[:3]))}
    out.update({f"r{k}": float(v) for k, v in zip(_ROPES, r)})
    for zz in DEFLECTION_Z:
        for k, row in zip(_ROPES, off):
            out[f"dq{k}@{zz:g}"] = float(np.interp(zz, z, row))
    return {k: float(v) for k, v in out.items()}


def bundle_data(core_dir, p):
    """Write the block kernel for ``p["kernel_N"]`` into the staged package of an FMU."""
    return bundle_kernel(NAME, core_dir, int(p["kernel_N"]), lambda: _kernel(p))


def _w_reference(params):
    model = model_of(resolve_parameters(EXAMPLE, params))
    return model.w_reference


EXAMPLE = register(Example(
    name=NAME,
    description="rigid rod carried by two heavy ropes from two tricopters (thesis 4.3): "
                "4 x (2x2) hyperbolic PDEs + nonlinear rod ODE, rest-to-rest quarter turn",
    parameters=PARAMETERS, make_plant=make_plant, make_controller=make_controller,
    diagnostics=diagnostics, diagnostic_names=diagnostic_names(),
    diagnostic_info=diagnostic_info(), t_end=12.0, dt=5e-3, M=50,
    units={"u": "m/s", "w": "SI", "x": "m^1.25/s", "y": "m^1.25/s", "x_inf": "m^1.25/s",
           "eta": "m^1.25/s"},
    sample_note=" (scaled Riemann variable s^(1/4) (q_t +- T q_zeta / Z), docs/ropes.md; "
                "interior z_j: cell average when sensor_average = 1)",
    bundle_data=bundle_data, make_system=lambda p: model_of(
        resolve_parameters(EXAMPLE, p)).system(),
    make_kappa=lambda p: model_of(resolve_parameters(EXAMPLE, p)).kappa,
    w_reference=_w_reference))
