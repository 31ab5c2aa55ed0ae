"""The paper examples, each defined in one file as data plus functions.

An example module of this package ends with ``EXAMPLE = register(Example(...))``
(or a builder such as :func:`~sbcontrol_core.examples.parabolic.parabolic_example`);
every module here whose name does not start with ``_`` is discovered on the first
call of :func:`get_example` / :func:`example_names`.  A module elsewhere (a user's
or a test's) registers its examples simply by being imported.

An example knows its tunable parameters (these become FMU parameters), how to
build its plant and its controller from them, default run settings and the
diagnostic columns of ``result.csv`` computed from the plant outputs.
"""
from __future__ import annotations

import importlib
import pkgutil
import sys
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping

import numpy as np

from ..base import SbcontrolError

__all__ = ["Parameter", "Port", "FmuRole", "Diagnostic", "Example", "register", "get_example",
           "example_names", "resolve_parameters", "plant_parameters"]


@dataclass(frozen=True)
class Parameter:
    """A scalar or vector parameter a user tunes at load time.

    ``target`` says who reads it: ``"plant"``, ``"controller"`` or ``"both"``;
    ``"in-process"``: only the in-process loop (no FMU parameter; the FMU loop rejects a
    non-default value).
    A vector parameter of size s becomes the FMU parameters ``name[1..s]``.
    ``choices`` names the values 0, 1, .. of an integer parameter (an enumeration): the
    name is accepted wherever the number is (e.g. ``--set feedback=state``).
    ``physical``: a property of the plant's physics (e.g. a reaction coefficient) that the
    controller's model merely assumes, so the plant's value may differ from the controller's
    (model error, :func:`plant_parameters`); parameters read by the plant only
    (``target="plant"``) may always differ.
    ``step`` marks an internal time step that the loop's sample time owns
    (:class:`~sbcontrol_core.sampling.Sampling`): ``"free"`` (any value works, unset: the
    sample time), ``"multiple"`` (an integer multiple of it) or ``"equal"`` (exactly it);
    ``default`` is then its value at the example's default sample time.
    """

    name: str
    default: float | tuple
    description: str
    unit: str = "1"
    target: str = "both"
    lower: float = -np.inf
    upper: float = np.inf
    integer: bool = False
    choices: tuple = ()
    physical: bool = False
    step: str = ""

    @property
    def may_differ(self):
        """True when the plant's value may differ from the controller's (see ``physical``)."""
        return self.physical or self.target == "plant"

    @property
    def size(self):
        return len(self.default) if isinstance(self.default, tuple) else 0

    def validate(self, value):
        """Return the checked value (float, int or tuple); raise SbcontrolError."""
        if isinstance(value, str):
            if value not in self.choices:
                raise SbcontrolError(f"parameter {self.name} must be a number"
                                     + (f" or one of {list(self.choices)}" if self.choices else "")
                                     + f", got {value!r}")
            value = self.choices.index(value)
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
class Diagnostic:
    """What a diagnostic column of ``result.csv`` is, for the figures and ``sbcontrol show``.

    ``label`` is math text without dollars (``r"\\varpi"``); ``kind``: ``"error"`` (drawn as
    |value| on a log axis: tracking errors, invariants, the target-system residual),
    ``"estimate"`` (an estimation error, log axis too) or ``"signal"`` (linear axis: an
    output or a reference); ``reference_of`` names the column a reference signal belongs
    to (``"w[1]"``, ``"y"``), drawn dashed in its colour on top of it.
    """

    name: str
    label: str
    unit: str = "1"
    kind: str = "error"
    reference_of: str = ""
    description: str = ""

    def __post_init__(self):
        if self.kind not in ("error", "estimate", "signal"):
            raise SbcontrolError(f"diagnostic {self.name}: kind must be error, estimate or "
                                 f"signal, got {self.kind!r}")


