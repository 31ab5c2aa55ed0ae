"""Build-time naming of the FMUs: the layout baked into a generated slave module,
its module and class names.  Pure Python, no FMI import, no runtime binding.

The FMU variables themselves are named where they are defined: the plant outputs
by :meth:`sbcontrol_core.base.PlantOutputs.groups`, the ports of a role by
:class:`sbcontrol_core.examples.Port`, the parameters by
:meth:`sbcontrol_core.examples.Parameter.names`.  With the default roles:

Plant FMU
    input       ``u`` (one input) or ``u[1]``..``u[m]``
    outputs     ``w[1]``..``w[n]``, ``x[0]``..``x[M]`` (or ``x[i,j]``), ``y`` (or
                ``y[i]``), ``x_inf``, ``eta`` (hyperbolic), then the plant's extra outputs
Controller FMU
    inputs      the plant's ``w[...]`` and ``x[...]`` (same names)
    output      ``u`` / ``u[i]``
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Layout", "layout_from_plant", "module_name", "class_name", "sanitize"]


@dataclass(frozen=True)
class Layout:
    """Build-time start values of one example's FMUs at sample count M.

    ``outputs`` holds the plant outputs at t = 0 for the default parameters
    (:meth:`~sbcontrol_core.base.PlantOutputs.to_data`: the start values of the plant
    outputs and of the inputs of the same names), ``u_start`` the controller's first
    input (the start of the plant's input ``u``).
    """

    outputs: dict
    u_start: tuple

    def to_dict(self):
        return asdict(self)


def layout_from_plant(plant, M, controller):
    """The layout of an example's FMUs from its core objects.

    Parameters
    ----------
    plant : Plant
        Sampled with ``M``: its outputs are the start values of the plant outputs and of
        the inputs of the same names.
    M : int
    controller : Controller
        ``control(t, w, x)`` on those outputs is the start value of ``u``.

    Returns
    -------
    Layout
    """
    out = plant.outputs(M)
    u0 = np.atleast_1d(controller.control(plant.t, np.asarray(out["w"], float),
                                          np.asarray(out["x"], float)))
    return Layout(outputs=out.to_data(), u_start=tuple(float(v) for v in u0))


def sanitize(name):
    """Example name -> identifier fragment (``thesis-neumann`` -> ``thesis_neumann``)."""
    return "".join(c if c.isalnum() else "_" for c in name).strip("_").lower()


def module_name(example_name, kind, M):
    """Unique Python module name of one FMU's slave script.

    pythonfmu FMUs share one interpreter per process; two FMUs whose slave
    modules have the same name would silently get the first one's class (hence M in
    the name: FMUs of one example at two M may run in one process).
    """
    return f"sbcontrol_{sanitize(example_name)}_{kind}_m{int(M)}"


def class_name(example_name, role):
    """Model identifier, e.g. ``Csl2024Plant`` / ``ThesisNeumannController``."""
    parts = [p for p in sanitize(example_name).split("_") if p]
    return "".join(p[:1].upper() + p[1:] for p in parts) + role.capitalize()
