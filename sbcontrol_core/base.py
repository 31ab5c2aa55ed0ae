"""Contracts shared by every plant simulator and controller of sbcontrol.

A *plant* is a small stateful object in the spirit of scipy's ``OdeSolver``:
explicit state, ``step(u, dt)`` with the input held constant over the step
(zero-order hold), ``outputs(M)`` sampling what a sensor would see.  A
*controller* maps the sampled measurements of one sample instant to the input.
Neither ever reads a wall clock; both can snapshot and restore their whole
state (the FMU adapters rely on it for ``fmi2GetFMUstate``).

``Plant.outputs(M)`` returns a :class:`PlantOutputs`, the single source of the
order in which the outputs are flattened (FMU variables, result columns, state
vectors).  A plant that can be written as ``s' = F(s, u)`` (a semi-discretisation)
also implements :class:`ContinuousStatePlant`, the view FMI model exchange needs.

Errors: every rejected input raises :class:`SbcontrolError` (or a subclass) and
leaves the object unchanged; :class:`SbcontrolBug` marks a broken contract (a core
object returning the wrong shape); any other exception is a bug as well.
"""
from __future__ import annotations

import copy
import itertools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Plant",
    "ContinuousStatePlant",
    "Controller",
    "PlantOutputs",
    "OutputGroup",
    "SbcontrolError",
    "SbcontrolBug",
    "StepRejected",
    "System",
    "as_finite_vector",
    "check_finite",
    "check_positive",
    "check_sample_count",
    "check_substeps",
    "flush_tiny",
    "MAX_SUBSTEPS",
    "DEFAULT_M",
    "KERNEL_N",
    "vector_names",
    "variable_names",
    "entry_descriptions",
    "KernelError",
]


class SbcontrolError(ValueError):
    """Raised on bad input: wrong shapes, non-finite values, invalid parameters.

    The object that raised it is unchanged.  The FMU binding catches this type (and
    only this type) as a rejection; any other exception is reported as a bug.
    """


class SbcontrolBug(Exception):
    """A broken contract inside sbcontrol (e.g. a controller returning u of the wrong
    shape): a bug, never a rejected input.  The FMU binding logs it with its traceback
    and puts the instance in error; distinct from :class:`RuntimeError` so that a
    failure of Python itself and a contract check are told apart in the log."""


class KernelError(SbcontrolError):
    """A backstepping or observer kernel solve failed (no convergence, non-finite values):
    the numerical method, not the loop; the message names the equation and the grid."""


class StepRejected(SbcontrolError):
    """A plant refused a step (e.g. too large to be done in bounded work); state unchanged."""


KERNEL_N = 100              # default kernel grid N of the hyperbolic controllers and examples
DEFAULT_M = 30              # default sample count (z_j = j/M) of loops, FMUs, controllers
MAX_SUBSTEPS = 100_000      # bound on the work (and memory) of one plant step
_TINY = 1e-200              # |values| below this are zero: keeps hot paths out of subnormals


def check_substeps(n, dt, h):
    """Raise :class:`StepRejected` if a step of ``dt`` needs more than MAX_SUBSTEPS of ``h``.

    Parameters
    ----------
    n : int
        Number of sub-steps the step needs.
    dt, h : float
        Step and sub-step length (s); only used in the message.

    Raises
    ------
    StepRejected
        ``n > MAX_SUBSTEPS`` (100 000).
    """
    if n > MAX_SUBSTEPS:
        raise StepRejected(f"step dt={dt:g} needs {n} sub-steps of {h:g} (limit "
                           f"{MAX_SUBSTEPS}); take smaller communication steps")


def flush_tiny(arr):
    """Set entries with |x| < 1e-200 to zero in place (returns ``arr``).

    A decaying closed loop otherwise drifts into subnormal numbers (~1e-320 after a few
    hundred seconds), on which floating-point arithmetic is 10-30x slower.

    Parameters
    ----------
    arr : float ndarray
        Modified in place.

    Returns
    -------
    ndarray
        ``arr`` itself.
    """
    arr[np.abs(arr) < _TINY] = 0.0
    return arr