@dataclass(frozen=True)
class Port:
    """One input or output group of an FMU role declared by :class:`FmuRole`.

    ``size`` 0: one scalar variable ``name``; s > 0: ``name[1]``..``name[s]``;
    ``shape`` (n, m): ``name[i,j]``, i = 1..n, j = 0..m-1 (the x sample naming), with
    ``m`` = M + 1 when given as None.
    """

    name: str
    description: str
    size: int = 0
    shape: tuple | None = None
    unit: str = "1"
    start: tuple | float = 0.0

    def dims(self, M):
        """Shape of the values at sample count M: () , (size,) or (n, m)."""
        if self.shape is not None:
            n, m = self.shape
            return (int(n), int(M) + 1 if m is None else int(m))
        return (self.size,) if self.size else ()


@dataclass(frozen=True)
class FmuRole:
    """An FMU of an example whose interface differs from the default plant/controller one.

    Each FMU role maps its FMU variables to core calls, nothing else (no FMI here):

    ``make(params, M)`` builds the core object (``get_state``/``set_state`` for FMU
    states).  A *stepped* role (``step`` given, e.g. a plant) is advanced by
    ``step(core, t, dt, inputs)`` over each communication step with its inputs held
    (``inputs``: dict port name -> array), and exposes the standard plant outputs
    (``plant_outputs``) and/or ``evaluate(core, t, inputs)``.  A *sampled* role
    (``step`` None, e.g. a controller or a signal source) computes its outputs
    ``evaluate(core, t_k, inputs) -> {port name: values}`` from the inputs at the
    communication point t_k and holds them over the step (sample and hold); a
    re-evaluation at the same t_k (inputs changed after a read) starts again from the
    core state before the first evaluation at t_k.

    Parameters
    ----------
    name : str
        Role name, also the FMU file suffix (``<example>_<name>.fmu``); "plant" and
        "controller" replace the default roles, any other name adds an FMU.
    inputs, outputs : tuple of Port
    make, evaluate, step : callable
    plant_outputs : bool
        Also the default plant output groups w, x, y, x_inf, eta from ``core.outputs(M)``.
    parameters : tuple of str, optional
        Names of the example parameters this FMU reads (default: by ``Parameter.target``;
        a role other than plant/controller reads the ``"both"`` ones).
    estimates : callable, optional
        Controller role: ``estimates(outputs, M) -> dict`` maps its output values (dict
        port name -> flat array) to the ``estimates`` the example's diagnostics take (the
        dict an observer-based core controller's ``estimates()`` returns in-process).
    """

    name: str
    inputs: tuple = ()
    outputs: tuple = ()
    make: Callable | None = None
    evaluate: Callable | None = None
    step: Callable | None = None
    plant_outputs: bool = False
    parameters: tuple | None = None
    estimates: Callable | None = None

    def parameter_names(self, example) -> tuple:
        if self.parameters is not None:
            return tuple(self.parameters)
        target = self.name if self.name in ("plant", "controller") else "both"
        return tuple(p.name for p in example.parameters if p.target in (target, "both"))


