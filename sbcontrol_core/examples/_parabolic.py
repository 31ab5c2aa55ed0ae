"""Shared builders of the parabolic examples (CSL 2024 Section V, thesis 3.1 and 3.3)."""
from __future__ import annotations

import numpy as np

from . import Diagnostic, Example, Parameter

# The numerics (scipy, numba) are imported by the builders when a loop is built, never
# when an example is registered: `sbcontrol list`, `show` and input errors stay light.

__all__ = ["parabolic_example", "rd_example", "inverse_profile", "sin3", "R_MAX"]

# Parameter ranges (every parameter has one; `sbcontrol show` prints them).  |r| <= 50:
# the default sampling (M = 30, n_fit = 12) resolves the kernel up to there (csl2024:
# r = 40 converges, r = 60 leaves the bound within 30 ms).
R_MAX = 50.0
GAIN_MAX = 1e3          # ODE controller gains
W0_MAX = 10.0           # initial ODE state, per component
SET_POINT_MAX = 10.0    # set points of a reference
T_MAX = 1e3             # reference start time (s)


def sin3(z):
    """x(z, 0) = sin³(2πz) (CSL (30)); satisfies x(0)=0 and x_z(0)=0."""
    return np.sin(2.0 * np.pi * z) ** 3


def parabolic_example(name, description, f, make_kappa, boundary0, actuation="dirichlet",
                      w0=(2.0, -2.0), r=20.0, x0=sin3, extra_parameters=(), t_end=5.0,
                      dt=1e-3, gains=(("k0", 6.0), ("k1", 5.0)), make_w_ref=None):
    """Build an :class:`Example` for f(w, y), κ = make_kappa(params).

    ``make_w_ref(params) -> w_ref(t)`` (tracking examples): the planned ODE trajectory;
    adds the diagnostics ``w_ref[i]`` and ``e_w`` = |w - w_ref| to ``varpi``.
    """
    params = (
        Parameter("r", r, "reaction coefficient of x_t = x_zz + r x", "1/s", "both",
                  -R_MAX, R_MAX, physical=True),
        *(Parameter(g, v, f"ODE controller gain {g}", "1", "controller", -GAIN_MAX, GAIN_MAX)
          for g, v in gains),
        Parameter("w0", tuple(w0), "initial ODE state w(0)", "1", "plant", -W0_MAX, W0_MAX),
        Parameter("n_fit", 12, "number of fitted flat coordinates", "1", "controller",
                  1, 30, integer=True),
        Parameter("n_series", 60, "highest time derivative of kappa(t, w(t)) in the series",
                  "1", "controller", 1, 200, integer=True),
        Parameter("N_plant", 40, "Chebyshev degree of the plant simulator", "1", "plant",
                  8, 200, integer=True),
        Parameter("h_max", 1e-3, "largest RK4 sub-step of the plant ODE", "s", "plant",
                  1e-7, 1.0),
        *((Parameter("gamma", 1.0, "Robin gain gamma > 0 of the target system (3.15) "
                     "(Neumann actuation)", "1", "controller", 1e-6, 1e6),)
          if actuation == "neumann" else ()),
        *extra_parameters,
    )
    robin = ("gamma",) if actuation == "neumann" else ()

    def system(p):
        from ..parabolic.system import ParabolicSystem
        return ParabolicSystem(p["r"], f, len(w0), boundary0, actuation)

    def make_plant(p):
        from ..parabolic.plant import ParabolicPlant
        return ParabolicPlant(system(p), p["w0"], x0, N=p["N_plant"], h_max=p["h_max"])

    def make_controller(p, M):
        from ..parabolic.controller import ParabolicController
        return ParabolicController(system(p), make_kappa(p), M=M, n_fit=p["n_fit"],
                                       n_series=p["n_series"],
                                       **{k: p[k] for k in robin})

    kappas = {}
    n_w = len(w0)
    info = (Diagnostic("varpi", r"\varpi", kind="error", description="y - kappa(t, w): the "
                       "term disturbing the target ODE (22a)/(3.38a)"),)
    if make_w_ref is not None:
        info += tuple(Diagnostic(f"w_ref[{i + 1}]", f"w_{{r,{i + 1}}}", kind="signal",
                                 reference_of=f"w[{i + 1}]", description="planned ODE state")
                      for i in range(n_w))
        info += (Diagnostic("e_w", r"|w - w_r|", kind="error", description="tracking error",
                            headline=True),)
    names = tuple(d.name for d in info)

    def diagnostics(t, out, u, p):
        # varpi = y - kappa(t, w): the term disturbing the target ODE (22a)/(3.38a)
        key = tuple(sorted(p.items()))
        cached = kappas.get(key)
        if cached is None:
            cached = kappas[key] = (make_kappa(p), make_w_ref(p) if make_w_ref else None)
        kappa, w_ref = cached
        values = {"varpi": float(out["y"][0] - float(kappa(t, out["w"])))}
        if w_ref is not None:
            wr = np.asarray(w_ref(float(t)), dtype=float)
            values.update({f"w_ref[{i + 1}]": float(wr[i]) for i in range(n_w)})
            values["e_w"] = float(np.linalg.norm(np.asarray(out["w"]) - wr))
        return values

    return Example(name=name, description=description, parameters=params,
                   make_plant=make_plant, make_controller=make_controller,
                   diagnostics=diagnostics, diagnostic_names=names, t_end=t_end, dt=dt,
                   make_system=system, make_kappa=make_kappa, x0=x0, diagnostic_info=info)


