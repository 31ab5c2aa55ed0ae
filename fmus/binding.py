"""The FMI binding of sbcontrol, shared by FMI 2 (:mod:`fmus.adapter`) and FMI 3
(:mod:`fmus.adapter3`); no pythonfmu import here.

A :class:`Binding` owns one core object (a ``Plant`` or a ``Controller`` of an
example) and one flat float array ``values`` holding every FMU variable: the
example's parameters of that side, then the interface groups

    plant       u (input), then the outputs w, x, y, x_inf, eta in the order of
                :class:`sbcontrol_core.base.PlantOutputs`
    controller  w, x (inputs), u (output)

or, for an example declaring :class:`~sbcontrol_core.examples.FmuRole` s
(``Example.fmu_roles``), the role's input ports, the default plant outputs if it asks
for them, then its output ports (any role name, e.g. ``signals``).

An FMI 2 adapter registers one scalar variable per entry (value reference =
index), an FMI 3 adapter one array variable per :class:`Group`.  Everything that
is not "register a variable" lives here: parameter validation, core
construction, the sticky-error path, the controller's sample-and-hold semantics,
the whole-state snapshot in a data-only format and the reproducible
modelDescription.

Errors: a :class:`~sbcontrol_core.base.SbcontrolError` from the core is a
*rejection* (logged, the call fails, the instance stays usable); any other
exception is a *bug* (logged with its traceback; the instance is in error until
it is reset or a saved state is restored).  Nothing raises out of the public
methods: they return a status (``OK``/``WARNING``/``DISCARD``/``ERROR``) and log
through the ``log(message, status)`` callback of the adapter.
"""
from __future__ import annotations

import base64
import hashlib
import json
import math
import traceback
import uuid
from dataclasses import dataclass
from typing import Callable
from xml.etree.ElementTree import tostring

import numpy as np

from sbcontrol_core.base import PlantOutputs, SbcontrolError, vector_names
from sbcontrol_core.examples import Parameter, get_example
from sbcontrol_core.state import Optional, check_object_state, check_state, is_dict

__all__ = ["Binding", "Group", "OK", "WARNING", "DISCARD", "ERROR", "FATAL", "STATE_FORMAT",
           "encode_state", "decode_state", "state_from_bytes", "parameter_names", "reproducible_xml",
           "add_bounds", "weak_logger", "MAX_DERIVATIVE_ORDER"]

OK, WARNING, DISCARD, ERROR, FATAL = range(5)    # fmi2Status / fmi3Status values
MAX_DERIVATIVE_ORDER = 8    # highest input / output derivative order (FMI 2 CS 4.2.1)
STATE_FORMAT = 2            # version of the serialized FMU state (data only, no pickle)
_STATE_MAGIC = "sbcontrol-fmu-state"


def weak_logger(adapter, status_map) -> Callable[[str, int], None]:
    """``log(message, status)`` forwarding to ``adapter.log(message, status_map[status])``
    through a weak reference: the binding never keeps its adapter alive (no reference
    cycle, so freeing an FMU instance frees its core at once)."""
    import weakref
    me = weakref.ref(adapter)

    def log(msg, status):
        a = me()
        if a is not None:
            a.log(msg, status_map[status])
    return log


def parameter_names(parameter: Parameter) -> list:
    """FMI 2 scalar names of an example parameter (``name`` or ``name[1..s]``)."""
    if parameter.size:
        return [f"{parameter.name}[{i + 1}]" for i in range(parameter.size)]
    return [parameter.name]


@dataclass(frozen=True)
class Group:
    """A block of consecutive entries of ``Binding.values``: one FMI 3 variable, or
    ``size`` FMI 2 scalar variables named ``names``."""

    name: str
    start: int
    shape: tuple
    causality: str            # "parameter", "input" or "output"
    names: tuple              # FMI 2 scalar names
    descriptions: tuple       # per entry
    unit: str | None = None
    integer: bool = False
    parameter: Parameter | None = None

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + self.size)


