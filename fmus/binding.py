"""The FMI binding of sbcontrol, shared by FMI 2 (:mod:`fmus.adapter`) and FMI 3
(:mod:`fmus.adapter3`); no pythonfmu import here.

Every FMU is one :class:`~sbcontrol_core.examples.FmuRole` of an example
(``Example.role``: the default plant and controller, or a role the example
declares).  A binding owns the role's core object and its variables
(:class:`fmus.variables.Variables`: one flat float array ``values``).

The class ladder (as fmpy's ``_FMU`` -> ``_FMU2`` -> ``FMU2Slave``):

:class:`~fmus.variables.Variables`  groups, values, get/set, parameter ranges
:class:`Binding`         core construction, initialization, reset, the whole-state
                         snapshot, failures
:class:`SteppedBinding`  a stepped role (a plant): ``doStep`` advances the core with
                         the inputs held, or with input derivatives
:class:`SampledBinding`  a sampled role (a controller, a signal source): outputs
                         evaluated at the communication point and held (sample and
                         hold), output derivatives

:func:`make_binding` picks the class by the role's kind, never by its name.

Errors: a :class:`~sbcontrol_core.base.SbcontrolError` from the core is a
*rejection* (logged, the call fails, the instance stays usable); any other
exception (:class:`~sbcontrol_core.base.SbcontrolBug` included) is a *bug* (logged
with its traceback; the instance is in error until it is reset or a saved state is
restored).  The methods return a status (``OK``/``WARNING``/``DISCARD``/``ERROR``)
and log through the ``log(message, status)`` callback of the adapter; messages
name no FMI version.  The adapters catch exceptions in one place, :func:`fmi_call`.
"""
from __future__ import annotations

import functools
import json
import traceback
import weakref
from typing import Callable

import numpy as np

from sbcontrol_core.base import Controller, SbcontrolError
from sbcontrol_core.examples import get_example
from sbcontrol_core.linalg import all_finite
from sbcontrol_core.state import Optional, check_object_state, is_dict
from sbcontrol_core.state import check_state as check_layout

from .state import check_state
from .variables import (DEGREE, DIRTY, DISCARD, ERROR, FATAL, OK, READ_HOOK, RESAMPLE,
                        STEP_READY, WARNING, Group, Variables)

__all__ = ["Binding", "SteppedBinding", "SampledBinding", "make_binding", "Group", "OK",
           "WARNING", "DISCARD", "ERROR", "FATAL", "weak_logger",
           "fmi_call", "MAX_DERIVATIVE_ORDER"]

MAX_DERIVATIVE_ORDER = 8    # highest input / output derivative order (FMI 2 CS 4.2.1)


def weak_logger(adapter, status_map) -> Callable[[str, int], None]:
    """``log(message, status)`` forwarding to ``adapter.log(message, status_map[status])``
    through a weak reference: the binding never keeps its adapter alive (no reference
    cycle, so freeing an FMU instance frees its core at once)."""
    me = weakref.ref(adapter)

    def log(msg, status):
        a = me()
        if a is not None:
            a.log(msg, status_map[status])
    return log


def fmi_call(where: str, on_error=None, sticky: bool | None = False):
    """Decorator of an adapter method (fmpy's ``_call``, inverted): the one place an
    exception of an FMI call is caught.  It is logged through ``self.b.fail(where,
    ...)`` (a bug with its traceback, putting the instance in error when ``sticky``),
    and the method returns ``on_error(self, status, *args)`` (default: the status).  An
    exception never reaches pythonfmu, which would turn it into a fatal status and
    destroy the instance."""
    def decorate(method):
        @functools.wraps(method)
        def call(self, *args):
            try:
                return method(self, *args)
            except Exception as exc:
                status = self.b.fail(where, exc, sticky=sticky)
                return status if on_error is None else on_error(self, status, *args)
        return call
    return decorate


