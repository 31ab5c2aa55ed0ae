"""The paper examples, each defined in one file as data plus functions.

An example module of this package ends with ``EXAMPLE = register(Example(...))``
(or a builder: ``parabolic_example`` of ``_parabolic.py``, ``hyperbolic_example`` of
``_hyperbolic.py``);
every module here whose name does not start with ``_`` is discovered on the first
call of :func:`get_example` / :func:`example_names`.  A module elsewhere (a user's
or a test's) registers its examples simply by being imported.

An example knows its tunable parameters (these become FMU parameters), how to
build its plant and its controller from them, default run settings, the
diagnostic columns of ``result.csv`` computed from the plant outputs, and its FMUs
(:meth:`Example.role`: every FMU is an :class:`FmuRole`; the plant and the
controller are made by :func:`plant_role` / :func:`controller_role` unless the
example declares its own in ``fmu_roles``).
"""
from __future__ import annotations

import importlib
import pkgutil
import sys
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping

import numpy as np

from ..base import DEFAULT_M, PlantOutputs, SbcontrolError, entry_descriptions, variable_names

__all__ = ["Parameter", "Port", "FmuRole", "Diagnostic", "Example", "register", "get_example",
           "example_names", "resolve_parameters", "plant_parameters", "plant_role",
           "controller_role", "DEFAULT_ROLES"]