def inverse_profile(r, boundary0, xt):
    """x0 = T⁻¹[x̃0]: x0(z) = x̃0(z) + ∫_0^z l(z, ζ) x̃0(ζ) dζ (inverse backstepping kernel).

    With this initial profile the target (error) system starts from x̃0 exactly.
    The kernel is built on the first call (registering an example computes nothing).
    """
    inverse = []

    def x0(z):
        from ..parabolic.kernel import ParabolicKernel, volterra_integral
        if not inverse:
            inverse.append(ParabolicKernel(r, boundary0, inverse=True))
        z = np.asarray(z, dtype=float)
        flat = z.reshape(-1)
        return (xt(flat) + volterra_integral(inverse[0], xt, flat, order=48)).reshape(z.shape)
    return x0


_TRACKING = (Diagnostic("y", "y", kind="signal", description="flat output"),
             Diagnostic("y_ref", "y_r", kind="signal", reference_of="y",
                        description="reference of the flat output"),
             Diagnostic("e_y", "y - y_r", kind="error", description="tracking error"))


def rd_example(name, description, boundary0, r, x0, reference=None, t_end=5.0, dt=1e-3,
               N_plant=24, diagnostics=None, diagnostic_info=None):
    """Build an :class:`Example` of the pure reaction-diffusion loop (thesis 3.1, n_w = 0).

    Dirichlet actuation x(1, t) = u; y = x(0, t) (Neumann at z = 0) or ∂z x(0, t)
    (Dirichlet, Appendix A.1.2) is the flat output.  ``reference`` = (y_a, y_b, T, sigma,
    t0) of a Gevrey step of y (parameters of the example), or None for stabilisation
    (u = ∫_0^1 k(1, ζ) x dζ).  Default diagnostics: y, y_ref and e_y = y - y_r (tracking);
    ``diagnostics`` with ``diagnostic_info`` (tuple of :class:`Diagnostic`) replace them.
    """
    params = [
        Parameter("r", r, "reaction coefficient of x_t = x_zz + r x", "1/s", "both",
                  -R_MAX, R_MAX, physical=True),
        Parameter("n_fit", 12, "number of fitted flat coordinates", "1", "controller",
                  1, 30, integer=True),
        Parameter("N_plant", N_plant, "Chebyshev degree of the plant simulator", "1", "plant",
                  8, 200, integer=True),
        Parameter("hold_order", 0, "degree of the input polynomial over a sample period "
                  "(0: zero-order hold); the controller FMU gives its derivatives as FMI 2 "
                  "output derivatives of u", "1", "controller", 0, 8, integer=True),
        Parameter("hold_dt", dt, "span of the input polynomial (s): the loop's sample "
                  "period (sbcontrol's loops set it to their dt; another FMI master sets its "
                  "communication step)", "s", "controller", 1e-6, 10.0, step="equal"),
    ]
    if reference is not None:
        y_a, y_b, T, sigma, t0 = reference
        params += [
            Parameter("n_series", 60, "highest time derivative of y_r in the series (3.3)",
                      "1", "controller", 1, 200, integer=True),
            Parameter("y_a", y_a, "reference: initial value of the flat output", "1",
                      "controller", -SET_POINT_MAX, SET_POINT_MAX),
            Parameter("y_b", y_b, "reference: final value of the flat output", "1",
                      "controller", -SET_POINT_MAX, SET_POINT_MAX),
            Parameter("T_ref", T, "reference: transition time", "s", "controller", 1e-3, 1e3),
            Parameter("sigma", sigma, "reference: Gevrey parameter (order 1 + 1/sigma)", "1",
                      "controller", 1.0 + 1e-9, 10.0),
            Parameter("t_ref", t0, "reference: start of the transition", "s", "controller",
                      0.0, T_MAX),
        ]

    def system(p):
        from ..parabolic.system import ParabolicSystem
        return ParabolicSystem(p["r"], None, 0, boundary0, "dirichlet")

    def make_plant(p):
        from ..parabolic.plant import ParabolicPlant
        return ParabolicPlant(system(p), (), x0, N=p["N_plant"])

    def make_kappa(p):
        from ..parabolic.reference import GevreyStep
        if reference is None:
            return None
        y_r = GevreyStep(p["y_a"], p["y_b"], p["T_ref"], p["sigma"], p["t_ref"])

        def kappa(t, w):          # n_w = 0: the reference of the flat output
            return y_r(t)
        return kappa

    def make_controller(p, M):
        from ..parabolic.controller import ParabolicController
        return ParabolicController(system(p), make_kappa(p), M=M, n_fit=p["n_fit"],
                                       **{k: p[k] for k in ("n_series",) if k in p},
                                       hold_order=p["hold_order"])

    refs = {}

    def tracking(t, out, u, p):
        if reference is None:
            y_r = 0.0
        else:
            key = tuple(sorted(p.items()))
            kappa = refs.get(key)
            if kappa is None:
                kappa = refs[key] = make_kappa(p)
            y_r = float(kappa(float(t), np.zeros(0)))
        y = float(out["y"][0])
        return {"y": y, "y_ref": y_r, "e_y": y - y_r}

    return Example(name=name, description=description, parameters=tuple(params),
                   make_plant=make_plant, make_controller=make_controller,
                   diagnostics=diagnostics or tracking,
                   diagnostic_names=tuple(d.name for d in diagnostic_info or _TRACKING),
                   diagnostic_info=tuple(diagnostic_info or _TRACKING),
                   t_end=t_end, dt=dt, make_system=system, make_kappa=make_kappa, x0=x0)