class Binding(Variables):
    """One FMU instance's model: its role, core object, variables and state.

    Parameters
    ----------
    example, module : str
        Example name and the module that registers it.
    role : str
        An FMU role of the example (``Example.role_names``).
    M, layout, log
        As :class:`~fmus.variables.Variables`.

    Raises
    ------
    SbcontrolError
        Unknown role, or the default parameters are rejected by the core.
    """

    def __init__(self, example: str, module: str, role: str, M: int, layout: dict,
                 log: Callable[[str, int], None]):
        ex = get_example(example, module)
        super().__init__(ex, ex.role(role, layout), M, layout, log)
        self.t, self.error = 0.0, None
        self.core, self._built_key, self.params = None, None, {}
        self.build_core()
        order = self.role.derivative_order
        self.derivative_order = (min(MAX_DERIVATIVE_ORDER, int(order(self.core)))
                                 if self.role.derivatives and order is not None else 0)
        n = self.group(self.role.derivatives).size if self.derivative_order else 0
        self.derivatives = np.zeros((MAX_DERIVATIVE_ORDER, n))   # in place only (shared)
        self._degree = 0        # of the input polynomial set for the next step (0: hold)
        self._request_cache = {}
        self._warned_steps = set()          # step parameters already reported

    @property
    def error(self):
        """None, or the message of the bug that put the instance in error."""
        return self._error

    @error.setter
    def error(self, message) -> None:
        self._error = message
        if message is not None:
            self._flag[STEP_READY] = 0

    def _find_degree(self) -> int:
        nz = np.flatnonzero(np.any(self.derivatives != 0.0, axis=1))
        return int(nz[-1]) + 1 if nz.size else 0

    def shared_buffers(self) -> tuple:
        """What the native FMI 2 binary reads and writes directly (sbc_native.h
        SbcShared): (the arrays, address and size of ``values``, address of the flags,
        address of ``derivatives``, first index, size and highest order of the derivative
        group; 0 for no derivatives).  The arrays are never rebound or resized."""
        addr = lambda a: a.__array_interface__["data"][0]       # noqa: E731
        d, g = self.derivatives, None
        if self.derivative_order and d.size:
            g = self.group(self.role.derivatives)
        return ((self._values, self._flags, self._clocks, d), addr(self._values),
                self._values.size, addr(self._flags), addr(self._clocks), addr(d) if g else 0,
                g.start if g else 0, g.size if g else 0, self.derivative_order if g else 0)

    def refresh(self) -> bool:
        """Evaluate stale outputs before a read (a sampled role); False: the evaluation
        failed (logged, the outputs are NaN)."""
        return True

    # -- errors ----------------------------------------------------------------------
    def fail(self, where: str, exc: BaseException, sticky: bool | None = None,
             step: bool = False) -> int:
        """Log ``exc``; a genuine bug (not an SbcontrolError) puts the instance in error.

        Returns DISCARD for a rejection, else ERROR.  ``step``: the failure of a step
        (doStep or the evaluation it needs), logged with the status doStep returns, so a
        rejected step's reason is a Discard message (category logStatusDiscard)."""
        rejected = isinstance(exc, SbcontrolError)
        msg = f"{where}: {type(exc).__name__}: {exc}"
        if not rejected:
            msg += "\n" + "".join(traceback.format_exception(exc, limit=8))
        if sticky if sticky is not None else not rejected:
            self.error = msg
        status = DISCARD if rejected else ERROR
        self.log(msg, status if step else ERROR)
        return status

    def _in_error(self, where) -> bool:
        if self.error is not None:
            self.log(f"{where}: the instance is in error ({self.error.splitlines()[0]}); "
                     f"reset it or restore an FMU state", ERROR)
            return True
        return False

    # -- parameters / core ---------------------------------------------------------
    def parameter_values(self) -> dict:
        """Validated parameter dict (defaults for the parameters other FMUs read)."""
        values = {p.name: p.validate(p.default) for p in self.example.parameters}
        for p in self.parameters:
            raw = self.values[self.group(p.name).slice]
            values[p.name] = p.validate(tuple(raw) if p.size else raw[0])
        return values

    def build_core(self) -> None:
        """(Re)build the core object if the parameters changed (raises on bad ones)."""
        params = self.parameter_values()
        key = json.dumps(sorted((k, v) for k, v in params.items()))
        if key != self._built_key:
            self.core = self.role.make(params, self.M)
            self._built_key, self.params = key, params

    def _core_state(self):
        get = getattr(self.core, "get_state", None)
        return get() if get is not None else None

    def reset(self) -> int:
        """Back to the start values and a freshly built core (fmi2Reset / fmi3Reset)."""
        self.values[:] = self.start_values
        self._vr_cache.clear()
        self.error, self.initialized, self.t, self.dirty = None, False, 0.0, True
        self.derivatives[:] = 0.0
        self._degree = 0
        self._flag[STEP_READY] = 0
        self._built_key = None
        self._forget()
        try:
            self.build_core()
        except Exception as exc:
            return self.fail("reset", exc, sticky=True)
        return OK

    def _forget(self):
        """Drop what a subclass remembers between calls (reset, restored state)."""

    def check_master_step(self, h: float) -> None:
        """Log a warning when the master's communication step ``h`` breaks the rule of a
        step parameter of this FMU (once per parameter: a variable-step master neither
        fills the log nor a set of every step size) (``Parameter.step``
        "multiple" or "equal", :class:`~sbcontrol_core.sampling.Sampling`): e.g. an
        observer step that is no multiple of the master's step samples the measurement
        at instants the master does not offer.  The FMU runs on with its parameters as
        set (sample and hold); the message says which to set.  An "equal" step (the span
        of an input polynomial) matters only to a controller with a polynomial
        (``Controller.hold_order`` > 0)."""
        if h == self._checked_step:
            return
        self._checked_step = h
        from sbcontrol_core.sampling import Sampling
        polynomial = isinstance(self.core, Controller) and self.core.hold_order > 0
        kinds = ("multiple", "equal") if polynomial else ("multiple",)
        for p in self.parameters:
            if p.step in kinds and p.name in self.params and p.name not in self._warned_steps:
                try:
                    Sampling(h).step(p.name, p.step, float(self.params[p.name]))
                except SbcontrolError as exc:
                    self._warned_steps.add(p.name)
                    self.log(f"the master's communication step {h:g} s does not fit this "
                             f"FMU: {exc}; the FMU runs on as set (docs/sampling.md; not "
                             f"repeated for {p.name})", WARNING)

    def setup_experiment(self, start_time: float) -> int:
        self.t = float(start_time)
        return OK

    def exit_initialization(self) -> int:
        self.initialized = True
        try:
            self.build_core()
            self.dirty = True
            self._initialized()
        except Exception as exc:       # invalid parameter or failing constructor
            self.fail("exitInitializationMode: parameters rejected, doStep will return "
                      "Discard until the instance is reset", exc, sticky=True)
            return ERROR
        return OK

    def _initialized(self):
        """Hook run at the end of the initialization (outputs at the start time)."""

    # -- derivatives (FMI 2 CS 4.2.1) ------------------------------------------------
    def _derivative_request(self, vrs, orders, what):
        """(order index, entry index) arrays of a derivative call, or None (logged);
        cached by the references and orders (a master asks the same every step)."""
        key = (tuple(vrs), bytes(np.asarray(orders, dtype=np.int64).ravel()), what)
        hit = self._request_cache.get(key)
        if hit is None:
            hit = self._derivative_request_checked(vrs, orders, what)
            if hit is not None and len(self._request_cache) < 64:
                self._request_cache[key] = hit
        return hit

    def _derivative_request_checked(self, vrs, orders, what):
        vrs = np.asarray(vrs, dtype=np.int64).ravel()
        orders = np.asarray(orders, dtype=np.int64).ravel()
        if not self.derivative_order:
            self.log(f"{what}: not supported by this FMU", ERROR)
            return None
        g = self.group(self.role.derivatives)
        if orders.size != vrs.size:
            self.log(f"{what}: {vrs.size} value references but {orders.size} orders", ERROR)
            return None
        if vrs.size and ((vrs < g.start) | (vrs >= g.start + g.size)).any():
            self.log(f"{what}: value references {vrs.tolist()} are not all the {g.causality} "
                     f"{g.name} (value references {list(range(g.start, g.start + g.size))})",
                     ERROR)
            return None
        if vrs.size and ((orders < 1) | (orders > self.derivative_order)).any():
            self.log(f"{what}: orders {orders.tolist()} must lie in 1..{self.derivative_order}",
                     ERROR)
            return None
        return orders - 1, vrs - g.start

    def set_input_derivatives(self, vrs, orders, values) -> int:
        """Input derivatives: supported by a stepped binding only."""
        self.log("input derivatives: not supported by this FMU", ERROR)
        return ERROR

    def get_output_derivatives(self, vrs, orders):
        """Output derivatives: supported by a sampled binding only."""
        self.log("output derivatives: not supported by this FMU", ERROR)
        return np.full(np.size(vrs), np.nan), ERROR

    # -- FMU state -------------------------------------------------------------------
    def model_key(self) -> str:
        return f"{self.example.name}/{self.role.name}/M{self.M}/n{self.values.size}"

    def get_state(self) -> dict:
        """The whole instance state (core state, values, flags) as plain data."""
        return {"model": self.model_key(), "values": self.values.copy(), "t": float(self.t),
                "error": self.error, "initialized": bool(self.initialized),
                "dirty": bool(self.dirty),
                "core": self._core_state() if self.core is not None else None,
                "derivatives": self.derivatives.copy(), "extra": self._extra_state()}

    def _extra_state(self):
        """What a subclass adds to the state (plain data)."""
        return None

    def _extra_template(self):
        """Layout of :meth:`_extra_state` for :meth:`check_layout`."""
        return None

    def check_layout(self, state) -> None:
        """Raise unless ``state`` has :meth:`get_state`'s layout (sbcontrol_core.state:
        keys, types, shapes, finite scalars) and in-range parameters (as ``set``); nothing
        is touched.  Crafted state bytes pass the checksum; this is what keeps them from
        reaching the core (issue 17)."""
        check_layout(state, {
            "model": "", "values": self.values, "t": 0.0, "error": Optional(""),
            "initialized": True, "dirty": True, "core": Optional(is_dict),
            "derivatives": self.derivatives, "extra": self._extra_template()}, "FMU state")
        params = np.flatnonzero(self.is_param)
        bad = self._out_of_range(params, np.asarray(state["values"])[params])
        if bad:
            raise SbcontrolError("FMU state rejected: parameter values "
                                 + "; ".join(message for _, message in bad))

    def _core_parts(self, state):
        """The parts of ``state`` restored into the core (checked against its layout)."""
        return {"core": state["core"]}

    def set_state(self, state) -> int:
        """Restore :meth:`get_state`; a state of another model is rejected unchanged."""
        try:
            check_state(state, self.model_key(), self.values.shape, self.derivatives.shape)
            self.check_layout(state)                 # layout and parameters, nothing touched
            values = np.asarray(state["values"], dtype=float)
            saved = self.values.copy()
            self.values[:] = values
            try:
                self.build_core()          # same parameters: no rebuild
                for part, value in self._core_parts(state).items():   # against the new core
                    if value is not None:
                        check_object_state(self.core, value, f"FMU state[{part!r}]")
                if state["core"] is not None:
                    self.core.set_state(state["core"])
            except Exception:
                self.values[:] = saved
                raise
            self.values[:] = values     # again: a stepped core's build_core wrote its outputs
            self._flag[STEP_READY] = 0  # the next doStep checks the restored outputs
            self.t = float(state["t"])
            self.initialized = bool(state["initialized"])
            self.error = state["error"]
            self.dirty = bool(state["dirty"])
            self.derivatives[:] = np.asarray(state["derivatives"], dtype=float)
            self._degree = self._find_degree()
            self._restore_extra(state.get("extra"))
            self._vr_cache.clear()
        except Exception as exc:
            return self.fail("SetFMUState", exc, sticky=False)
        return OK

    def _restore_extra(self, extra):
        """Restore what :meth:`_extra_state` saved."""

    def do_step(self, current_time: float, step_size: float) -> int:  # pragma: no cover
        raise NotImplementedError