DEFAULT_ROLES = ("plant", "controller")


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

    Parameters
    ----------
    name : str
    default : float or tuple of float
        A tuple makes a vector parameter of that size.
    description : str
    unit : str
        Unit of the value (``"1"``: dimensionless).
    target : {"both", "plant", "controller", "in-process"}
    lower, upper : float
        Inclusive bounds of every entry.
    integer : bool
        The value is an integer (validated to int).
    choices : tuple of str
        Names of the integer values 0, 1, ...
    physical : bool
    step : {"", "free", "multiple", "equal"}

    Examples
    --------
    >>> p = Parameter("feedback", 0, "kind of feedback", integer=True, choices=("state", "output"))
    >>> p.validate("output"), p.names()
    (1, ['feedback'])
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
        """Vector size s, or 0 for a scalar parameter."""
        return len(self.default) if isinstance(self.default, tuple) else 0

    def names(self) -> list:
        """FMU variable names: ``name``, or ``name[1]``..``name[s]`` of a vector.

        Returns
        -------
        list of str
        """
        return variable_names(self.name, (self.size,) if self.size else ())

    def validate(self, value):
        """Return the checked value.

        Parameters
        ----------
        value : float, int, str or sequence
            A str must be one of ``choices`` (replaced by its index).

        Returns
        -------
        float, int or tuple
            int for an ``integer`` parameter; a tuple (of float or int) for a vector.

        Raises
        ------
        SbcontrolError
            Unknown choice, wrong number of entries, not finite, outside
            [lower, upper], or not an integer where one is required.
        """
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
    to (``"w[1]"``, ``"y"``), drawn dashed in its colour on top of it.  ``headline``
    marks the example's own error (:attr:`Example.error_columns`) when it is not the first
    error declared.

    Parameters
    ----------
    name : str
        Column name (one of the example's ``diagnostic_names``).
    label : str
    unit : str
    kind : {"error", "estimate", "signal"}
    reference_of : str
    description : str
    headline : bool

    Raises
    ------
    SbcontrolError
        Unknown ``kind``.
    """

    name: str
    label: str
    unit: str = "1"
    kind: str = "error"
    reference_of: str = ""
    description: str = ""
    headline: bool = False

    def __post_init__(self):
        if self.kind not in ("error", "estimate", "signal"):
            raise SbcontrolError(f"diagnostic {self.name}: kind must be error, estimate or "
                                 f"signal, got {self.kind!r}")


@dataclass(frozen=True)
class Port:
    """One input or output group of an FMU role declared by :class:`FmuRole`.

    ``size`` 0: one scalar variable ``name``; s > 0: ``name[1]``..``name[s]``.  An
    explicit ``shape`` overrides ``size``: a tuple of int, where None is the sample
    axis of M + 1 entries (z_j = j/M, indexed from 0, last axis only): ``(None,)`` gives
    ``name[0]``..``name[M]``, ``(n, None)`` gives ``name[i,j]``, i = 1..n, j = 0..M.

    Parameters
    ----------
    name, description : str
    size : int
    shape : tuple of (int or None), optional
    unit : str
    start : float or tuple of float
        Start value(s) of the FMU variables.

    Examples
    --------
    >>> Port("x", "measured PDE state", shape=(2, None)).names(2)
    ['x[1,0]', 'x[1,1]', 'x[1,2]', 'x[2,0]', 'x[2,1]', 'x[2,2]']
    """

    name: str
    description: str
    size: int = 0
    shape: tuple | None = None
    unit: str = "1"
    start: tuple | float = 0.0

    @property
    def samples(self) -> bool:
        """The last axis is the sample axis z_j = j/M."""
        return bool(self.shape) and self.shape[-1] is None

    def dims(self, M):
        """Shape of the values at sample count M: (), (size,) or the resolved ``shape``.

        Parameters
        ----------
        M : int
            Sample count (the sample axis has M + 1 entries).

        Returns
        -------
        tuple of int
        """
        if self.shape is not None:
            return tuple(int(M) + 1 if n is None else int(n) for n in self.shape)
        return (self.size,) if self.size else ()

    def names(self, M) -> list:
        """FMI 2 scalar names at sample count M (:func:`~sbcontrol_core.base.variable_names`).

        Parameters
        ----------
        M : int

        Returns
        -------
        list of str
        """
        return variable_names(self.name, self.dims(M), self.samples)

    def descriptions(self, M, note="") -> list:
        """Per-entry descriptions (:func:`~sbcontrol_core.base.entry_descriptions`).

        Parameters
        ----------
        M : int
        note : str
            Appended to the description of every sample.

        Returns
        -------
        list of str
        """
        return entry_descriptions(self.description, self.dims(M), self.samples, note)


@dataclass(frozen=True)
class FmuRole:
    """One FMU of an example: its ports and how they map to core calls (no FMI here).

    ``make(params, M)`` builds the core object (``get_state``/``set_state`` for FMU
    states).  A *stepped* role (``step`` given, e.g. a plant) is advanced by
    ``step(core, t, dt, inputs)`` over each communication step with its inputs held
    (``inputs``: dict port name -> array; ``derivatives=`` (p, size) array of the
    ``derivatives`` port when the master set input derivatives), and exposes the
    standard plant outputs (``plant_outputs``) and/or the outputs of
    ``evaluate(core, t, inputs, params)``.  A *sampled* role (``step`` None, e.g. a
    controller or a signal source) computes its outputs ``evaluate(core, t_k, inputs,
    params) -> {port name: values}`` from the inputs at the communication point t_k and
    holds them over the step (sample and hold); see :mod:`fmus.binding`.

    Parameters
    ----------
    name : str
        Role name, also the FMU file suffix (``<example>_<name>.fmu``); "plant" and
        "controller" replace the default roles, any other name adds an FMU.
    inputs, outputs : tuple of Port
    make, evaluate, step : callable
    plant_outputs : bool
        Also the plant output groups of :meth:`PlantOutputs.groups` from
        ``core.outputs(M)``.
    parameters : tuple of str, optional
        Names of the example parameters this FMU reads (default: by ``Parameter.target``;
        a role other than plant/controller reads the ``"both"`` ones).
    estimates : callable, optional
        Controller role: ``estimates(outputs, M) -> dict`` maps its output values (dict
        port name -> flat array) to the ``estimates`` the example's diagnostics take (the
        dict an observer-based core controller's ``estimates()`` returns in-process).
    derivatives : str, optional
        The port with derivatives: the input of a stepped role that accepts an input
        polynomial (FMI 2 input derivatives), the output of a sampled role that provides
        one (output derivatives; ``evaluate`` then returns them under the key
        ``"derivatives"``, shape (p, size)).
    derivative_order : callable, optional
        ``derivative_order(core) -> int``: highest derivative order the core supports.
    resample : bool
        Sampled role: evaluate anew at every communication point (default: a core with
        memory, e.g. an observer, or a signal source); False: only when the inputs were
        set (a memoryless law of the sampled measurements, as the default controller:
        its outputs stay held while no new sample arrives).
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
    derivatives: str | None = None
    derivative_order: Callable | None = None
    resample: bool = True

    @property
    def stepped(self) -> bool:
        """Advanced by ``step`` (a plant), else sampled (a controller, a source)."""
        return self.step is not None

    def parameter_names(self, example) -> tuple:
        """Names of the parameters of ``example`` this FMU reads.

        Parameters
        ----------
        example : Example

        Returns
        -------
        tuple of str
            ``parameters`` if given, else those with target ``"both"`` or this role's
            name (plant/controller; any other role: ``"both"`` only).
        """
        if self.parameters is not None:
            return tuple(self.parameters)
        target = self.name if self.name in DEFAULT_ROLES else "both"
        return tuple(p.name for p in example.parameters if p.target in (target, "both"))


def _plant_step(plant, t, dt, inputs, derivatives=None):
    """The default plant role: ``plant.step(u, dt)`` with u held, or the input
    polynomial ``u + sum_m u^(m) s^m / m!`` over the step."""
    u = np.atleast_1d(inputs["u"]).astype(float)
    if derivatives is None:
        plant.step(u, dt)
    else:
        plant.step(u, dt, derivatives[:, 0] if derivatives.shape[1] == 1 else derivatives)


def _control(controller, t, inputs, params):
    """The default controller role: u_k = control(t_k, w, x), or u_k and the
    derivatives of the input polynomial over ``hold_dt`` (``control_hold``)."""
    w = np.asarray(inputs["w"], dtype=float).ravel()
    x = np.asarray(inputs["x"], dtype=float).reshape(-1, controller.M + 1)
    if controller.hold_order:
        d = np.asarray(controller.control_hold(t, w, x, params["hold_dt"]), dtype=float)
        return {"u": d[:1], "derivatives": d[1:, None]}
    return {"u": np.asarray(controller.control(t, w, x), dtype=float).ravel()}


def _u_port(example, layout, description):
    n_u = len(layout["u_start"])
    return Port("u", description, size=0 if n_u == 1 else n_u,
                unit=example.units.get("u", "1"), start=tuple(layout["u_start"]))


def plant_role(example, layout=None) -> FmuRole:
    """The default plant FMU of ``example``: input ``u``, the outputs of
    :meth:`PlantOutputs.groups`; ``doStep`` = ``plant.step(u, dt)`` (or with the input
    polynomial when the plant accepts one).  ``layout`` (see
    :func:`fmus.naming.layout_from_plant`) sizes the ports; without it the role has
    none (enough for its name, parameters and kind).

    Parameters
    ----------
    example : Example
    layout : dict, optional
        Needs ``"u_start"`` (start value of u, (n_u,)).

    Returns
    -------
    FmuRole
    """
    inputs = () if layout is None else (_u_port(
        example, layout, "boundary input u(t), held constant over each communication step "
                         "(zero-order hold) unless input derivatives are set"),)
    return FmuRole("plant", inputs=inputs, plant_outputs=True,
                   make=lambda params, M: example.make_plant(params), step=_plant_step,
                   derivatives="u",
                   derivative_order=lambda plant: plant.max_input_derivative_order)


def controller_role(example, layout=None) -> FmuRole:
    """The default controller FMU of ``example``: inputs ``w``, ``x`` (the plant
    outputs of the same names), output ``u`` = control(t_k, w, x) sampled at the
    communication points and held (with output derivatives when the controller has
    an input polynomial, ``max_hold_order`` > 0).

    Parameters
    ----------
    example : Example
    layout : dict, optional
        Needs ``"outputs"`` (plant output groups for :meth:`PlantOutputs.from_groups`)
        and ``"u_start"``; without it the role has no ports.

    Returns
    -------
    FmuRole
    """
    ports = ((), ())
    if layout is not None:
        out = {g.name: g for g in PlantOutputs.from_groups(layout["outputs"]).groups()}
        ins = tuple(Port(n, "measured " + out[n].description,
                         shape=out[n].shape[:-1] + (None,) if out[n].samples else out[n].shape,
                         unit=example.units.get(n, "1")) for n in ("w", "x"))
        ports = (ins, (_u_port(example, layout, "control input u(t_k) = control(t_k, w, x) "
                                                "at the communication point t_k, held over "
                                                "the step"),))
    return FmuRole("controller", inputs=ports[0], outputs=ports[1],
                   make=example.make_controller, evaluate=_control, derivatives="u",
                   derivative_order=lambda controller: controller.max_hold_order,
                   resample=False)


_ROLE_FACTORIES = {"plant": plant_role, "controller": controller_role}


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
        signal-source FMU); the plant and controller it does not declare are the
        default ones (:func:`plant_role`, :func:`controller_role`).
    output_descriptions : mapping
        Descriptions of the plant's extra outputs (``PlantOutputs.extra``), by name.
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
    M: int = DEFAULT_M
    units: Mapping[str, str] = field(default_factory=dict)
    sample_note: str = ""
    bundle_data: Callable | None = None
    make_system: Callable | None = None
    make_kappa: Callable | None = None
    x0: Callable | None = None
    w_reference: Callable | None = None
    fmu_roles: tuple | None = None
    diagnostic_info: tuple = ()
    output_descriptions: Mapping[str, str] = field(default_factory=dict)
    module: str = ""

    def fmu_role(self, name: str):
        """The :class:`FmuRole` called ``name`` the example declares, or None.

        Parameters
        ----------
        name : str

        Returns
        -------
        FmuRole or None
            None also for the default plant and controller (see :meth:`role`).
        """
        for r in self.fmu_roles or ():
            if r.name == name:
                return r
        return None

    @property
    def error_columns(self) -> tuple:
        """The columns of the example's own error, the headline of a run (the summary,
        the sweeps): the diagnostics marked ``headline``, else the first declared
        ``kind="error"`` one with its siblings of the same name (``inv[1]``, ``inv[2]``);
        () when the example declares none.

        Returns
        -------
        tuple of str
        """
        errors = [d.name for d in self.diagnostic_info if d.kind == "error"]
        marked = tuple(d.name for d in self.diagnostic_info if d.headline)
        if marked or not errors:
            return marked
        stem = errors[0].partition("[")[0]
        return tuple(n for n in errors if n.partition("[")[0] == stem)

    @property
    def role_names(self) -> tuple:
        """Names of every FMU of the example: plant, controller, then declared others."""
        extra = [r.name for r in self.fmu_roles or () if r.name not in DEFAULT_ROLES]
        return DEFAULT_ROLES + tuple(extra)

    def role(self, name: str, layout=None) -> FmuRole:
        """The FMU role ``name``: declared in ``fmu_roles``, else the default plant or
        controller (sized by ``layout`` when given).

        Parameters
        ----------
        name : str
        layout : dict, optional
            See :func:`plant_role` and :func:`controller_role`.

        Returns
        -------
        FmuRole

        Raises
        ------
        SbcontrolError
            The example has no FMU role ``name``.
        """
        declared = self.fmu_role(name)
        if declared is not None:
            return declared
        if name not in _ROLE_FACTORIES:
            raise SbcontrolError(f"example {self.name} has no FMU role {name!r}; "
                                 f"known: {list(self.role_names)}")
        return _ROLE_FACTORIES[name](self, layout)

    def resolve_parameters(self, overrides: Mapping[str, Any] | None = None) -> dict:
        """The defaults updated by ``overrides``, every value validated.

        Parameters
        ----------
        overrides : mapping, optional
            Parameter name -> value (a str for a parameter with ``choices``).

        Returns
        -------
        dict
            Every parameter name -> validated value (see :meth:`Parameter.validate`).

        Raises
        ------
        SbcontrolError
            An unknown parameter name or a rejected value.
        """
        params = {p.name: p.validate(p.default) for p in self.parameters}
        for name, value in (overrides or {}).items():
            params[name] = self.parameter(name).validate(value)
        return params

    def plant_parameters(self, values: Mapping[str, Any],
                         plant_overrides: Mapping[str, Any] | None = None) -> dict:
        """The plant's parameter values: ``values`` with ``plant_overrides`` (physical or
        plant-only parameters, :attr:`Parameter.may_differ`) replaced, validated.

        Parameters
        ----------
        values : mapping
            Resolved parameters (of the controller).
        plant_overrides : mapping, optional
            Name -> plant's own value.

        Returns
        -------
        dict

        Raises
        ------
        SbcontrolError
            A parameter the plant cannot have on its own (read by the controller too and
            not physical), an unknown name or a rejected value.
        """
        out = dict(values)
        for name, value in (plant_overrides or {}).items():
            par = self.parameter(name)
            if not par.may_differ:
                own = [p.name for p in self.parameters if p.may_differ]
                raise SbcontrolError(
                    f"parameter {name} of {self.name} is not physical (read by "
                    f"{'the controller' if par.target == 'controller' else par.target}): the "
                    f"plant cannot have its own value; physical or plant-only: {own}")
            out[name] = par.validate(value)
        return out

    def parameter(self, name: str) -> Parameter:
        """The :class:`Parameter` called ``name``.

        Parameters
        ----------
        name : str

        Returns
        -------
        Parameter

        Raises
        ------
        SbcontrolError
            The example has no such parameter.
        """
        for p in self.parameters:
            if p.name == name:
                return p
        raise SbcontrolError(f"example {self.name} has no parameter {name!r}; "
                             f"known: {[p.name for p in self.parameters]}")


