"""Contracts shared by every plant simulator and controller of sbcontrol.

A *plant* is a small stateful object in the spirit of scipy's ``OdeSolver``:
explicit state, ``step(u, dt)`` with the input held constant over the step
(zero-order hold), ``outputs(M)`` sampling what a sensor would see.  A
*controller* maps the sampled measurements of one sample instant to the input.
Neither ever reads a wall clock; both can snapshot and restore their whole
state (the FMU adapters rely on it for ``fmi2GetFMUstate``).

Output dictionary of ``Plant.outputs(M)`` (the FMU variable interface follows
these keys one to one):

``"w"``      (n_w,)        ODE state.
``"x"``      (n_x, M + 1)  PDE state sampled at z_j = j / M, j = 0..M.
``"y"``      (n_y,)        boundary values the ODE sees (e.g. d/dz x(0, t)).
``"x_inf"``  ()            sup_z |x(z, t)| over all components, evaluated on
                           the plant's own (fine) representation.
Hyperbolic plants add ``"eta"`` (measurement x_+(1, t)).
"""
from __future__ import annotations

import copy
from abc import ABC, abstractmethod

import numpy as np

__all__ = [
    "Plant",
    "Controller",
    "SbcontrolError",
    "as_finite_vector",
    "check_finite",
    "check_positive",
]


class SbcontrolError(ValueError):
    """Raised on bad input: wrong shapes, non-finite values, invalid parameters."""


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
        """Restore a state returned by :meth:`get_state`."""
        missing = set(self._state_attrs) - set(state)
        if missing:
            raise SbcontrolError(f"state snapshot lacks {sorted(missing)}")
        for name in self._state_attrs:
            setattr(self, name, copy.deepcopy(state[name]))


class Plant(_Snapshot, ABC):
    """A PDE-ODE plant simulator with explicit state.

    Attributes
    ----------
    t : float
        Current simulation time (s).
    n_u, n_w, n_x, n_y : int
        Number of inputs, ODE states, PDE components and ODE boundary values.
    """

    t: float
    n_u: int
    n_w: int
    n_x: int
    n_y: int

    @abstractmethod
    def step(self, u, dt):
        """Advance by ``dt`` > 0 with the input ``u`` (shape (n_u,)) held constant."""

    @abstractmethod
    def outputs(self, M):
        """Sampled outputs (see the module docstring for the keys)."""

    @abstractmethod
    def reset(self):
        """Return to the initial state given at construction."""


class Controller(_Snapshot, ABC):
    """A sampled state-feedback controller.

    ``control(t, w, x)`` is evaluated once per sample instant from the ODE state
    ``w`` (n_w,) and the PDE samples ``x`` (n_x, M + 1) at z_j = j / M, and
    returns the input (n_u,) to be held until the next sample.
    """

    M: int
    n_u: int

    @abstractmethod
    def control(self, t, w, x):
        """Return the input (n_u,) for the measurements at time ``t``."""

    def reset(self):
        """Forget any internal state (static controllers have none)."""