class SteppedBinding(Binding):
    """A stepped role (a plant): ``doStep(t, h)`` = ``role.step(core, t, h, inputs)``
    with the inputs held over the step, or the input polynomial ``u + sum_m u^(m)
    s^m / m!`` when input derivatives were set for this step (canInterpolateInputs);
    the outputs follow the core after each step (no direct feedthrough)."""

    input_note = "held constant over each communication step"

    def build_core(self) -> None:
        super().build_core()
        self.refresh_outputs()

    def refresh_outputs(self) -> None:
        """Outputs from the core: the plant outputs and the role's evaluated ports."""
        if self.role.plant_outputs:
            out = self.core.outputs(self.M)
            if not self._write_plain_outputs(out):
                vec = out.vector()
                start = self.out_slice.start
                self.values[start:start + vec.size] = vec
        if self.role.evaluate is not None:
            self._store_outputs(self.role.evaluate(self.core, self.t, self._inputs(),
                                                   self.params))

    def do_step(self, current_time: float, step_size: float) -> int:
        t, h = current_time, step_size
        if self._error is not None and self._in_error("doStep"):
            return DISCARD
        if h != self._clock[1]:
            self.check_master_step(h)
        if not all_finite(self._values[self._in_block]) and self._bad_inputs(t, DISCARD):
            return DISCARD
        inputs = self._inputs()
        p = self._flag[DEGREE]
        try:
            if p:
                self.role.step(self.core, t, h, inputs, derivatives=self.derivatives[:p].copy())
            else:
                self.role.step(self.core, t, h, inputs)
        except Exception as exc:
            return self.fail(f"doStep at t = {t}", exc, step=True)
        self._clock[0] = t + h
        if p:                      # derivatives belong to one communication point
            self.derivatives[:p] = 0.0          # (the rows beyond p are zero)
            self._flag[DEGREE] = 0
        try:
            self.refresh_outputs()
        except Exception as exc:
            return self.fail(f"outputs at t = {self.t}", exc, step=True)
        return OK

    def set_input_derivatives(self, vrs, orders, values) -> int:
        """u^(order) at the current communication point (fmi2SetRealInputDerivatives):
        the next doStep applies the polynomial and consumes them."""
        req = self._derivative_request(vrs, orders, "input derivatives")
        if req is None:
            return ERROR
        vals = np.asarray(values, dtype=float).ravel()
        if vals.size != req[0].size or not np.isfinite(vals).all():
            self.log(f"input derivatives: {vals.size} values for {req[0].size} references, "
                     f"or not finite ({vals.tolist()}); nothing set", ERROR)
            return ERROR
        self.derivatives[req] = vals
        self._degree = self._find_degree()
        return OK