class Binding:
    """One FMU instance's model: core object, variable values, semantics.

    Parameters
    ----------
    example, module : str
        Example name and the module that registers it.
    role : str
        "plant", "controller", or another role the example declares in ``fmu_roles``.
    M : int
        Sample count of the interface (z_j = j/M).
    layout : dict
        Sizes and start values at build time (see :func:`fmus.naming.layout_from_plant`).
    log : callable
        ``log(message, status)`` of the adapter.
    """

    def __init__(self, example: str, module: str, role: str, M: int, layout: dict,
                 log: Callable[[str, int], None]):
        self.example = get_example(example, module)
        self.role, self.M, self._log = role, int(M), log
        self.lay = dict(layout)
        self.groups: list[Group] = []
        self._starts: list = []
        self.spec = self.example.fmu_role(role)          # None: the default interface
        if self.spec is None and role not in ("plant", "controller"):
            raise SbcontrolError(f"example {self.example.name} has no FMU role {role!r}")
        if self.spec is not None:
            wanted = self.spec.parameter_names(self.example)
            self.parameters = [p for p in self.example.parameters if p.name in wanted]
        else:
            self.parameters = [p for p in self.example.parameters if p.target in (role, "both")]
        # stepped: doStep advances the core (plants); sampled: outputs evaluated at the
        # communication points and held (controllers, signal sources)
        self.stepped = (self.spec.step is not None) if self.spec is not None else role == "plant"
        for p in self.parameters:
            defaults = p.default if p.size else (p.default,)
            rng = (f" [{p.lower:g}, {p.upper:g}]"
                   if np.isfinite(p.lower) or np.isfinite(p.upper) else "")
            names = parameter_names(p)
            descs = [p.description + (f" (entry {i + 1})" if p.size else "") + rng
                     for i in range(len(names))]
            self._group(p.name, (p.size,) if p.size else (), "parameter", names, descs,
                        defaults, None if p.integer else p.unit, p.integer, p)
        if self.spec is not None:
            self._custom_groups()
        elif role == "plant":
            self._plant_groups()
        else:
            self._controller_groups()
        self.values = np.array(self._starts, dtype=float)
        for g in self.groups:       # the start an importer reads from the XML is the value
            if g.causality == "input":
                text = " ".join(repr(float(v)) for v in self.values[g.slice])
                self.values[g.slice] = [float(v) for v in _round_start(text).split()]
        self.start_values = self.values.copy()
        n = self.values.size
        self.is_input = np.zeros(n, bool)
        self.is_param = np.zeros(n, bool)
        self.is_integer = np.zeros(n, bool)
        for g in self.groups:
            self.is_input[g.slice] = g.causality == "input"
            self.is_param[g.slice] = g.causality == "parameter"
            self.is_integer[g.slice] = g.integer
        self._param_of = {}
        for g in self.groups:
            if g.parameter is not None:
                for k in range(g.size):
                    self._param_of[g.start + k] = g.parameter
        self._vr_cache: dict = {}
        self.t = 0.0
        self.error: str | None = None
        self.initialized = False
        self.core = None
        self._built_key = None
        self._params_now: dict = {}
        self.dirty = True
        self._snap, self._snap_t = None, None    # core state before the evaluation at _snap_t
        self.build_core()
        if self.spec is not None and not self.stepped:
            self._initial_outputs()
        # FMI 2 input / output derivatives of u (CS 4.2.1): a plant whose core accepts an
        # input polynomial (canInterpolateInputs); a controller that gives one
        # (maxOutputDerivativeOrder: parabolic control_hold; a held u has derivatives 0)
        default = self.spec is None
        self.input_derivative_order = (
            min(MAX_DERIVATIVE_ORDER, int(getattr(self.core, "max_input_derivative_order", 0)))
            if default and role == "plant" else 0)
        self.output_derivative_order = (
            MAX_DERIVATIVE_ORDER if default and role == "controller"
            and hasattr(self.core, "control_hold") else 0)
        self.u_derivatives = np.zeros((MAX_DERIVATIVE_ORDER, self.lay["n_u"] if default else 0))

    # -- variables -------------------------------------------------------------
    def _group(self, name, shape, causality, names, descriptions, starts, unit=None,
               integer=False, parameter=None):
        unit = unit if unit and unit != "1" else None
        g = Group(name, len(self._starts), tuple(shape), causality, tuple(names),
                  tuple(descriptions), unit, integer, parameter)
        self._starts.extend(float(s) for s in starts)
        self.groups.append(g)
        setattr(self, f"g_{name}", g)
        return g

    def _unit(self, key):
        u = self.example.units.get(key)
        return u if u and u != "1" else None

    def _x_descriptions(self, prefix=""):
        M, n_x = self.M, self.lay["n_x"]
        note = self.example.sample_note
        out = []
        for i in range(n_x):
            comp = "" if n_x == 1 else f", component {i + 1}"
            for j in range(M + 1):
                out.append(f"{prefix}PDE state x(z, t) at z = {j}/{M} = {j / M:.6g}{comp}{note}")
        return out

    def _u_group(self, causality, description):
        lay = self.lay
        names = vector_names("u", lay["n_u"])
        start = lay.get("u_start") or (0.0,) * lay["n_u"]
        shape = () if lay["n_u"] == 1 else (lay["n_u"],)
        return self._group("u", shape, causality, names, [description] * lay["n_u"], start,
                           self._unit("u"))

    def _plant_groups(self):
        self._u_group("input", "boundary input u(t), held constant over each communication "
                      "step (zero-order hold) unless input derivatives are set "
                      "(canInterpolateInputs)")
        self._plant_output_groups()

    def _plant_output_groups(self):
        lay, M = self.lay, self.M
        names = PlantOutputs.output_names(lay["n_w"], lay["n_x"], M, lay["n_y"], lay["n_eta"])
        a = lay["n_w"]
        b = a + lay["n_x"] * (M + 1)
        c = b + lay["n_y"]
        xshape = (M + 1,) if lay["n_x"] == 1 else (lay["n_x"], M + 1)
        self._group("w", (lay["n_w"],), "output", names[:a],
                    [f"ODE state w{i + 1}(t)" for i in range(a)], lay["w_start"], self._unit("w"))
        self._group("x", xshape, "output", names[a:b], self._x_descriptions(),
                    lay["x_start"], self._unit("x"))
        self._group("y", (lay["n_y"],), "output", names[b:c],
                    [f"boundary value {i + 1} of the PDE seen by the ODE" for i in
                     range(lay["n_y"])], lay["y_start"], self._unit("y"))
        self._group("x_inf", (), "output", ["x_inf"],
                    ["sup-norm sup_z |x(z, t)| of the PDE state (plant's fine representation)"],
                    [lay["x_inf_start"]], self._unit("x_inf") or self._unit("x"))
        if lay["n_eta"]:
            self._group("eta", (lay["n_eta"],), "output", names[c + 1:],
                        [f"measurement eta{i + 1}(t) = x_+(1, t)" for i in range(lay["n_eta"])],
                        lay["eta_start"], self._unit("eta"))
        self.out_slice = slice(self.g_w.start, len(self._starts))

    @staticmethod
    def _port_names(port, dims):
        if len(dims) == 2:
            return [f"{port.name}[{i + 1},{j}]" for i in range(dims[0]) for j in range(dims[1])]
        if len(dims) == 1:
            return [f"{port.name}[{i + 1}]" for i in range(dims[0])]
        return [port.name]

    def _custom_groups(self):
        """Groups of an :class:`~sbcontrol_core.examples.FmuRole`: input ports, the
        default plant outputs (``plant_outputs``), output ports."""
        spec, lay = self.spec, self.lay
        hold = ("held constant over each communication step" if self.stepped else
                "sampled at the communication points (sample and hold)")
        self.in_groups, self.port_out_groups = [], []
        for port in spec.inputs:
            dims = port.dims(self.M)
            names = self._port_names(port, dims)
            start = np.broadcast_to(np.asarray(lay.get(f"{port.name}_start") or port.start,
                                               float).ravel(), (len(names),))
            self.in_groups.append(self._group(
                port.name, dims, "input", names, [f"{port.description} ({hold})"] * len(names),
                start, port.unit))
        if spec.plant_outputs:
            self._plant_output_groups()
        for port in spec.outputs:
            dims = port.dims(self.M)
            names = self._port_names(port, dims)
            start = np.broadcast_to(np.asarray(port.start, float).ravel(), (len(names),))
            self.port_out_groups.append(self._group(
                port.name, dims, "output", names, [port.description] * len(names), start,
                port.unit))
        self.custom_out = np.zeros(len(self._starts), bool)
        for g in self.port_out_groups:
            self.custom_out[g.slice] = True
        if spec.plant_outputs:
            self.custom_out[self.out_slice] = True

    def _controller_groups(self):
        lay, M = self.lay, self.M
        names = PlantOutputs.output_names(lay["n_w"], lay["n_x"], M, lay["n_y"])
        a = lay["n_w"]
        b = a + lay["n_x"] * (M + 1)
        xshape = (M + 1,) if lay["n_x"] == 1 else (lay["n_x"], M + 1)
        self._group("w", (lay["n_w"],), "input", names[:a],
                    [f"measured ODE state w{i + 1}(t_k)" for i in range(a)], lay["w_start"],
                    self._unit("w"))
        self._group("x", xshape, "input", names[a:b], self._x_descriptions("measured "),
                    lay["x_start"], self._unit("x"))
        self._u_group("output", "control input u(t_k) = control(t_k, w, x) from the inputs at "
                      "the communication point t_k, held over the step")
        self.in_slice = slice(self.g_w.start, self.g_x.start + self.g_x.size)

    def names(self) -> list:
        """FMI 2 scalar names by value reference."""
        return [n for g in self.groups for n in g.names]

    # -- logging / errors --------------------------------------------------------
    def log(self, message: str, status: int = OK) -> None:
        try:
            self._log(str(message), status)
        except Exception:           # a host logger must never break a call
            pass

    def fail(self, where: str, exc: BaseException, sticky: bool | None = None,
             step: bool = False) -> int:
        """Log ``exc``; a genuine bug (not an SbcontrolError) puts the instance in error.

        Returns DISCARD for a rejection, else ERROR.  ``step``: the failure of a step
        (doStep or the evaluation it needs), logged with the status doStep returns, so a
        rejected step's reason is an fmi2Discard message (category logStatusDiscard)."""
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
        """Validated parameter dict (defaults for the other side's parameters)."""
        values = {p.name: p.validate(p.default) for p in self.example.parameters}
        for p in self.parameters:
            raw = self.values[getattr(self, f"g_{p.name}").slice]
            values[p.name] = p.validate(tuple(raw) if p.size else raw[0])
        return values

    def build_core(self) -> None:
        """(Re)build the core object if the parameters changed (raises on bad ones)."""
        params = self.parameter_values()
        key = json.dumps(sorted((k, v) for k, v in params.items()))
        if key != self._built_key:
            if self.spec is not None:
                self.core = self.spec.make(params, self.M)
            elif self.role == "plant":
                self.core = self.example.make_plant(params)
            else:
                self.core = self.example.make_controller(params, self.M)
            self._built_key = key
            self._params_now = params
        if self.stepped:
            self.refresh_outputs()

    def refresh_outputs(self) -> None:
        if self.spec is None or self.spec.plant_outputs:
            self.values[self.out_slice] = self.core.outputs(self.M).vector()
        if self.spec is not None and self.spec.evaluate is not None and self.stepped:
            self._store_outputs(self.spec.evaluate(self.core, self.t, self._inputs()))

    def _inputs(self) -> dict:
        return {g.name: self.values[g.slice].reshape(g.shape).copy() for g in self.in_groups}

    def _store_outputs(self, out) -> None:
        for g in self.port_out_groups:
            vals = np.asarray(out[g.name], dtype=float).ravel()
            if vals.size != g.size:
                raise RuntimeError(f"output {g.name} has {vals.size} values, expected {g.size}")
            self.values[g.slice] = vals

    def _initial_outputs(self) -> None:
        """Start values of a sampled role's outputs: evaluated at t = 0 on the start
        inputs, the core state restored afterwards."""
        state = self._core_state()
        try:
            self._store_outputs(self.spec.evaluate(self.core, 0.0, self._inputs()))
        except Exception:       # start values stay as declared by the ports
            pass
        finally:
            if state is not None:
                self.core.set_state(state)
        self.start_values = self.values.copy()

    def _core_state(self):
        get = getattr(self.core, "get_state", None)
        return get() if get is not None else None

    def reset(self) -> int:
        """Back to the start values and a freshly built core (fmi2Reset)."""
        self.values = self.start_values.copy()
        self._vr_cache.clear()
        self.error, self.initialized, self.t, self.dirty = None, False, 0.0, True
        self._snap, self._snap_t = None, None
        self.u_derivatives[:] = 0.0
        self._built_key = None
        try:
            self.build_core()
        except Exception as exc:
            return self.fail("reset", exc, sticky=True)
        return OK

    def setup_experiment(self, start_time: float) -> int:
        self.t = float(start_time)
        return OK

    def exit_initialization(self) -> int:
        self.initialized = True
        try:
            self.build_core()
            self.dirty = True
            if not self.stepped:
                self.evaluate(self.t)
        except Exception as exc:       # invalid parameter or failing constructor
            self.fail("exitInitializationMode: parameters rejected, doStep will return "
                      "Discard until Reset", exc, sticky=True)
            return ERROR
        return OK

    # -- get / set -----------------------------------------------------------------
    def lookup(self, vrs, want_real: bool):
        """Cached (indices, settable mask, all settable, touches an input) or None."""
        key = (tuple(vrs), want_real, self.initialized)
        hit = self._vr_cache.get(key)
        if hit is not None:
            return hit
        arr = np.asarray(vrs, dtype=np.int64).ravel()
        if arr.size and (arr.min() < 0 or arr.max() >= self.values.size):
            self.log(f"unknown value reference in {arr.tolist()}", ERROR)
            return None
        if arr.size and not (self.is_integer[arr] != want_real).all():
            self.log(f"value references {arr.tolist()} are not all of type "
                     f"{'Real' if want_real else 'Integer'}", ERROR)
            return None
        ok = self.is_input[arr] | (self.is_param[arr] & (not self.initialized))
        hit = (arr, ok, bool(ok.all()), bool(self.is_input[arr].any()))
        if len(self._vr_cache) < 256:
            self._vr_cache[key] = hit
        return hit

    def get(self, vrs, want_real=True):
        """Values of ``vrs`` (array) and a status."""
        hit = self.lookup(vrs, want_real)
        if hit is None:
            return np.full(len(vrs), np.nan), ERROR
        if not self.stepped and self.dirty and self.initialized and self.error is None:
            if self.spec is not None:
                if self.custom_out[hit[0]].any():
                    self.evaluate(self.t)
            else:
                g = self.g_u
                if ((hit[0] >= g.start) & (hit[0] < g.start + g.size)).any():
                    self.evaluate(self.t)
        return self.values[hit[0]], OK

    def set(self, vrs, values, want_real=True) -> int:
        hit = self.lookup(vrs, want_real)
        if hit is None:
            return ERROR
        arr, ok, all_ok, any_input = hit
        vals = np.asarray(values, dtype=float).ravel()
        if vals.size != arr.size:
            self.log(f"{arr.size} value references but {vals.size} values", ERROR)
            return ERROR
        status = OK
        if self.is_param[arr].any():
            bad = self._out_of_range(arr, vals)
            if bad:
                self.log(f"parameter values rejected (unchanged): {'; '.join(bad)}", ERROR)
                keep = np.array([self.names()[v] not in {b.split(' ')[0] for b in bad}
                                 for v in arr])
                arr, vals, ok = arr[keep], vals[keep], ok[keep]
                all_ok = bool(ok.all())
                status = ERROR
        if all_ok:
            self.values[arr] = vals
        else:
            bad = [self.names()[v] for v in arr[~ok]]
            self.log(f"cannot set {bad} now (outputs never; parameters only before "
                     f"exitInitializationMode); ignored", ERROR)
            self.values[arr[ok]] = vals[ok]
            status = ERROR
        if not np.isfinite(vals).all():
            bad = [self.names()[v] for v, x in zip(arr, vals) if not math.isfinite(x)]
            self.log(f"non-finite value set for {bad}; the next doStep will return "
                     f"Discard unless valid values are set", WARNING)
            status = max(status, WARNING)
        if any_input:
            self.dirty = True
        return status

    def _out_of_range(self, arr, vals):
        """Messages for parameter entries outside their declared range (or non-finite,
        or non-integer for Integer parameters)."""
        bad = []
        for v, x in zip(arr, vals):
            if not self.is_param[v]:
                continue
            prm = self._param_of[v]
            name = self.names()[v]
            if not math.isfinite(x):
                bad.append(f"{name} = {x} (not finite)")
            elif x < prm.lower or x > prm.upper:
                bad.append(f"{name} = {x:g} (outside [{prm.lower:g}, {prm.upper:g}])")
            elif prm.integer and x != round(x):
                bad.append(f"{name} = {x:g} (not an integer)")
        return bad

    def bounds(self) -> dict:
        """{variable name: (min, max)} of every parameter entry with a finite bound."""
        out = {}
        for g in self.groups:
            p = g.parameter
            if p is not None and (np.isfinite(p.lower) or np.isfinite(p.upper)):
                for n in g.names:
                    out[n] = (p.lower, p.upper)
        return out

    # -- stepping --------------------------------------------------------------------
    def do_step(self, current_time: float, step_size: float) -> int:
        if self._in_error("doStep"):
            return DISCARD
        if self.spec is not None:
            if self.stepped:
                return self._custom_step(current_time, step_size)
            return self._sampled_step(current_time, step_size)
        if self.role == "plant":
            return self._plant_step(current_time, step_size)
        return self._controller_step(current_time, step_size)

    def _custom_step(self, t, h):
        inputs = self._inputs()
        bad = [k for k, v in inputs.items() if not np.isfinite(v).all()]
        if bad:
            self.log(f"doStep at t = {t}: inputs {bad} are not finite; step discarded, "
                     f"state unchanged", DISCARD)
            return DISCARD
        return self._advance(t, h, lambda: self.spec.step(self.core, t, h, inputs))

    def _advance(self, t, h, step):
        """Run ``step()`` (the core's step over [t, t + h]), then refresh the outputs."""
        try:
            step()
        except Exception as exc:
            return self.fail(f"doStep at t = {t}", exc, step=True)
        self.t = t + h
        try:
            self.refresh_outputs()
        except Exception as exc:
            return self.fail(f"outputs at t = {self.t}", exc, step=True)
        return OK

    def _evaluate_sampled(self, t: float) -> bool:
        """Sampled role: outputs = evaluate(core, t, inputs).  A re-evaluation at the same
        t (inputs set after a read) restarts from the core state before the first one;
        a failing evaluation leaves the core as before it (outputs NaN, logged)."""
        inputs = self._inputs()
        outs = self.custom_out
        bad = [k for k, v in inputs.items() if not np.isfinite(v).all()]
        if bad:
            self.values[outs] = np.nan
            self.log(f"inputs {bad} at t = {t} are not finite; outputs set to NaN and the "
                     f"next doStep discarded", ERROR)
            return False
        try:
            if self._snap_t is not None and t == self._snap_t:
                if self._snap is not None:
                    self.core.set_state(self._snap)
            else:
                self._snap, self._snap_t = self._core_state(), t
            out = self.spec.evaluate(self.core, t, inputs)
            self._store_outputs(out)
            if not np.isfinite(self.values[outs]).all():
                raise RuntimeError(f"{self.role} returned non-finite outputs at t = {t}")
        except Exception as exc:
            self.values[outs] = np.nan
            if self._snap is not None:
                try:
                    self.core.set_state(self._snap)
                except Exception:
                    pass
            self.fail(f"{self.role} at t = {t}", exc, sticky=False)
            return False
        self.dirty = False
        return True

    def _sampled_step(self, t, h):
        if self.dirty and not self.evaluate(t):
            return DISCARD
        if not np.isfinite(self.values[self.custom_out]).all():
            self.log(f"{self.role} outputs are not finite (invalid inputs); step discarded",
                     ERROR)
            return DISCARD
        self.t = t + h
        self.dirty = True        # the outputs at the next communication point are new samples
        return OK

    def _plant_step(self, t, h):
        u = self.values[self.g_u.slice]
        if not np.isfinite(u).all():
            self.log(f"doStep at t = {t}: input u = {u.tolist()} is not finite; step "
                     f"discarded, state unchanged", DISCARD)
            return DISCARD
        p = self._input_polynomial_degree()
        if not p:
            return self._advance(t, h, lambda: self.core.step(u.copy(), h))
        d = self.u_derivatives[:p].copy()
        status = self._advance(t, h, lambda: self.core.step(u.copy(), h,
                                                             d[:, 0] if d.shape[1] == 1 else d))
        if status == OK:          # derivatives belong to one communication point
            self.u_derivatives[:] = 0.0
        return status

    def _input_polynomial_degree(self) -> int:
        """Highest order with a non-zero input derivative set for the next step (0: hold)."""
        if not self.input_derivative_order:
            return 0
        nz = np.flatnonzero(np.any(self.u_derivatives != 0.0, axis=1))
        return int(nz[-1]) + 1 if nz.size else 0

    def _derivative_request(self, vrs, orders, limit, what):
        """(order index, u index) arrays of a derivative call, or None (logged)."""
        vrs = np.asarray(vrs, dtype=np.int64).ravel()
        orders = np.asarray(orders, dtype=np.int64).ravel()
        g = self.g_u
        if orders.size != vrs.size:
            self.log(f"{what}: {vrs.size} value references but {orders.size} orders", ERROR)
            return None
        if vrs.size and ((vrs < g.start) | (vrs >= g.start + g.size)).any():
            self.log(f"{what}: value references {vrs.tolist()} are not all the "
                     f"{'input' if self.stepped else 'output'} u (value references "
                     f"{list(range(g.start, g.start + g.size))})", ERROR)
            return None
        if vrs.size and ((orders < 1) | (orders > limit)).any():
            self.log(f"{what}: orders {orders.tolist()} must lie in 1..{limit}", ERROR)
            return None
        return orders - 1, vrs - g.start

    def set_input_derivatives(self, vrs, orders, values) -> int:
        """fmi2SetRealInputDerivatives (plant): u^(order) at the current communication
        point.  The next doStep applies u(t + s) = u + sum_m u^(m) s^m / m! and consumes
        them: a step without new derivatives holds u constant."""
        what = "setInputDerivatives"
        if not self.input_derivative_order:
            self.log(f"{what}: not supported by this FMU (canInterpolateInputs is false)",
                     ERROR)
            return ERROR
        req = self._derivative_request(vrs, orders, self.input_derivative_order, what)
        if req is None:
            return ERROR
        vals = np.asarray(values, dtype=float).ravel()
        if vals.size != req[0].size or not np.isfinite(vals).all():
            self.log(f"{what}: {vals.size} values for {req[0].size} references, or not "
                     f"finite ({vals.tolist()}); nothing set", ERROR)
            return ERROR
        self.u_derivatives[req] = vals
        return OK

    def get_output_derivatives(self, vrs, orders):
        """fmi2GetRealOutputDerivatives (controller): u^(order)(t_k) of the input
        polynomial over the sample (zero beyond hold_order: u is held)."""
        what = "getOutputDerivatives"
        n = np.size(vrs)
        if not self.output_derivative_order:
            self.log(f"{what}: not supported by this FMU (maxOutputDerivativeOrder is 0)",
                     ERROR)
            return np.full(n, np.nan), ERROR
        req = self._derivative_request(vrs, orders, self.output_derivative_order, what)
        if req is None:
            return np.full(n, np.nan), ERROR
        if self.dirty and self.initialized and self.error is None and not self.evaluate(self.t):
            return np.full(n, np.nan), ERROR        # no derivatives of an invalid u
        return self.u_derivatives[req].copy(), OK

    def evaluate(self, t: float) -> bool:
        """Controller: u = control(t, w, x) from the current inputs (False: logged)."""
        if self.spec is not None:
            return self._evaluate_sampled(t)
        lay = self.lay
        g = self.g_u
        inputs = self.values[self.in_slice].copy()         # w then x, contiguous
        if not np.isfinite(inputs).all():
            self.values[g.slice] = np.nan
            self.u_derivatives[:] = np.nan
            self.log(f"controller inputs at t = {t} are not finite; u set to NaN and the "
                     f"next doStep discarded", ERROR)
            return False
        w = inputs[:lay["n_w"]]
        x = inputs[lay["n_w"]:].reshape(lay["n_x"], self.M + 1)
        try:
            if getattr(self.core, "hold_order", 0):      # u and its polynomial over the sample
                d = np.asarray(self.core.control_hold(t, w, x, self._params_now["hold_dt"]),
                               dtype=float)
                u, derivatives = d[:1], d[1:]
            else:
                u, derivatives = np.asarray(self.core.control(t, w, x), dtype=float).ravel(), ()
            if u.shape != (lay["n_u"],) or not np.isfinite(u).all():
                raise RuntimeError(f"controller returned u = {u.tolist()}")
        except Exception as exc:
            self.values[g.slice] = np.nan
            self.u_derivatives[:] = np.nan
            self.fail(f"control at t = {t}", exc, sticky=False)
            return False
        self.u_derivatives[:] = 0.0
        self.u_derivatives[:len(derivatives), 0] = derivatives
        self.values[g.slice] = u
        self.dirty = False
        return True

    def _controller_step(self, t, h):
        if self.dirty and not self.evaluate(t):
            return DISCARD
        if not np.isfinite(self.values[self.g_u.slice]).all():
            self.log("controller output is not finite (invalid inputs); step discarded",
                     DISCARD)
            return DISCARD
        self.t = t + h
        return OK

    # -- FMU state -------------------------------------------------------------------
    def model_key(self) -> str:
        return f"{self.example.name}/{self.role}/M{self.M}/n{self.values.size}"

    def get_state(self) -> dict:
        """The whole instance state (core state, values, flags) as plain data."""
        return {"model": self.model_key(), "values": self.values.copy(), "t": float(self.t),
                "error": self.error, "initialized": bool(self.initialized),
                "dirty": bool(self.dirty),
                "core": self._core_state() if self.core is not None else None,
                "snap": self._snap, "snap_t": self._snap_t,
                "u_derivatives": self.u_derivatives.copy()}

    def check_state(self, state) -> None:
        """Raise unless ``state`` has :meth:`get_state`'s layout (sbcontrol_core.state:
        keys, types, shapes, finite scalars) and in-range parameters (as :meth:`set`); the
        core parts are checked against the core of the state's parameters."""
        check_state(state, {
            "model": "", "values": self.values, "t": 0.0, "error": Optional(""),
            "initialized": True, "dirty": True, "core": Optional(is_dict),
            "snap": Optional(is_dict), "snap_t": Optional(0.0),
            "u_derivatives": self.u_derivatives}, "FMU state")
        params = np.flatnonzero(self.is_param)
        bad = self._out_of_range(params, state["values"][params])
        if bad:
            raise SbcontrolError(f"FMU state rejected: parameter values {'; '.join(bad)}")

    def set_state(self, state) -> int:
        """Restore :meth:`get_state`; a state of another model, of another layout or with
        out-of-range parameters is rejected unchanged."""
        try:
            if isinstance(state, dict) and "invalid" in state:    # undecodable bytes
                raise SbcontrolError(str(state["invalid"]))
            if not isinstance(state, dict) or state.get("model") != self.model_key():
                raise SbcontrolError(f"FMU state of {state.get('model') if isinstance(state, dict) else type(state).__name__!r} "
                                     f"does not belong to {self.model_key()}")
            self.check_state(state)                 # layout and parameters, nothing touched
            values = np.asarray(state["values"], dtype=float)
            if values.shape != self.values.shape:
                raise SbcontrolError("FMU state has the wrong number of values")
            derivs = np.asarray(state.get("u_derivatives", np.zeros_like(self.u_derivatives)),
                                dtype=float)
            if derivs.shape != self.u_derivatives.shape:
                raise SbcontrolError("FMU state has the wrong number of input derivatives")
            saved = self.values
            self.values = values.copy()
            try:
                self.build_core()          # same parameters: no rebuild
                for part in ("snap", "core"):      # both against the core of the parameters
                    if state[part] is not None:
                        check_object_state(self.core, state[part], f"FMU state[{part!r}]")
                if state["core"] is not None:
                    self.core.set_state(state["core"])
            except Exception:
                self.values = saved
                raise
            self.values = values.copy()
            self.t = float(state["t"])
            self.initialized = bool(state["initialized"])
            self.error = state["error"]
            self.dirty = bool(state["dirty"])
            self._snap, self._snap_t = state.get("snap"), state.get("snap_t")
            self.u_derivatives = derivs.copy()
            self._vr_cache.clear()
        except Exception as exc:
            return self.fail("setFMUState", exc, sticky=False)
        return OK