def vector_names(base, size, scalar_if_one=True):
    """Scalar names of a vector: ``base[1]``..``base[size]``, or ``base`` alone for size 1.

    Parameters
    ----------
    base : str
        Vector name.
    size : int
        Number of entries.
    scalar_if_one : bool
        Name a vector of size 1 ``base`` (not ``base[1]``).

    Returns
    -------
    list of str

    Examples
    --------
    >>> vector_names("u", 2), vector_names("u", 1), vector_names("w", 1, False)
    (['u[1]', 'u[2]'], ['u'], ['w[1]'])
    """
    if size == 1 and scalar_if_one:
        return [base]
    return [f"{base}[{i + 1}]" for i in range(size)]


def variable_names(base, shape, samples=False):
    """Scalar (FMI 2) names of a variable group of ``shape``, row-major.

    Parameters
    ----------
    base : str
        Group name.
    shape : tuple of int
        () for one scalar ``base``; (n,) for ``base[1]``..``base[n]``; (n, m) for
        ``base[i,j]``.
    samples : bool
        The last axis is the sample index j = 0..M of z_j = j/M (counted from 0);
        every other axis counts from 1.

    Returns
    -------
    list of str
        One name per entry, ``prod(shape)`` in all.

    Examples
    --------
    >>> variable_names("x", (2, 3), samples=True)[:4]
    ['x[1,0]', 'x[1,1]', 'x[1,2]', 'x[2,0]']
    """
    if not shape:
        return [base]
    axes = [range(n) if samples and k == len(shape) - 1 else range(1, n + 1)
            for k, n in enumerate(shape)]
    return [f"{base}[{','.join(map(str, idx))}]" for idx in itertools.product(*axes)]


def entry_descriptions(description, shape, samples=False, note=""):
    """Per-entry descriptions of a group of ``shape`` (see :func:`variable_names`): an
    entry on the sample axis names its z_j = j/M (and its component), plus ``note``.

    Parameters
    ----------
    description : str
        Text of the group.
    shape : tuple of int
        Shape of the group; with ``samples`` the last axis has M + 1 entries.
    samples : bool
        The last axis is the sample index j of z_j = j/M.
    note : str
        Appended to every description of a sampled entry.

    Returns
    -------
    list of str
        ``prod(shape)`` descriptions, row-major as :func:`variable_names`.

    Examples
    --------
    >>> entry_descriptions("PDE state", (3,), samples=True)
    ['PDE state at z = 0/2 = 0', 'PDE state at z = 1/2 = 0.5', 'PDE state at z = 2/2 = 1']
    """
    size = int(np.prod(shape, dtype=int))
    if not samples:
        return [description] * size
    M = shape[-1] - 1
    n = size // (M + 1)
    return [f"{description} at z = {j}/{M} = {j / M:.6g}"
            + (f", component {i + 1}" if n > 1 else "") + note
            for i in range(n) for j in range(M + 1)]


@dataclass(frozen=True)
class OutputGroup:
    """One group of :meth:`PlantOutputs.groups`: an FMU variable (FMI 3 array of
    ``shape``) or its scalar FMI 2 variables ``names``.

    Attributes
    ----------
    name : str
        Group name (``"w"``, ``"x"``, ``"y"``, ``"x_inf"``, ``"eta"`` or an extra output).
    values : ndarray
        Values, of shape :attr:`shape`.
    names : tuple of str
        Scalar FMI 2 names, one per entry (row-major).
    samples : bool
        The last axis is the sample index j of z_j = j/M.
    description : str
        Text of the FMU variable.
    """

    name: str
    values: np.ndarray        # of shape ``shape``
    names: tuple
    samples: bool             # the last axis is the sample index j of z_j = j/M
    description: str

    @property
    def shape(self) -> tuple:
        """Shape of :attr:`values`."""
        return tuple(np.shape(self.values))