def resolve_parameters(example: Example, overrides: Mapping[str, Any] | None = None) -> dict:
    """Defaults of ``example`` updated by ``overrides``, every value validated
    (:meth:`Example.resolve_parameters`).

    Parameters
    ----------
    example : Example
    overrides : mapping, optional
        Parameter name -> value.

    Returns
    -------
    dict
        Every parameter name -> validated value.

    Raises
    ------
    SbcontrolError
        An unknown parameter name or a rejected value.

    Examples
    --------
    >>> values = resolve_parameters(get_example("csl2024"), {"k0": 2.0})
    >>> values["k0"]
    2.0
    """
    return example.resolve_parameters(overrides)


def plant_parameters(example: Example, values: Mapping[str, Any],
                     plant_overrides: Mapping[str, Any] | None = None) -> dict:
    """The plant's parameter values (:meth:`Example.plant_parameters`).

    Parameters
    ----------
    example : Example
    values : mapping
        Resolved parameters.
    plant_overrides : mapping, optional
        Name -> plant's own value of a physical or plant-only parameter.

    Returns
    -------
    dict

    Raises
    ------
    SbcontrolError
        A parameter that may not differ, an unknown name or a rejected value.
    """
    return example.plant_parameters(values, plant_overrides)


_REGISTRY: dict[str, Example] = {}
_discovered = False


