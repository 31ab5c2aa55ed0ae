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
leaves the object unchanged; any other exception is a bug.
"""
from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Plant",
    "ContinuousStatePlant",
    "Controller",
    "PlantOutputs",
    "SbcontrolError",
    "StepRejected",
    "as_finite_vector",
    "check_finite",
    "check_positive",
    "check_sample_count",
    "check_substeps",
    "flush_tiny",
    "MAX_SUBSTEPS",
    "vector_names",
]


class SbcontrolError(ValueError):
    """Raised on bad input: wrong shapes, non-finite values, invalid parameters.

    The object that raised it is unchanged.  The FMU binding catches this type (and
    only this type) as a rejection; any other exception is reported as a bug.
    """


class StepRejected(SbcontrolError):
    """A plant refused a step (e.g. too large to be done in bounded work); state unchanged."""


MAX_SUBSTEPS = 100_000      # bound on the work (and memory) of one plant step
_TINY = 1e-200              # |values| below this are zero: keeps hot paths out of subnormals


def check_substeps(n, dt, h):
    """Raise :class:`StepRejected` if a step of ``dt`` needs more than MAX_SUBSTEPS of ``h``."""
    if n > MAX_SUBSTEPS:
        raise StepRejected(f"step dt={dt:g} needs {n} sub-steps of {h:g} (limit "
                           f"{MAX_SUBSTEPS}); take smaller communication steps")


def flush_tiny(arr):
    """Set entries with |x| < 1e-200 to zero in place (returns ``arr``).

    A decaying closed loop otherwise drifts into subnormal numbers (~1e-320 after a few
    hundred seconds), on which floating-point arithmetic is 10-30x slower."""
    arr[np.abs(arr) < _TINY] = 0.0
    return arr


def vector_names(base, size, scalar_if_one=True):
    """``base`` for size 1 (if ``scalar_if_one``), else ``base[1]``..``base[size]``."""
    if size == 1 and scalar_if_one:
        return [base]
    return [f"{base}[{i + 1}]" for i in range(size)]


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

    ``vector()`` flattens in the order ``w, x (row-major), y, x_inf, eta`` and
    ``names()`` gives the matching FMI variable names; the controller inputs are the
    first ``n_w + n_x (M + 1)`` entries (``w`` then ``x``).  Item access
    ``out["w"]`` is supported for convenience.
    """

    w: np.ndarray
    x: np.ndarray
    y: np.ndarray
    x_inf: float
    eta: np.ndarray = field(default_factory=lambda: np.zeros(0))

    GROUPS = ("w", "x", "y", "x_inf", "eta")

    def __getitem__(self, key):
        if key not in self.GROUPS:
            raise KeyError(key)
        return getattr(self, key)

    def __contains__(self, key):
        return key in self.GROUPS and (key != "eta" or np.size(self.eta) > 0)

    @property
    def M(self) -> int:
        return int(np.shape(self.x)[1]) - 1

    @property
    def sizes(self) -> dict:
        """{"n_w", "n_x", "M", "n_y", "n_eta"} of this instant."""
        return {"n_w": int(np.size(self.w)), "n_x": int(np.shape(self.x)[0]), "M": self.M,
                "n_y": int(np.size(self.y)), "n_eta": int(np.size(self.eta))}

    def vector(self) -> np.ndarray:
        """All outputs as one vector, order ``w, x (row-major), y, x_inf, eta``."""
        return np.concatenate([np.ravel(self.w), np.ravel(self.x), np.ravel(self.y),
                               [float(self.x_inf)], np.ravel(self.eta)])

    def names(self) -> list:
        """FMI variable names of :meth:`vector`, entry by entry."""
        return self.output_names(**self.sizes)

    @staticmethod
    def output_names(n_w, n_x, M, n_y, n_eta=0) -> list:
        """``w[i]``, ``x[j]`` (or ``x[i,j]`` for several components), ``y`` (or ``y[i]``),
        ``x_inf``, ``eta`` (or ``eta[i]``) in the order of :meth:`vector`."""
        if n_x == 1:
            xs = [f"x[{j}]" for j in range(M + 1)]
        else:
            xs = [f"x[{i + 1},{j}]" for i in range(n_x) for j in range(M + 1)]
        return (vector_names("w", n_w, scalar_if_one=False) + xs + vector_names("y", n_y)
                + ["x_inf"] + (vector_names("eta", n_eta) if n_eta else []))

    @classmethod
    def from_vector(cls, v, n_w, n_x, M, n_y, n_eta=0) -> "PlantOutputs":
        """Inverse of :meth:`vector`."""
        v = np.asarray(v, dtype=float)
        a = n_w + n_x * (M + 1)
        if v.shape != (a + n_y + 1 + n_eta,):
            raise SbcontrolError(f"output vector must have {a + n_y + 1 + n_eta} entries, "
                                 f"got shape {v.shape}")
        return cls(w=v[:n_w].copy(), x=v[n_w:a].reshape(n_x, M + 1).copy(),
                   y=v[a:a + n_y].copy(), x_inf=float(v[a + n_y]), eta=v[a + n_y + 1:].copy())


def check_finite(name, value):
    """Return ``value`` as float array, raising if any entry is NaN or inf."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise SbcontrolError(f"{name} contains non-finite values (NaN or inf): {arr!r}")
    return arr


def as_finite_vector(name, value, size=None):
    """Return ``value`` as a finite 1-D float array of length ``size``."""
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
    """Return ``value`` as float, raising unless it is finite and > 0."""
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
        """Return a deep copy of the complete mutable state (picklable dict)."""
        return {name: copy.deepcopy(getattr(self, name)) for name in self._state_attrs}

    def set_state(self, state):
        """Restore a state returned by :meth:`get_state` (checked first: same keys, types,
        array dtypes and shapes; a mismatch raises and changes nothing)."""
        from .state import check_object_state
        check_object_state(self, state)
        for name in self._state_attrs:
            setattr(self, name, copy.deepcopy(state[name]))


def check_sample_count(M, minimum=1):
    """Return ``M`` as int, raising unless it is an integer >= ``minimum``."""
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
        """Advance by ``dt`` > 0 with the input ``u`` (shape (n_u,)) held constant.

        Raises :class:`SbcontrolError` (state unchanged) on a rejected input or step."""

    @abstractmethod
    def outputs(self, M: int) -> PlantOutputs:
        """Sampled outputs at z_j = j / M."""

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
        """Current continuous state s, shape (n_s,)."""

    @abstractmethod
    def set_continuous_state(self, s, u) -> None:
        """Set s (n_s,) and the input u (n_u,)."""

    @abstractmethod
    def state_derivative(self, u) -> np.ndarray:
        """F(s, u), shape (n_s,)."""


class Controller(_Snapshot, ABC):
    """A sampled state-feedback controller.

    Constructed as ``Controller(system, kappa, M, kernel=None, ...)`` with the ODE
    feedback ``kappa(t, w)``; the backstepping kernel is built from the system when
    not given.  ``control(t, w, x)`` is evaluated once per sample instant from the
    ODE state ``w`` (n_w,) and the PDE samples ``x`` (n_x, M + 1) at z_j = j / M,
    and returns the input (n_u,) to be held until the next sample.
    """

    M: int
    n_u: int

    @abstractmethod
    def control(self, t: float, w, x) -> np.ndarray:
        """Return the input (n_u,) for the measurements at time ``t``."""

    def reset(self) -> None:
        """Forget any internal state (static controllers have none)."""