@dataclass
class PlantOutputs:
    """What the sensors of a plant see at one instant.

    Attributes
    ----------
    w : (n_w,) ODE state.
    x : (n_x, M + 1) PDE state sampled at z_j = j / M, j = 0..M.
    y : (n_y,) boundary values the ODE sees (e.g. d/dz x(0, t), x_-(0, t)).
    x_inf : float, sup_z |x(z, t)| over all components on the plant's own fine
        representation.
    eta : (n_eta,) collocated measurement (hyperbolic: x_+(1, t)); empty if none.
    extra : dict
        Further outputs of a plant, name -> float or (n,) array (e.g. an energy); each
        becomes one more FMU output and reaches the example's diagnostics as
        ``out["name"]``.

    :meth:`groups` is the one source of the order ``w, x (row-major), y, x_inf, eta,
    extra...`` and of the FMI variable names: :meth:`vector` flattens in that order,
    :meth:`names` gives the matching names and :meth:`from_groups` inverts both.  The
    controller inputs are the groups ``w`` and ``x``.  Item access ``out["w"]`` works
    for every group.
    """

    w: np.ndarray
    x: np.ndarray
    y: np.ndarray
    x_inf: float
    eta: np.ndarray = field(default_factory=lambda: np.zeros(0))
    extra: dict = field(default_factory=dict)

    GROUPS = ("w", "x", "y", "x_inf", "eta")
    UNIT_OF = {"x_inf": "x"}     # a group without a unit of its own takes this one's
    DESCRIPTIONS = {"w": "ODE state w(t)", "x": "PDE state x(z, t)",
                    "y": "boundary value of the PDE seen by the ODE",
                    "x_inf": "sup-norm sup_z |x(z, t)| of the PDE state (plant's fine "
                             "representation)",
                    "eta": "measurement eta(t) = x_+(1, t)"}

    def __getitem__(self, key):
        if key in self.GROUPS:
            return getattr(self, key)
        if key in self.extra:
            return self.extra[key]
        raise KeyError(key)

    def __contains__(self, key):
        if key == "eta":
            return np.size(self.eta) > 0
        return key in self.GROUPS or key in self.extra

    @property
    def M(self) -> int:
        """Sample count: ``x`` has M + 1 columns."""
        return int(np.shape(self.x)[1]) - 1

    def groups(self, descriptions=None) -> list:
        """The output groups in their one order, as :class:`OutputGroup`.

        ``w`` is always indexed (``w[1]``), ``x`` by component and sample (``x[j]`` for
        one component, else ``x[i,j]``), ``y``, ``eta`` and the extra outputs are scalar
        when of size 1 (FMI 3 keeps ``y`` and ``eta`` as arrays), ``x_inf`` is a scalar;
        ``eta`` is left out when empty.  ``descriptions`` (name -> text) describes the
        extra outputs (default: ``"plant output <name>"``).

        Parameters
        ----------
        descriptions : dict, optional
            Extra output name -> description; the descriptions of the five standard
            groups cannot be overridden.

        Returns
        -------
        list of OutputGroup

        Examples
        --------
        >>> out = PlantOutputs(w=np.zeros(2), x=np.zeros((1, 3)), y=np.zeros(1), x_inf=0.0)
        >>> [(g.name, g.names) for g in out.groups()][:2]
        [('w', ('w[1]', 'w[2]')), ('x', ('x[0]', 'x[1]', 'x[2]'))]
        """
        descriptions = dict(descriptions or {}, **self.DESCRIPTIONS)
        groups = []
        for name, v, kind in self._group_values():
            if kind == "array" and v.size == 1:
                names = [name]
            else:
                names = variable_names(name, v.shape, samples=kind == "samples")
            groups.append(OutputGroup(name, v, tuple(names), kind == "samples",
                                      descriptions.get(name, f"plant output {name}")))
        return groups

    def _group_values(self) -> list:
        """(name, values, kind) of :meth:`groups`, without names and descriptions."""
        x = np.asarray(self.x, dtype=float)
        xv = x[0] if x.shape[0] == 1 else x
        out = [("w", np.ravel(self.w).astype(float), "indexed"), ("x", xv, "samples"),
               ("y", np.ravel(self.y).astype(float), "array"),
               ("x_inf", np.asarray(float(self.x_inf)), "scalar")]
        if np.size(self.eta):
            out.append(("eta", np.ravel(self.eta).astype(float), "array"))
        for name, value in self.extra.items():
            v = np.asarray(value, dtype=float)
            out.append((name, v if v.ndim == 0 else v.ravel(), "array"))
        return out

    def vector(self) -> np.ndarray:
        """All outputs as one vector in the order of :meth:`groups` (every step of a plant
        FMU: no names built, no copies but the result).

        Returns
        -------
        (n_out,) float ndarray
            ``n_out = len(self.names())``.
        """
        parts = [np.asarray(self.w, dtype=float).ravel(), np.asarray(self.x, dtype=float).ravel(),
                 np.asarray(self.y, dtype=float).ravel(), (float(self.x_inf),)]
        if np.size(self.eta):
            parts.append(np.asarray(self.eta, dtype=float).ravel())
        parts += [np.asarray(v, dtype=float).ravel() for v in self.extra.values()]
        return np.concatenate(parts)

    def names(self) -> list:
        """FMI variable names of :meth:`vector`, entry by entry.

        Returns
        -------
        list of str
        """
        return [n for g in self.groups() for n in g.names]

    @classmethod
    def from_groups(cls, values, M=None) -> "PlantOutputs":
        """Inverse of :meth:`groups`: ``values`` maps each group name to its values,
        ``M`` the sample count of a flat ``x`` (default: ``x`` is (M + 1,) for one
        component or (n_x, M + 1)); missing ``w`` and ``eta`` are empty.

        Parameters
        ----------
        values : mapping
            Group name -> values (arrays, lists or floats); names other than the five
            standard groups become :attr:`extra` outputs.
        M : int, optional
            Sample count, to reshape a flat ``x`` of n_x (M + 1) entries.

        Returns
        -------
        PlantOutputs
            With copies of the values.

        Raises
        ------
        SbcontrolError
            ``values`` lacks ``x``, ``y`` or ``x_inf``.
        """
        values = dict(values)
        try:
            x, y, x_inf = (np.asarray(values.pop(k), dtype=float) for k in ("x", "y", "x_inf"))
        except KeyError as exc:
            raise SbcontrolError(f"plant outputs lack the group {exc}") from None
        # an empty group has no FMU variable: w without an ODE (n_w = 0), eta
        w, eta = (np.ravel(np.asarray(values.pop(k, np.zeros(0)), dtype=float))
                  for k in ("w", "eta"))
        extra = {k: (float(np.ravel(v)[0]) if np.size(v) == 1 else np.ravel(np.asarray(v, float)))
                 for k, v in values.items()}
        x = x.reshape(-1, x.shape[-1] if M is None else int(M) + 1)
        return cls(w=np.ravel(w).copy(), x=x.copy(), y=np.ravel(y).copy(),
                   x_inf=float(np.ravel(x_inf)[0]), eta=eta.copy(), extra=extra)

    def to_data(self) -> dict:
        """Plain data (name -> list or float) for :meth:`from_groups`, e.g. to write the
        start values of an FMU into its generated source.

        Returns
        -------
        dict
            Group name -> float (scalar group) or nested list (array group).
        """
        return {g.name: (float(g.values) if g.values.ndim == 0 else g.values.tolist())
                for g in self.groups()}