# -- data-only state serialization ------------------------------------------------------
def _encode(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf" or obj.dtype.byteorder == ">":
            raise SbcontrolError(f"cannot serialize an array of dtype {obj.dtype}")
        arr = np.ascontiguousarray(obj)
        return {"__nd__": arr.dtype.str, "shape": list(arr.shape),
                "data": base64.b64encode(arr.tobytes()).decode("ascii")}
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise SbcontrolError("state dictionaries must have string keys")
        return {"__dict__": {k: _encode(v) for k, v in obj.items()}}
    if isinstance(obj, (list, tuple)):
        return {"__list__": [_encode(v) for v in obj], "tuple": isinstance(obj, tuple)}
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else {"__float__": repr(f)}
    if obj is None or isinstance(obj, str):
        return obj
    raise SbcontrolError(f"cannot serialize a {type(obj).__name__} in an FMU state")


_ALLOWED_DTYPES = {"<f8", "<f4", "<i8", "<i4", "<u8", "<u4", "|b1", "|u1", "|i1", "<i2", "<u2"}


def _decode(obj, depth=0):
    if depth > 32:
        raise SbcontrolError("FMU state nested too deeply")
    if isinstance(obj, dict):
        if "__nd__" in obj:
            dtype = obj["__nd__"]
            if dtype not in _ALLOWED_DTYPES:
                raise SbcontrolError(f"FMU state: dtype {dtype!r} not allowed")
            shape = tuple(int(n) for n in obj["shape"])
            if any(n < 0 for n in shape):
                raise SbcontrolError("FMU state: negative array shape")
            raw = base64.b64decode(obj["data"].encode("ascii"), validate=True)
            arr = np.frombuffer(raw, dtype=np.dtype(dtype))
            if arr.size != int(np.prod(shape)):
                raise SbcontrolError("FMU state: array size does not match its shape")
            return arr.reshape(shape).copy()
        if "__dict__" in obj:
            return {str(k): _decode(v, depth + 1) for k, v in obj["__dict__"].items()}
        if "__list__" in obj:
            items = [_decode(v, depth + 1) for v in obj["__list__"]]
            return tuple(items) if obj.get("tuple") else items
        if "__float__" in obj:
            text = obj["__float__"]
            if text not in ("nan", "inf", "-inf"):
                raise SbcontrolError("FMU state: bad float")
            return float(text)
        raise SbcontrolError("FMU state: unknown object")
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise SbcontrolError("FMU state: unknown value")


def encode_state(state: dict) -> bytes:
    """Serialize an FMU state: a JSON document (versioned header, arrays as base64 of
    their little-endian bytes).  Data only: decoding never runs code."""
    doc = {"magic": _STATE_MAGIC, "format": STATE_FORMAT, "state": _encode(state)}
    body = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    return hashlib.sha256(body).hexdigest().encode("ascii") + b"\n" + body


def state_from_bytes(data, where: str) -> dict:
    """:func:`decode_state`, or a marker that :meth:`Binding.set_state` rejects with the
    reason logged (pythonfmu calls the deserializer without an instance to log to)."""
    try:
        return decode_state(data)
    except Exception as exc:
        return {"invalid": f"{where}: {exc}"}


def decode_state(data) -> dict:
    """Inverse of :func:`encode_state`; raises SbcontrolError on anything else."""
    try:
        data = bytes(data)
        digest, _, body = data.partition(b"\n")
        if hashlib.sha256(body).hexdigest().encode("ascii") != digest:
            raise SbcontrolError("FMU state bytes are truncated or corrupted (checksum)")
        doc = json.loads(body.decode("utf-8"))
    except SbcontrolError:
        raise
    except Exception as exc:
        raise SbcontrolError(f"FMU state bytes are not an sbcontrol FMU state ({exc})") from None
    if not isinstance(doc, dict) or doc.get("magic") != _STATE_MAGIC:
        raise SbcontrolError("FMU state bytes are not an sbcontrol FMU state")
    if doc.get("format") != STATE_FORMAT:
        raise SbcontrolError(f"FMU state format {doc.get('format')} is not supported "
                             f"(expected {STATE_FORMAT})")
    state = _decode(doc.get("state"))
    if not isinstance(state, dict):
        raise SbcontrolError("FMU state bytes are not an sbcontrol FMU state")
    return state


# -- modelDescription ---------------------------------------------------------------------
def _round_start(text):
    vals = [float(v) for v in text.split()]
    return " ".join("0" if abs(v) < 1e-9 else f"{v:.8g}" for v in vals)


def _bound_text(v, integer):
    return str(int(v)) if integer else repr(float(v))


def add_bounds(root, fmi_version: int, bounds: dict):
    """Write ``min``/``max`` attributes of the parameters with declared ranges."""
    if fmi_version == 2:
        for sv in root.iter("ScalarVariable"):
            b = bounds.get(sv.get("name"))
            if b is None:
                continue
            node = sv.find("Real")
            integer = node is None
            node = node if node is not None else sv.find("Integer")
            for attr, v in zip(("min", "max"), b):
                if np.isfinite(v):
                    node.set(attr, _bound_text(v, integer))
    else:
        for var in root.find("ModelVariables"):
            b = bounds.get(var.get("name"))
            if b is None:
                continue
            for attr, v in zip(("min", "max"), b):
                if np.isfinite(v):
                    var.set(attr, _bound_text(v, var.tag.startswith("Int")))
    return root


def reproducible_xml(root, fmi_version: int):
    """Make a modelDescription reproducible: no generation date, start values of inputs
    and outputs rounded to 8 significant digits (two constructions of a core object may
    differ by ~1e-10), GUID / instantiation token derived from the content."""
    root.attrib.pop("generationDateAndTime", None)
    if fmi_version == 2:
        for sv in root.iter("ScalarVariable"):
            if sv.get("causality") in ("input", "output"):
                real = sv.find("Real")
                if real is not None and real.get("start") is not None:
                    real.set("start", _round_start(real.get("start")))
        attr, salt = "guid", "sbcontrol:"
    else:
        for var in root.find("ModelVariables"):
            if var.get("causality") in ("input", "output") and var.get("start") is not None:
                var.set("start", _round_start(var.get("start")))
        attr, salt = "instantiationToken", "sbcontrol3:"
    root.set(attr, "")
    digest = hashlib.sha256(tostring(root)).hexdigest()
    root.set(attr, "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, salt + digest))
    return root