def register(example: Example, module: str | None = None) -> Example:
    """Add ``example`` to the registry and return it (with ``module`` filled in).

    ``module`` defaults to the calling module, whose import re-creates the example in
    another process (the FMUs import it by this name).

    Parameters
    ----------
    example : Example
    module : str, optional
        Importable module name that registers ``example``.

    Returns
    -------
    Example
        A copy of ``example`` with ``module`` set (the registered object).

    Raises
    ------
    SbcontrolError
        An example of the same name is registered from another module.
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
    the others in registration order.

    Returns
    -------
    tuple of str
    """
    _discover()
    own = sorted(n for n, ex in _REGISTRY.items() if ex.module.startswith(__name__ + "."))
    return tuple(own) + tuple(n for n in _REGISTRY if n not in own)


def get_example(name: str, module: str | None = None) -> Example:
    """Return the registered :class:`Example` called ``name``.

    Parameters
    ----------
    name : str
        Example name (see :func:`example_names`).
    module : str, optional
        Import this module first (it registers the example), e.g. in an FMU.

    Returns
    -------
    Example

    Raises
    ------
    SbcontrolError
        No example of that name is registered.

    Examples
    --------
    >>> ex = get_example("csl2024")
    >>> ex.dt, ex.t_end, ex.role_names
    (0.001, 5.0, ('plant', 'controller'))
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
