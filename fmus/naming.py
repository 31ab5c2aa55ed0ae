"""The FMU variable interface of sbcontrol (kept stable: users and tests rely on it).

Plant FMU
    inputs      ``u`` (one input) or ``u[1]``..``u[m]``
    outputs     ``w[1]``..``w[n]``                     ODE state
                ``x[0]``..``x[M]`` (one PDE component) PDE state at z_j = j/M
                or ``x[i,j]``, i = 1..n_x, j = 0..M
                ``y`` or ``y[1]``..``y[p]``            boundary values the ODE sees
                ``x_inf``                              sup_z |x(z, t)| (fine grid)
                ``eta`` or ``eta[1]``..                (hyperbolic plants only)
Controller FMU
    inputs      the plant's ``w[...]`` and ``x[...]`` (same names)
    output      ``u`` / ``u[i]``
Parameters      every example parameter read by that side; a vector parameter
                of size s becomes ``name[1]``..``name[s]``.

An example with ``Example.fmu_roles`` declares its FMUs' inputs and outputs itself
(e.g. automatica2023-regulation: plant ``u``, ``d`` -> the plant outputs above;
controller ``eta``, ``r`` -> ``u`` and estimates; signals -> ``r``, ``d``); see
:class:`sbcontrol_core.examples.FmuRole`.

Pure Python (no FMI import): used by the builder, the fmpy orchestration, the SSP
writer and the tests; the order itself is defined once, by
:class:`sbcontrol_core.base.PlantOutputs`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sbcontrol_core.base import PlantOutputs

from .binding import parameter_names

__all__ = ["Layout", "layout_from_plant", "parameter_names", "module_name", "class_name",
           "sanitize"]


@dataclass(frozen=True)
class Layout:
    """Sizes of one example's interface at sample count ``M``.

    ``w_start``/``x_start``/``y_start``/``x_inf_start``/``eta_start`` hold the
    plant outputs at t = 0 for the default parameters (start values of the
    plant outputs and of the controller inputs).
    """

    M: int
    n_u: int
    n_w: int
    n_x: int
    n_y: int
    n_eta: int = 0
    w_start: tuple = ()
    x_start: tuple = ()          # flattened row-major (n_x, M + 1)
    y_start: tuple = ()
    x_inf_start: float = 0.0
    eta_start: tuple = ()
    u_start: tuple = field(default=())

    # -- names (the order of PlantOutputs.vector) ------------------------------------
    @property
    def plant_output_names(self):
        return PlantOutputs.output_names(self.n_w, self.n_x, self.M, self.n_y, self.n_eta)

    @property
    def controller_input_names(self):
        return self.plant_output_names[:self.n_w + self.n_x * (self.M + 1)]

    def to_dict(self):
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data):
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()})


def layout_from_plant(plant, M, controller=None):
    """Layout of ``plant`` (sampled with ``M``), start values from its current outputs."""
    out = plant.outputs(M)
    w = np.atleast_1d(np.asarray(out["w"], dtype=float))
    x = np.asarray(out["x"], dtype=float).reshape(plant.n_x, M + 1)
    y = np.atleast_1d(np.asarray(out["y"], dtype=float))
    eta = np.atleast_1d(np.asarray(out["eta"], dtype=float)) if "eta" in out else np.zeros(0)
    u0 = ()
    if controller is not None:
        u0 = tuple(float(v) for v in np.atleast_1d(controller.control(plant.t, w, x)))
    return Layout(M=int(M), n_u=int(plant.n_u), n_w=int(w.size), n_x=int(plant.n_x),
                  n_y=int(y.size), n_eta=int(eta.size),
                  w_start=tuple(map(float, w)), x_start=tuple(map(float, x.ravel())),
                  y_start=tuple(map(float, y)), x_inf_start=float(out["x_inf"]),
                  eta_start=tuple(map(float, eta)), u_start=u0)


def sanitize(name):
    """Example name -> identifier fragment (``thesis-neumann`` -> ``thesis_neumann``)."""
    return "".join(c if c.isalnum() else "_" for c in name).strip("_").lower()


def module_name(example_name, role, M):
    """Unique Python module name of one FMU's slave script.

    pythonfmu FMUs share one interpreter per process; two FMUs whose slave
    modules have the same name would silently get the first one's class.
    """
    return f"sbcontrol_{sanitize(example_name)}_{role}_m{int(M)}"


def class_name(example_name, role):
    """Model identifier, e.g. ``Csl2024Plant`` / ``ThesisNeumannController``."""
    parts = [p for p in sanitize(example_name).split("_") if p]
    return "".join(p[:1].upper() + p[1:] for p in parts) + role.capitalize()