@dataclass(frozen=True)
class Example:
    """One paper example.

    Parameters
    ----------
    name, description : str
    parameters : tuple of Parameter
        Everything a user tunes; the only place defaults live.
    make_plant : callable
        ``make_plant(params) -> Plant``.
    make_controller : callable
        ``make_controller(params, M) -> Controller`` seeing the PDE at z_j = j/M.
    diagnostics : callable
        ``diagnostics(t, outputs, u, params) -> dict`` of the extra result columns
        (names in ``diagnostic_names``), computed from plant outputs only so that the
        in-process and the FMU closed loop report the same numbers.
    diagnostic_names : tuple of str
    diagnostic_info : tuple of Diagnostic, optional
        What each diagnostic column is (label, unit, kind) for the figures.
    t_end, dt : float
        Default final time and sample period (s).
    M : int
        Default number of sample intervals z_j = j/M of the command line and the FMUs.
    units : mapping
        Unit per FMU output group (``"u"``, ``"w"``, ``"x"``, ``"y"``, ``"x_inf"``, ``"eta"``).
    sample_note : str
        Appended to the descriptions of the x samples (e.g. the sensor model).
    bundle_data : callable, optional
        ``bundle_data(core_dir, params)`` writes offline data (kernels) into the staged
        copy of ``sbcontrol_core`` of an FMU, so that loading it never recomputes them.
    make_system, make_kappa : callable, optional
        ``params -> system`` and ``params -> kappa`` for users and tests that assemble
        their own loops from an example's data.
    x0 : callable, optional
        Initial PDE profile z -> x(z, 0).
    w_reference : callable, optional
        ``w_reference(params)`` -> None (stabilise w = 0) or a callable t -> w_r(t), shape
        (n_w,): the planned ODE reference the loop tracks (figures, tracking error).
    fmu_roles : tuple of FmuRole, optional
        FMUs with their own interface (e.g. a controller reading measurements only and a
        signal-source FMU); None (default): the plant and controller FMUs of
        :mod:`fmus.naming`.
    module : str
        The module that registered the example (filled in by :func:`register`).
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
    M: int = 30
    units: Mapping[str, str] = field(default_factory=dict)
    sample_note: str = ""
    bundle_data: Callable | None = None
    make_system: Callable | None = None
    make_kappa: Callable | None = None
    x0: Callable | None = None
    w_reference: Callable | None = None
    fmu_roles: tuple | None = None
    diagnostic_info: tuple = ()
    module: str = ""

    def fmu_role(self, name: str):
        """The :class:`FmuRole` called ``name``, or None (default interface)."""
        for r in self.fmu_roles or ():
            if r.name == name:
                return r
        return None

    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise SbcontrolError(f"example {self.name} has no parameter {name!r}; "
                             f"known: {[p.name for p in self.parameters]}")


def resolve_parameters(example: Example, overrides: Mapping[str, Any] | None = None) -> dict:
    """Defaults of ``example`` updated by ``overrides``, every value validated."""
    params = {p.name: p.validate(p.default) for p in example.parameters}
    for name, value in (overrides or {}).items():
        params[name] = example.parameter(name).validate(value)
    return params


def plant_parameters(example: Example, values: Mapping[str, Any],
                     plant_overrides: Mapping[str, Any] | None = None) -> dict:
    """The plant's parameter values: the controller's ``values`` with ``plant_overrides``
    (physical or plant-only parameters, :attr:`Parameter.may_differ`) replaced, validated.

    Raises SbcontrolError for a parameter the plant cannot have on its own.
    """
    out = dict(values)
    for name, value in (plant_overrides or {}).items():
        par = example.parameter(name)
        if not par.may_differ:
            own = [p.name for p in example.parameters if p.may_differ]
            raise SbcontrolError(
                f"parameter {name} of {example.name} is not physical (read by "
                f"{'the controller' if par.target == 'controller' else par.target}): the plant "
                f"cannot have its own value; physical or plant-only: {own}")
        out[name] = par.validate(value)
    return out


_REGISTRY: dict[str, Example] = {}
_discovered = False


def register(example: Example, module: str | None = None) -> Example:
    """Add ``example`` to the registry and return it (with ``module`` filled in).

    ``module`` defaults to the calling module, whose import re-creates the example in
    another process (the FMUs import it by this name).
    """
    if module is None:
        module = sys._getframe(1).f_globals.get("__name__", "")
    example = replace(example, module=module)
    old = _REGISTRY.get(example.name)
    if old is not None and old.module != module:
        raise SbcontrolError(f"example {example.name!r} is registered twice "
                             f"({old.module} and {module})")
    _REGISTRY[example.name] = example
    return example


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    _discovered = True
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}")


def example_names() -> tuple:
    """Names of every registered example: the package's own first, sorted by name (not by
    import order: importing one example module early must not reorder the list), then
    the others in registration order."""
    _discover()
    own = sorted(n for n, ex in _REGISTRY.items() if ex.module.startswith(__name__ + "."))
    return tuple(own) + tuple(n for n in _REGISTRY if n not in own)


def get_example(name: str, module: str | None = None) -> Example:
    """Return the registered :class:`Example` called ``name``.

    ``module``: import this module first (it registers the example), e.g. in an FMU.
    """
    if module:
        importlib.import_module(module)
    if name not in _REGISTRY:
        _discover()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise SbcontrolError(f"unknown example {name!r}; choose one of "
                             f"{list(example_names())}") from None
