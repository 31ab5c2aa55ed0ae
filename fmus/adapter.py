"""FMI 2.0 co-simulation adapters (pythonfmu) over the sbcontrol core.

A generated slave module (see :mod:`fmus.build`) subclasses
:class:`PlantAdapter` or :class:`ControllerAdapter` and sets four class
attributes: ``EXAMPLE`` (name), ``EXAMPLE_MODULE`` (module defining it),
``M`` and ``LAYOUT`` (a :class:`fmus.naming.Layout` as dict).  Everything else
is generic: FMI variables map one to one onto ``Plant.outputs``/``step`` and
``Controller.control``; the numerics stay in :mod:`sbcontrol_core`.

Semantics
---------
Plant: ``doStep(t, h)`` calls ``plant.step(u, h)`` with the input held (ZOH);
outputs are the plant outputs at the end of the step.  Outputs do not depend
directly on the input (ModelStructure ``dependencies=""``).

Controller (sampled): ``u`` is computed from the inputs at the current
communication point, ``u_k = control(t_k, w, x)``, the first time it is read
after the inputs were set (direct feedthrough, for Gauss-Seidel masters) or at
the start of ``doStep(t_k, h)`` (Jacobi masters) and held until the inputs are
set again.  Any communication step size is accepted.

Errors never escape to pythonfmu (which would turn any Python exception into
fmi2Fatal and destroy the instance): a non-finite input, an invalid parameter
or a failing core call is logged (category logStatusError) and ``doStep``
returns fmi2Discard.  The instance stays usable: set valid inputs and step
again, restore an FMU state or call fmi2Reset.

FMU state: ``fmi2GetFMUstate``/``fmi2SetFMUstate`` and serialization save the
*whole* core state (``Plant.get_state``) plus every FMU variable value,
pickled - not only the registered variables as pythonfmu does by default.
"""
from __future__ import annotations

import hashlib
import math
import pickle
import traceback
import uuid
from xml.etree.ElementTree import Element, SubElement, tostring

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu import Integer, Real
from pythonfmu.enums import Fmi2Status

from .naming import Layout, parameter_names

__all__ = ["PlantAdapter", "ControllerAdapter", "load_example", "STATE_FORMAT"]

STATE_FORMAT = 1


def load_example(module, name):
    """The :class:`Example` ``name``, registered by importing ``module``."""
    from sbcontrol_core.examples import get_example
    return get_example(name, module)


class _UnitReal(Real):
    """pythonfmu's Real plus the ``unit`` attribute."""

    def __init__(self, name, unit=None, **kwargs):
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self):
        node = super().to_xml()
        if self.unit:
            node.find("Real").set("unit", self.unit)
        return node


