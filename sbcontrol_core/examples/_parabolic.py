"""Shared builder of the parabolic examples (CSL 2024 Section V, thesis 3.3)."""
from __future__ import annotations

import numpy as np

from ..parabolic.controller import SolutionBasedController
from ..parabolic.plant import ParabolicPlant
from ..parabolic.system import ParabolicSystem
from . import Example, Parameter

__all__ = ["parabolic_example", "sin3"]


def sin3(z):
    """x(z, 0) = sin³(2πz) (CSL (30)); satisfies x(0)=0 and x_z(0)=0."""
    return np.sin(2.0 * np.pi * z) ** 3


def parabolic_example(name, description, f, make_kappa, boundary0, actuation="dirichlet",
                      w0=(2.0, -2.0), r=20.0, x0=sin3, extra_parameters=(), t_end=5.0,
                      dt=1e-3, gains=(("k0", 6.0), ("k1", 5.0))):
    """Build an :class:`Example` for f(w, y), κ = make_kappa(params)."""
    params = (
        Parameter("r", r, "reaction coefficient of x_t = x_zz + r x", "1/s", "both"),
        *(Parameter(g, v, f"ODE controller gain {g}", "1", "controller") for g, v in gains),
        Parameter("w0", tuple(w0), "initial ODE state w(0)", "1", "plant"),
        Parameter("n_fit", 12, "number of fitted flat coordinates", "1", "controller",
                  1, 30, integer=True),
        Parameter("n_series", 60, "highest time derivative of kappa(t, w(t)) in the series",
                  "1", "controller", 1, 200, integer=True),
        Parameter("N_plant", 40, "Chebyshev degree of the plant simulator", "1", "plant",
                  8, 200, integer=True),
        Parameter("h_max", 1e-3, "largest RK4 sub-step of the plant ODE", "s", "plant",
                  1e-7, 1.0),
        *extra_parameters,
    )

    def system(p):
        return ParabolicSystem(p["r"], f, len(w0), boundary0, actuation)

    def make_plant(p):
        return ParabolicPlant(system(p), p["w0"], x0, N=p["N_plant"], h_max=p["h_max"])

    def make_controller(p, M):
        return SolutionBasedController(system(p), make_kappa(p), M=M, n_fit=p["n_fit"],
                                       n_series=p["n_series"], gamma=p.get("gamma", 1.0))

    kappas = {}

    def diagnostics(t, out, u, p):
        # varpi = y - kappa(t, w): the term disturbing the target ODE (22a)/(3.38a)
        key = tuple(sorted(p.items()))
        kappa = kappas.get(key)
        if kappa is None:
            kappa = kappas[key] = make_kappa(p)
        return {"varpi": float(out["y"][0] - float(kappa(t, out["w"])))}

    return Example(name=name, description=description, parameters=params,
                   make_plant=make_plant, make_controller=make_controller,
                   diagnostics=diagnostics, diagnostic_names=("varpi",), t_end=t_end, dt=dt,
                   make_system=system, make_kappa=make_kappa, x0=x0)