def check_finite(name, value):
    """Return ``value`` as float array, raising if any entry is NaN or inf.

    Parameters
    ----------
    name : str
        Name used in the message.
    value : array_like
        Converted with ``np.asarray(value, dtype=float)`` (a non-numeric value raises
        numpy's TypeError or ValueError).

    Returns
    -------
    float ndarray

    Raises
    ------
    SbcontrolError
        An entry is NaN or inf.
    """
    arr = np.asarray(value, dtype=float)
    if not is_finite_array(arr):
        raise SbcontrolError(f"{name} contains non-finite values (NaN or inf): {arr!r}")
    return arr


def is_finite_array(arr):
    """Whether every entry of the float array ``arr`` is finite.

    The hot paths check a few values (u, w, eta) at every step: for up to 16 entries this
    loops in Python (~0.4 us), which beats numpy's ufunc + reduction (~3 us); larger
    arrays go through numpy.

    Parameters
    ----------
    arr : float ndarray

    Returns
    -------
    bool
    """
    if arr.size <= 16:
        return all(map(math.isfinite, arr.ravel().tolist()))
    return bool(np.isfinite(arr).all())


def as_finite_vector(name, value, size=None):
    """Return ``value`` as a finite 1-D float array of length ``size``.

    Parameters
    ----------
    name : str
        Name used in the messages.
    value : scalar or array_like
        A scalar becomes a vector of length 1.
    size : int, optional
        Required length (default: any).

    Returns
    -------
    (size,) float ndarray

    Raises
    ------
    SbcontrolError
        ``value`` is not numeric, not 1-D, not of length ``size`` or not finite.

    Examples
    --------
    >>> as_finite_vector("u", 2.0)
    array([2.])
    """
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError) as exc:
        raise SbcontrolError(f"{name} must be numeric, got {value!r}") from exc
    if arr.ndim != 1:
        raise SbcontrolError(f"{name} must be a vector, got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise SbcontrolError(f"{name} must have length {size}, got shape {arr.shape}")
    return check_finite(name, arr)


def check_positive(name, value):
    """Return ``value`` as float, raising unless it is finite and > 0.

    Parameters
    ----------
    name : str
        Name used in the messages.
    value : float

    Returns
    -------
    float

    Raises
    ------
    SbcontrolError
        ``value`` is not a number, not finite or not > 0.
    """
    try:
        val = float(value)
    except (TypeError, ValueError) as exc:
        raise SbcontrolError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(val) or val <= 0.0:
        raise SbcontrolError(f"{name} must be finite and positive, got {value!r}")
    return val


class _Snapshot:
    """Whole-state snapshot support: every attribute named in ``_state_attrs``."""

    _state_attrs: tuple = ()

    def get_state(self):
        """Return a deep copy of the complete mutable state.

        Returns
        -------
        dict
            Attribute name -> deep copy, for every name in ``_state_attrs`` (picklable).
        """
        return {name: copy.deepcopy(getattr(self, name)) for name in self._state_attrs}

    def set_state(self, state):
        """Restore a state returned by :meth:`get_state` (checked first: same keys, types,
        array dtypes and shapes; a mismatch raises and changes nothing).

        Parameters
        ----------
        state : dict
            As returned by :meth:`get_state` of an object of the same configuration;
            deep-copied in.

        Raises
        ------
        SbcontrolError
            ``state`` does not match this object (see :func:`state.check_object_state`).
        """
        from .state import check_object_state
        check_object_state(self, state)
        for name in self._state_attrs:
            setattr(self, name, copy.deepcopy(state[name]))


def check_sample_count(M, minimum=1):
    """Return ``M`` as int, raising unless it is an integer >= ``minimum``.

    Parameters
    ----------
    M : int
        Sample count (samples at z_j = j/M, j = 0..M); a float equal to an integer is
        accepted.
    minimum : int

    Returns
    -------
    int

    Raises
    ------
    SbcontrolError
        ``M`` is not an integer or is below ``minimum``.
    """
    try:
        m = int(M)
    except (TypeError, ValueError) as exc:
        raise SbcontrolError(f"M must be an integer, got {M!r}") from exc
    if m != M or m < minimum:
        raise SbcontrolError(f"M must be an integer >= {minimum}, got {M!r}")
    return m


class Plant(_Snapshot, ABC):
    """A PDE-ODE plant simulator with explicit state.

    Constructed as ``Plant(system, w0, x0, ...)``; the system is ``self.system``.

    Attributes
    ----------
    system : the system description
    t : float
        Current simulation time (s).
    n_u, n_w, n_x, n_y : int
        Number of inputs, ODE states, PDE components and ODE boundary values.
    """

    system: object
    t: float
    n_u: int
    n_w: int
    n_x: int
    n_y: int
    #: highest order p of input derivatives ``step(u, dt, derivatives)`` accepts (the
    #: input is then the polynomial u + sum_m u^(m) s^m / m! over the step, as FMI 2's
    #: fmi2SetRealInputDerivatives); 0: the input is held constant
    max_input_derivative_order: int = 0

    @abstractmethod
    def step(self, u, dt: float) -> None:
        """Advance by ``dt`` > 0 with the input ``u`` held constant.

        Parameters
        ----------
        u : (n_u,) array_like
            Input over the step.
        dt : float
            Step length (s), > 0.

        Raises
        ------
        SbcontrolError
            Rejected input or step (:class:`StepRejected`); the state is unchanged.
        """

    @abstractmethod
    def outputs(self, M: int) -> PlantOutputs:
        """Sampled outputs at z_j = j / M.

        Parameters
        ----------
        M : int
            Sample count (>= 1).

        Returns
        -------
        PlantOutputs
            ``x`` of shape (n_x, M + 1).
        """

    @abstractmethod
    def reset(self) -> None:
        """Return to the initial state given at construction."""


class ContinuousStatePlant(ABC):
    """Continuous-state view ``s' = F(s, u)`` of a plant (FMI model exchange).

    ``outputs(M)`` of the plant follow the state and input last given to
    :meth:`set_continuous_state`.
    """

    @abstractmethod
    def continuous_state(self) -> np.ndarray:
        """Current continuous state s.

        Returns
        -------
        (n_s,) float ndarray
        """

    @abstractmethod
    def set_continuous_state(self, s, u) -> None:
        """Set the continuous state and the input.

        Parameters
        ----------
        s : (n_s,) array_like
            Continuous state.
        u : (n_u,) array_like
            Input.
        """

    @abstractmethod
    def state_derivative(self, u) -> np.ndarray:
        """F(s, u) at the current state s.

        Parameters
        ----------
        u : (n_u,) array_like
            Input.

        Returns
        -------
        (n_s,) float ndarray
        """


@runtime_checkable
class System(Protocol):
    """What every system description offers its users: sizes, labels and units.

    Attributes
    ----------
    n_u, n_w, n_x : int
        Number of inputs, ODE states and PDE components (the x samples have shape
        (n_x, M + 1)).
    x_labels : tuple of str
        Symbol of each PDE component, n_x entries, TeX without the dollars (``x``;
        ``x_{-,1}``, ..., ``x_{+,1}``, ... for a hyperbolic system); figures and tables
        use them.  Units are the example's (``Example.units``): one system serves
        examples of different physical scaling.
    """

    n_u: int
    n_w: int
    n_x: int
    x_labels: tuple


class Controller(_Snapshot, ABC):
    """A sampled state-feedback controller.

    Constructed as ``Controller(system, kappa, M, kernel=None, ...)`` with the ODE
    feedback ``kappa(t, w)``; the backstepping kernel is built from the system when
    not given.  ``control(t, w, x)`` is evaluated once per sample instant from the
    ODE state ``w`` (n_w,) and the PDE samples ``x`` (n_x, M + 1) at z_j = j / M,
    and returns the input (n_u,) to be held until the next sample (zero-order hold).

    Attributes
    ----------
    M, n_u : int
        Sample count and number of inputs.
    hold_order : int
        Degree p of the input polynomial over a sample (:meth:`control_hold`); 0: u is
        held constant (the default).
    max_hold_order : int
        Highest ``hold_order`` the class supports (0: none); the FMU of a controller
        with ``max_hold_order > 0`` declares output derivatives.
    """

    M: int
    n_u: int
    hold_order: int = 0
    max_hold_order: int = 0

    @abstractmethod
    def control(self, t: float, w, x) -> np.ndarray:
        """Return the input for the measurements at time ``t``.

        Parameters
        ----------
        t : float
            Sample instant (s).
        w : (n_w,) array_like
            ODE state.
        x : (n_x, M + 1) array_like
            PDE samples at z_j = j/M.

        Returns
        -------
        (n_u,) float ndarray
            Input held until the next sample.

        Raises
        ------
        SbcontrolError
            Rejected measurements (the core controllers check shapes and finiteness; the
            parabolic one also rejects a non-finite result).
        """

    def control_hold(self, t: float, w, x, dt: float) -> np.ndarray:
        """u(t_k) and its derivatives u', .., u^(p) at t_k of the input polynomial over
        [t_k, t_k + dt], shape (1 + hold_order,) (n_u = 1).

        Parameters
        ----------
        t : float
            Sample instant t_k (s).
        w : (n_w,) array_like
            ODE state.
        x : (n_x, M + 1) array_like
            PDE samples at z_j = j/M.
        dt : float
            Sample period (s).

        Returns
        -------
        (1 + hold_order,) float ndarray

        Raises
        ------
        SbcontrolError
            The controller has no input polynomial (``hold_order`` 0).
        """
        raise SbcontrolError(f"{type(self).__name__} has no input polynomial (hold_order 0)")

    def estimates(self) -> dict | None:
        """Estimates of an observer-based controller after the last :meth:`control`
        (handed to the example's diagnostics), or None (the default: no observer).

        Returns
        -------
        dict or None
            Estimate name -> array.
        """
        return None

    def reset(self) -> None:
        """Forget any internal state (static controllers have none)."""