class _Adapter(Fmi2Slave):
    """Generic part of both adapters (variables, parameters, state, errors)."""

    ROLE = ""
    EXAMPLE = None
    EXAMPLE_MODULE = None
    M = 30
    LAYOUT = None
    author = "sbcontrol"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = type(self).__name__
        self.example = load_example(self.EXAMPLE_MODULE, self.EXAMPLE)
        self.layout = Layout.from_dict(self.LAYOUT)
        self.description = (f"sbcontrol {self.example.name} {self.ROLE} "
                            f"(M = {self.M}): {self.example.description}")
        self.default_experiment = DefaultExperiment(start_time=0.0,
                                                    stop_time=float(self.example.t_end),
                                                    step_size=float(self.example.dt))
        self._units = dict(self.example.units)
        self._specs = []            # (name, kind, causality) by value reference
        self._values = []           # start values, later a float array
        self._error = None          # message once a core call failed
        self._initialized = False
        self._t = 0.0
        self._params = [p for p in self.example.parameters
                        if p.target in (self.ROLE, "both")]
        self._param_vrs = {}
        for p in self._params:
            names = parameter_names(p)
            defaults = p.default if p.size else (p.default,)
            unit = None if p.integer else (p.unit or None)
            vrs = []
            for name, value in zip(names, defaults):
                desc = p.description + (f" (entry {names.index(name) + 1})" if p.size else "")
                rng = f" [{p.lower:g}, {p.upper:g}]" if np.isfinite(p.lower) or np.isfinite(p.upper) else ""
                vrs.append(self._add(name, "int" if p.integer else "real", "parameter",
                                     value, desc + rng, unit))
            self._param_vrs[p.name] = vrs
        self._register_interface()
        self._values = np.array(self._values, dtype=float)
        self._kinds = np.array([k == "real" for _, k, _ in self._specs])
        self._is_input = np.array([c == "input" for _, _, c in self._specs])
        self._is_param = np.array([c == "parameter" for _, _, c in self._specs])
        self._u_flag = getattr(self, "_u_is", None)
        self._vr_cache = {}
        self._built = None
        self._core = None
        self._build_core()

    # -- variables ---------------------------------------------------------------
    def _add(self, name, kind, causality, start, description, unit=None):
        vr = len(self._specs)
        self._specs.append((name, kind, causality))
        self._values.append(float(start))
        fmi_caus = getattr(Fmi2Causality, causality)
        if causality == "parameter":
            variability, initial = Fmi2Variability.fixed, Fmi2Initial.exact
        elif causality == "input":
            variability, initial = Fmi2Variability.continuous, None
        else:
            variability, initial = Fmi2Variability.continuous, Fmi2Initial.exact
        getter = (lambda vr=vr: self._values[vr])
        setter = (lambda v, vr=vr: self.set_real([vr], [v]))
        if kind == "real":
            var = _UnitReal(name, unit=unit if unit and unit != "1" else None, causality=fmi_caus,
                            variability=variability, initial=initial, description=description,
                            getter=getter, setter=setter)
        else:
            var = Integer(name, causality=fmi_caus, variability=variability, initial=initial,
                          description=description, getter=lambda vr=vr: int(self._values[vr]),
                          setter=lambda v, vr=vr: self.set_integer([vr], [v]))
        self.register_variable(var)
        assert var.value_reference == vr
        return vr

    def _add_block(self, names, causality, starts, describe, unit):
        return np.array([self._add(n, "real", causality, s, describe(i), unit)
                         for i, (n, s) in enumerate(zip(names, starts))], dtype=int)

    def _x_description(self, k):
        lay = self.layout
        i, j = divmod(k, lay.M + 1)
        comp = "" if lay.n_x == 1 else f", component {i + 1}"
        note = self.example.sample_note   # e.g. a sensor model
        return f"PDE state x(z, t) at z = {j}/{lay.M} = {j / lay.M:.6g}{comp}{note}"

    def _unit(self, key):
        u = self._units.get(key)
        return u if u and u != "1" else None

    # -- parameters / core -------------------------------------------------------
    def _param_values(self):
        """Validated parameter dict (defaults for the other side's parameters)."""
        values = {p.name: p.validate(p.default) for p in self.example.parameters}
        for p in self._params:
            raw = [self._values[vr] for vr in self._param_vrs[p.name]]
            values[p.name] = p.validate(tuple(raw) if p.size else raw[0])
        return values

    def _build_core(self):
        params = self._param_values()
        key = pickle.dumps(sorted(params.items()))
        if key != self._built:
            self._core = self._make_core(params)
            self._built = key
            self._params_now = params

    def _fail(self, where, exc, fatal_for_instance=True):
        msg = f"{where}: {type(exc).__name__}: {exc}"
        if not isinstance(exc, ValueError):
            msg += "\n" + traceback.format_exc(limit=6)
        if fatal_for_instance:
            self._error = msg
        self.log(msg, Fmi2Status.error)
        return False

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        # pythonfmu hands the text to the host's logger as the printf *format*
        # (cppfmu Logger::Log): a '%' in a message (tracebacks, reprs) would read
        # arguments that are not there
        super().log(str(msg).replace("%", "%%"), status, category)

    # -- FMI calls ---------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t = float(start_time)

    def enter_initialization_mode(self):
        pass

    def exit_initialization_mode(self):
        try:
            self._build_core()
            self._after_init()
        except Exception as exc:       # invalid parameter or failing constructor
            self._fail("exitInitializationMode (parameters rejected, doStep will return "
                       "fmi2Discard)", exc)
        self._initialized = True

    def terminate(self):
        pass

    def _lookup(self, vrs, want_real):
        """Cached (index array, all settable now, any input) for a vr list; None if bad."""
        key = (tuple(vrs), want_real, self._initialized)
        hit = self._vr_cache.get(key)
        if hit is not None:
            return hit
        arr = np.asarray(vrs, dtype=int)
        if arr.size and (arr.min() < 0 or arr.max() >= len(self._specs)):
            self.log(f"unknown value reference in {arr.tolist()}", Fmi2Status.error)
            return None
        if arr.size and not (self._kinds[arr] == want_real).all():
            self.log(f"value references {arr.tolist()} are not all of type "
                     f"{'Real' if want_real else 'Integer'}", Fmi2Status.error)
            return None
        ok = self._is_input[arr] | (self._is_param[arr] & (not self._initialized))
        hit = (arr, ok, bool(ok.all()), bool(self._is_input[arr].any()),
               bool(self._u_flag[arr].any()) if self._u_flag is not None else False)
        if len(self._vr_cache) < 256:
            self._vr_cache[key] = hit
        return hit

    def get_real(self, vrs):
        try:
            hit = self._lookup(vrs, True)
            if hit is None:
                return [float("nan")] * len(vrs)
            if hit[4]:
                self._before_get()
            return self._values[hit[0]].tolist()
        except Exception as exc:
            self._fail("fmi2GetReal", exc, fatal_for_instance=False)
            return [float("nan")] * len(vrs)

    def get_integer(self, vrs):
        try:
            hit = self._lookup(vrs, False)
            if hit is None:
                return [0] * len(vrs)
            return [int(v) for v in self._values[hit[0]]]
        except Exception as exc:
            self._fail("fmi2GetInteger", exc, fatal_for_instance=False)
            return [0] * len(vrs)

    def _set(self, vrs, values, want_real):
        try:
            hit = self._lookup(vrs, want_real)
            if hit is None:
                return
            arr, ok, all_ok, any_input, _ = hit
            if all_ok:
                self._values[arr] = values
            else:
                bad = [self._specs[v][0] for v in arr[~ok]]
                self.log(f"cannot set {bad} now (outputs never; parameters only before "
                         f"exitInitializationMode); ignored", Fmi2Status.error)
                self._values[arr[ok]] = np.asarray(values, dtype=float)[ok]
            if not all(map(math.isfinite, values)):
                bad = [self._specs[v][0] for v, x in zip(arr, values) if not math.isfinite(x)]
                self.log(f"non-finite value set for {bad}; the next doStep will return "
                         f"fmi2Discard unless valid values are set", Fmi2Status.warning)
            if any_input:
                self._after_set()
        except Exception as exc:
            self._fail("fmi2Set", exc, fatal_for_instance=False)

    def set_real(self, vrs, values):
        self._set(vrs, values, True)

    def set_integer(self, vrs, values):
        self._set(vrs, values, False)

    # -- fast array protocol of the native binary (fmus/native/fmi2_cs.c) --------------
    # The binary has already checked value references, types and the permission to
    # set; vrs/values are memoryviews over the host's C arrays, valid during the call
    # only (nothing may keep them).  Returns an fmi2Status int.
    def _native_plan(self, vrs):
        """Cached (index or slice, evaluate before get, any input, names) for a vr array."""
        cache = self.__dict__.setdefault("_native_cache", {})
        key = bytes(vrs)
        plan = cache.get(key)
        if plan is None:
            idx = np.frombuffer(key, dtype=np.uint32).astype(np.intp)
            sel = (slice(int(idx[0]), int(idx[-1]) + 1)
                   if idx.size and (np.diff(idx) == 1).all() else idx)
            plan = (sel, self._u_flag is not None and bool(self._u_flag[idx].any()),
                    bool(self._is_input[idx].any()), [self._specs[i][0] for i in idx])
            if len(cache) < 256:
                cache[key] = plan
        return plan

    def fmi2_get_real_into(self, vrs, values):
        sel, before_get, _, _ = self._native_plan(vrs)
        if before_get:
            self._before_get()
        values.cast("d")[:] = self._values[sel]
        return 0

    def fmi2_set_real_from(self, vrs, values):
        sel, _, any_input, names = self._native_plan(vrs)
        v = values.cast("d")
        self._values[sel] = v
        status = 0
        if not (all(map(math.isfinite, v)) if len(v) <= 4 else np.isfinite(self._values[sel]).all()):
            bad = [n for n, x in zip(names, v) if not math.isfinite(x)]
            self.log(f"non-finite value set for {bad}; the next doStep will return "
                     f"fmi2Discard unless valid values are set", Fmi2Status.warning)
            status = 1
        if any_input:
            self._after_set()
        return status

    def _before_get(self):
        pass

    def _after_set(self):
        pass

    # -- FMU state (whole core state, pickled) ------------------------------------
    def _get_fmu_state(self):
        return {"format": STATE_FORMAT, "role": self.ROLE, "model": self.modelName,
                "values": self._values.copy(), "t": self._t, "error": self._error,
                "initialized": self._initialized, "params": self._params_now,
                "core": self._core.get_state() if self._core is not None else None,
                "extra": self._extra_state()}

    def _set_fmu_state(self, state):
        try:
            if state.get("model") != self.modelName or state.get("format") != STATE_FORMAT:
                raise ValueError(f"FMU state of {state.get('model')!r} (format "
                                 f"{state.get('format')}) does not belong to {self.modelName}")
            values = np.array(state["values"], dtype=float)
            self._values = values.copy()
            self._build_core()          # same parameters: no rebuild
            if state["core"] is not None:
                self._core.set_state(state["core"])
            self._values = values
            self._t = state["t"]
            self._initialized = state["initialized"]
            self._error = state["error"]
            self._set_extra_state(state["extra"])
        except Exception as exc:
            self._fail("fmi2SetFMUstate", exc)

    @staticmethod
    def _fmu_state_to_bytes(state):
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return pickle.loads(data)

    def _extra_state(self):
        return None

    def _set_extra_state(self, extra):
        pass

    # -- modelDescription ----------------------------------------------------------
    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        root.attrib.pop("generationDateAndTime", None)  # reproducible builds
        # start values of inputs/outputs come from the core at t = 0 (informative:
        # the values after exitInitializationMode are exact).  8 significant digits
        # and |v| < 1e-9 -> 0 make the modelDescription reproducible although two
        # constructions of a core object may differ by ~1e-10 (LS fits, BLAS).
        for sv in root.iter("ScalarVariable"):
            if sv.get("causality") in ("input", "output"):
                real = sv.find("Real")
                if real is not None and real.get("start") is not None:
                    v = float(real.get("start"))
                    real.set("start", "0" if abs(v) < 1e-9 else f"{v:.8g}")
        units = sorted({v.unit for v in self.vars.values()
                        if isinstance(v, _UnitReal) and v.unit})
        if units:
            defs = Element("UnitDefinitions")
            for u in units:
                SubElement(defs, "Unit", {"name": u})
            pos = list(root).index(root.find("CoSimulation")) + 1
            root.insert(pos, defs)
        structure = root.find("ModelStructure")
        self._structure(structure)
        root.set("guid", "")
        digest = hashlib.sha256(tostring(root)).hexdigest()
        root.set("guid", "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, "sbcontrol:" + digest))
        return root

    def _structure(self, structure):
        pass


class PlantAdapter(_Adapter):
    """Plant FMU: input ``u``, outputs ``w``, ``x``, ``y``, ``x_inf`` (``eta``)."""

    ROLE = "plant"

    def _register_interface(self):
        lay = self.layout
        self.u_vrs = self._add_block(
            lay.u_names, "input", lay.u_start or [0.0] * lay.n_u,
            lambda i: f"boundary input u{'' if lay.n_u == 1 else i + 1}(t), held constant "
                      f"over each communication step (zero-order hold)", self._unit("u"))
        self.w_vrs = self._add_block(lay.w_names, "output", lay.w_start,
                                     lambda i: f"ODE state w{i + 1}(t)", self._unit("w"))
        self.x_vrs = self._add_block(lay.x_names, "output", lay.x_start, self._x_description,
                                     self._unit("x"))
        self.y_vrs = self._add_block(lay.y_names, "output", lay.y_start,
                                     lambda i: f"boundary value {i + 1} of the PDE seen by the "
                                               f"ODE", self._unit("y"))
        self.xinf_vrs = self._add_block(["x_inf"], "output", [lay.x_inf_start],
                                        lambda i: "sup-norm sup_z |x(z, t)| of the PDE state "
                                                  "(plant's fine representation)",
                                        self._unit("x_inf") or self._unit("x"))
        self.eta_vrs = self._add_block(lay.eta_names, "output", lay.eta_start,
                                       lambda i: f"measurement eta{i + 1}(t) = x_+(1, t)",
                                       self._unit("eta"))
        last = self.eta_vrs[-1] if lay.n_eta else self.xinf_vrs[-1]
        self._out_slice = slice(int(self.w_vrs[0]), int(last) + 1)

    def _make_core(self, params):
        return self.example.make_plant(params)

    def _build_core(self):
        super()._build_core()
        self._refresh()

    def _after_init(self):
        self._refresh()

    def _refresh(self):
        out = self._core.outputs(self.M)
        parts = [np.ravel(out["w"]), np.ravel(out["x"]), np.ravel(out["y"]), [out["x_inf"]]]
        if self.layout.n_eta:
            parts.append(np.ravel(out["eta"]))
        self._values[self._out_slice] = np.concatenate(parts)     # contiguous output vrs

    def do_step(self, current_time, step_size):
        if self._error is not None:
            self.log(f"instance is in error ({self._error.splitlines()[0]}); reset it or "
                     f"restore an FMU state", Fmi2Status.error)
            return False
        u = self._values[self.u_vrs]
        if not np.isfinite(u).all():
            self.log(f"doStep at t = {current_time}: input u = {u.tolist()} is not finite; "
                     f"step discarded, state unchanged", Fmi2Status.error)
            return False
        try:
            self._core.step(u.copy(), step_size)
        except ValueError as exc:           # SbcontrolError: rejected, state unchanged
            return self._fail(f"doStep at t = {current_time}", exc, fatal_for_instance=False)
        except Exception as exc:
            return self._fail(f"doStep at t = {current_time}", exc)
        self._t = current_time + step_size
        self._refresh()
        return True

    def _structure(self, structure):
        outputs = structure.find("Outputs")
        if outputs is not None:      # plant outputs are states: no direct feedthrough
            for unknown in outputs:
                unknown.set("dependencies", "")


class ControllerAdapter(_Adapter):
    """Controller FMU: inputs ``w``, ``x`` (z_j = j/M), output ``u`` (sampled, held)."""

    ROLE = "controller"

    def _register_interface(self):
        lay = self.layout
        self.w_vrs = self._add_block(lay.w_names, "input", lay.w_start,
                                     lambda i: f"measured ODE state w{i + 1}(t_k)", self._unit("w"))
        self.x_vrs = self._add_block(lay.x_names, "input", lay.x_start,
                                     lambda i: "measured " + self._x_description(i),
                                     self._unit("x"))
        self.u_vrs = self._add_block(
            lay.u_names, "output", lay.u_start or [0.0] * lay.n_u,
            lambda i: "control input u(t_k) = control(t_k, w, x) from the inputs at the "
                      "communication point t_k, held over the step", self._unit("u"))
        self._dirty = True
        self._in_slice = slice(int(self.w_vrs[0]), int(self.x_vrs[-1]) + 1)
        assert self._in_slice.stop - self._in_slice.start == len(self.w_vrs) + len(self.x_vrs)
        self._u_is = np.zeros(len(self._values), dtype=bool)
        self._u_is[self.u_vrs] = True

    def _make_core(self, params):
        return self.example.make_controller(params, self.M)

    def _after_init(self):
        self._dirty = True
        self._evaluate(self._t)

    def _evaluate(self, t):
        """u = control(t, w, x) from the current inputs; False (logged) on failure."""
        lay = self.layout
        inputs = self._values[self._in_slice].copy()     # w then x, contiguous vrs
        w = inputs[:lay.n_w]
        x = inputs[lay.n_w:].reshape(lay.n_x, lay.M + 1)
        if not np.isfinite(inputs).all():
            self._values[self.u_vrs] = np.nan
            self.log(f"controller inputs at t = {t} are not finite; u set to NaN and the "
                     f"next doStep discarded", Fmi2Status.error)
            return False
        try:
            u = np.asarray(self._core.control(t, w, x), dtype=float).ravel()
            if u.shape != (lay.n_u,) or not np.isfinite(u).all():
                raise ValueError(f"controller returned u = {u.tolist()}")
        except Exception as exc:
            self._values[self.u_vrs] = np.nan
            return self._fail(f"control at t = {t}", exc, fatal_for_instance=False)
        self._values[self.u_vrs] = u
        self._dirty = False
        return True

    def _before_get(self):
        if self._dirty and self._initialized and self._error is None:
            self._evaluate(self._t)

    def _after_set(self):
        self._dirty = True

    def do_step(self, current_time, step_size):
        if self._error is not None:
            self.log(f"instance is in error ({self._error.splitlines()[0]}); reset it or "
                     f"restore an FMU state", Fmi2Status.error)
            return False
        if self._dirty and not self._evaluate(current_time):
            return False
        if not np.isfinite(self._values[self.u_vrs]).all():
            self.log("controller output is not finite (invalid inputs); step discarded",
                     Fmi2Status.error)
            return False
        self._t = current_time + step_size
        return True

    def _extra_state(self):
        return {"dirty": self._dirty}

    def _set_extra_state(self, extra):
        self._dirty = extra["dirty"]