class SampledBinding(Binding):
    """A sampled role (a controller, a signal source): outputs = ``role.evaluate(core,
    t_k, inputs, params)`` at the communication point t_k, held over the step.

    The outputs are evaluated on the first read after the inputs were set
    (Gauss-Seidel masters) or at the start of ``doStep`` (Jacobi masters), both at the
    FMU's time (start time plus the accepted steps; a master's t_k may differ from it in
    the last bits, e.g. k h against (k-1) h + h), so the numbers do not depend on whether
    the master reads the outputs before it steps; and, for a
    role with ``resample`` (the default: a core with memory, a signal source), at every
    new communication point; the default controller holds them until new inputs
    arrive.  A re-evaluation at the
    same t_k (inputs set again after a read) starts from the core state before the
    first evaluation at t_k; a failing evaluation leaves the core as before it
    (outputs NaN, logged, the next doStep discarded).
    """

    input_note = "sampled at the communication points (sample and hold)"

    def __init__(self, *args, **kwargs):
        self._snap, self._snap_t = None, None     # core state before the evaluation at _snap_t
        super().__init__(*args, **kwargs)
        self._flag[READ_HOOK] = 1                 # a read of stale outputs evaluates
        self._flag[RESAMPLE] = 1 if self.role.resample else 0
        self._start_outputs()

    def _start_outputs(self) -> None:
        """Start values of the outputs not given by the layout: evaluated at t = 0 on the
        start inputs (kept as declared if that fails), the core state restored."""
        if all(self._layout_start(port) is not None for port in self.role.outputs):
            return
        state = self._core_state()
        try:
            self._store_outputs(self.role.evaluate(self.core, 0.0, self._inputs(), self.params))
        except Exception:       # start values stay as declared by the ports
            pass
        finally:
            if state is not None:
                self.core.set_state(state)
        self.start_values = self.values.copy()

    def _forget(self):
        self._snap, self._snap_t = None, None

    def _initialized(self):
        self.evaluate(self.t)

    def _before_read(self, hit):
        if hit[6]:
            self.refresh()

    def refresh(self) -> bool:
        if self._flag[DIRTY] and self.initialized and self._error is None:
            return self.evaluate(self._clock[0])
        return True

    def evaluate(self, t: float) -> bool:
        """Outputs (and output derivatives) at t from the current inputs (False: logged)."""
        outs, flag, v = self._out_block, self._flag, self._values
        flag[STEP_READY] = 0                      # until the outputs are valid again
        if not all_finite(v[self._in_block]):
            bad = [k for k, v in self._inputs().items() if not np.isfinite(v).all()]
            self.values[outs] = np.nan
            self.derivatives[:] = np.nan
            self.log(f"inputs {bad} at t = {t} are not finite; outputs set to NaN and the "
                     f"next doStep discarded", ERROR)
            return False
        try:
            if self._snap_t is not None and t == self._snap_t:
                if self._snap is not None:
                    self.core.set_state(self._snap)
            else:
                self._snap, self._snap_t = self._core_state(), t
            out = self.role.evaluate(self.core, t, self._inputs(), self.params)
            self._store_outputs(out)
            if not all_finite(v[outs]):
                raise SbcontrolError(f"{self.role.name} returned non-finite outputs "
                                     f"{self.values[outs].tolist()[:8]} at t = {t}")
            d, D = out.get("derivatives"), self.derivatives
            if D.size:
                n = 0
                if d is not None:
                    d = np.asarray(d, dtype=float)
                    if d.size:
                        n = len(d)
                        D[:n] = d.reshape(n, -1)
                D[n:] = 0.0
        except Exception as exc:
            self.values[outs] = np.nan
            self.derivatives[:] = np.nan
            if self._snap is not None:
                try:
                    self.core.set_state(self._snap)
                except Exception:
                    pass
            self.fail(f"{self.role.name} at t = {t}", exc, sticky=False)
            return False
        flag[DIRTY] = 0
        # finite outputs, no error: a doStep of the checked size only advances the time
        flag[STEP_READY] = 1 if self._error is None else 0
        return True

    def do_step(self, current_time: float, step_size: float) -> int:
        t, h = current_time, step_size
        if self._in_error("doStep"):
            return DISCARD
        self.check_master_step(h)
        if self.dirty and not self.evaluate(self.t):     # the time a read would use
            return DISCARD
        if not self._outputs_finite():
            self.log(f"{self.role.name} outputs are not finite (invalid inputs); step "
                     f"discarded", DISCARD)
            return DISCARD
        self.t = t + h
        if self.role.resample:        # the next communication point is a new sample
            self.dirty = True
        return OK

    def get_output_derivatives(self, vrs, orders):
        """u^(order)(t_k) of the output polynomial over the sample
        (fmi2GetRealOutputDerivatives; zero beyond the core's hold order)."""
        req = self._derivative_request(vrs, orders, "output derivatives")
        if req is None:
            return np.full(np.size(vrs), np.nan), ERROR
        if self.dirty and self.initialized and self.error is None and not self.evaluate(self.t):
            return np.full(np.size(vrs), np.nan), ERROR      # no derivatives of an invalid u
        return self.derivatives[req].copy(), OK

    def _extra_state(self):
        return {"snap": self._snap, "snap_t": self._snap_t}

    def _extra_template(self):
        return {"snap": Optional(is_dict), "snap_t": Optional(0.0)}

    def _core_parts(self, state):
        return {"core": state["core"], "snap": state["extra"]["snap"]}

    def _restore_extra(self, extra):
        self._snap, self._snap_t = (extra or {}).get("snap"), (extra or {}).get("snap_t")


def make_binding(example: str, module: str, role: str, M: int, layout: dict,
                 log: Callable[[str, int], None]) -> Binding:
    """The binding of FMU role ``role`` (arguments as :class:`Binding`).

    Returns
    -------
    SteppedBinding or SampledBinding
        By the role's kind (``FmuRole.stepped``).
    """
    kind = get_example(example, module).role(role).stepped
    return (SteppedBinding if kind else SampledBinding)(example, module, role, M, layout, log)
