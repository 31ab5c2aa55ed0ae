"""The paper examples, each defined in one place as data plus functions.

``get_example(name)`` returns an :class:`Example`; ``EXAMPLES`` lists the names.
An example knows its tunable parameters (these become FMU parameters), how to
build its plant and its controller from them, default run settings and the
diagnostic columns of ``result.csv`` computed from the plant outputs.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..base import SbcontrolError

__all__ = ["Parameter", "Example", "get_example", "EXAMPLES", "resolve_parameters"]


@dataclass(frozen=True)
class Parameter:
    """A scalar or vector parameter a user tunes at load time.

    ``target`` says who reads it: ``"plant"``, ``"controller"`` or ``"both"``.
    A vector parameter of size s becomes the FMU parameters ``name[1..s]``.
    """

    name: str
    default: float | tuple
    description: str
    unit: str = "1"
    target: str = "both"
    lower: float = -np.inf
    upper: float = np.inf
    integer: bool = False

    @property
    def size(self):
        return len(self.default) if isinstance(self.default, tuple) else 0

    def validate(self, value):
        """Return the checked value (float, int or tuple); raise SbcontrolError."""
        vals = np.atleast_1d(np.asarray(value, dtype=float))
        if vals.shape != (max(self.size, 1),):
            raise SbcontrolError(
                f"parameter {self.name} must have {max(self.size, 1)} entries, got {value!r}")
        if not np.all(np.isfinite(vals)):
            raise SbcontrolError(f"parameter {self.name} must be finite, got {value!r}")
        if np.any(vals < self.lower) or np.any(vals > self.upper):
            raise SbcontrolError(
                f"parameter {self.name}={value!r} is out of range [{self.lower}, {self.upper}]")
        if self.integer:
            if np.any(vals != np.round(vals)):
                raise SbcontrolError(f"parameter {self.name} must be an integer, got {value!r}")
            vals = vals.astype(int)
            return tuple(int(v) for v in vals) if self.size else int(vals[0])
        return tuple(float(v) for v in vals) if self.size else float(vals[0])


@dataclass(frozen=True)
class Example:
    """One paper example.

    make_plant(params) -> Plant; make_controller(params, M) -> Controller;
    diagnostics(t, outputs, u, params) -> dict of the extra result columns
    (names in ``diagnostic_names``), computed from plant outputs only so that
    the in-process and the FMU closed loop report the same numbers.
    """

    name: str
    description: str
    parameters: tuple
    make_plant: Callable
    make_controller: Callable
    diagnostics: Callable
    diagnostic_names: tuple
    t_end: float = 5.0
    dt: float = 1e-3
    metadata: dict = field(default_factory=dict)

    def parameter(self, name):
        for p in self.parameters:
            if p.name == name:
                return p
        raise SbcontrolError(f"example {self.name} has no parameter {name!r}; "
                             f"known: {[p.name for p in self.parameters]}")


def resolve_parameters(example, overrides=None):
    """Defaults of ``example`` updated by ``overrides``, every value validated."""
    params = {p.name: p.validate(p.default) for p in example.parameters}
    for name, value in (overrides or {}).items():
        params[name] = example.parameter(name).validate(value)
    return params


# name -> module that defines EXAMPLE (imported lazily: numba compiles on first use)
_REGISTRY = {
    "csl2024": "sbcontrol_core.examples.csl2024",
    "thesis-neumann": "sbcontrol_core.examples.thesis_neumann",
    "parabolic-linear": "sbcontrol_core.examples.parabolic_linear",
    "parabolic-linear-neumann": "sbcontrol_core.examples.parabolic_linear",
    "automatica2023": "sbcontrol_core.examples.automatica2023",
}
EXAMPLES = tuple(_REGISTRY)


def get_example(name):
    """Return the :class:`Example` called ``name`` (see ``EXAMPLES``)."""
    try:
        module = _REGISTRY[name]
    except KeyError:
        raise SbcontrolError(f"unknown example {name!r}; choose one of {list(EXAMPLES)}") from None
    mod = importlib.import_module(module)
    return mod.EXAMPLES[name] if hasattr(mod, "EXAMPLES") else mod.EXAMPLE
