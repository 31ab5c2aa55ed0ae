"""FMI 2.0 co-simulation adapter (pythonfmu): variable registration only.

A generated slave module (see :mod:`fmus.build`) subclasses :class:`PlantAdapter`
or :class:`ControllerAdapter` and sets ``EXAMPLE``, ``EXAMPLE_MODULE``, ``M`` and
``LAYOUT``.  Every FMI call is delegated to a :class:`fmus.binding.Binding`
(semantics, errors, state); this module maps pythonfmu's calls onto it and
registers one scalar variable per binding entry (value reference = index).

Semantics (see the binding): plant ``doStep(t, h)`` = ``plant.step(u, h)`` with u
held; controller ``u_k = control(t_k, w, x)`` on the first read of ``u`` after the
inputs were set (Gauss-Seidel masters) or at the start of ``doStep`` (Jacobi
masters), held until the inputs change.  Errors never escape to pythonfmu (which
would turn an exception into fmi2Fatal and destroy the instance): they are logged
and ``doStep`` returns fmi2Discard.
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

import numpy as np

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu import Integer, Real
from pythonfmu.enums import Fmi2Status

from .binding import (OK, Binding, add_bounds, encode_state, reproducible_xml, state_from_bytes,
                      weak_logger)

__all__ = ["PlantAdapter", "ControllerAdapter", "SignalsAdapter"]

_STATUS = {0: Fmi2Status.ok, 1: Fmi2Status.warning, 2: Fmi2Status.discard,
           3: Fmi2Status.error, 4: Fmi2Status.fatal}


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
        # no reference cycle through the adapter (getters, setters and the log callback
        # hold the binding or a weak reference): fmi2FreeInstance frees the core at once
        self.b = Binding(self.EXAMPLE, self.EXAMPLE_MODULE, self.ROLE, self.M, self.LAYOUT,
                         weak_logger(self, _STATUS))
        ex = self.b.example
        self.description = f"sbcontrol {ex.name} {self.ROLE} (M = {self.M}): {ex.description}"
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=float(ex.t_end),
                                                    step_size=float(ex.dt))
        for g in self.b.groups:
            for k, (name, desc) in enumerate(zip(g.names, g.descriptions)):
                self._register(g, g.start + k, name, desc)

    def _register(self, g, vr, name, description):
        if g.causality == "parameter":
            variability, initial = Fmi2Variability.fixed, Fmi2Initial.exact
        elif g.causality == "input":
            variability, initial = Fmi2Variability.continuous, None
        else:
            variability, initial = Fmi2Variability.continuous, Fmi2Initial.exact
        causality = getattr(Fmi2Causality, g.causality)
        b = self.b
        if g.integer:
            var = Integer(name, causality=causality, variability=variability, initial=initial,
                          description=description,
                          getter=lambda vr=vr: int(b.values[vr]),
                          setter=lambda v, vr=vr: b.set([vr], [v], False))
        else:
            var = _UnitReal(name, unit=g.unit, causality=causality, variability=variability,
                            initial=initial, description=description,
                            getter=lambda vr=vr: float(b.values[vr]),
                            setter=lambda v, vr=vr: b.set([vr], [v]))
        self.register_variable(var)
        assert var.value_reference == vr

    # -- logging ---------------------------------------------------------------------
    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        # pythonfmu hands the text to the host's logger as the printf *format*
        # (cppfmu Logger::Log): a '%' in a message would read arguments that are not there
        super().log(str(msg).replace("%", "%%"), status, category)

    # -- FMI calls -------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        return self.b.setup_experiment(start_time)

    def enter_initialization_mode(self):
        pass

    def exit_initialization_mode(self):
        return self.b.exit_initialization()

    def terminate(self):
        pass

    def get_real(self, vrs):
        try:
            return self.b.get(vrs, True)[0].tolist()
        except Exception as exc:
            self.b.fail("fmi2GetReal", exc, sticky=False)
            return [float("nan")] * len(vrs)

    def get_integer(self, vrs):
        try:
            return [int(v) if v == v else 0 for v in self.b.get(vrs, False)[0]]
        except Exception as exc:
            self.b.fail("fmi2GetInteger", exc, sticky=False)
            return [0] * len(vrs)

    def set_real(self, vrs, values):
        try:
            return self.b.set(vrs, values, True)
        except Exception as exc:
            return self.b.fail("fmi2SetReal", exc, sticky=False)

    def set_integer(self, vrs, values):
        try:
            return self.b.set(vrs, values, False)
        except Exception as exc:
            return self.b.fail("fmi2SetInteger", exc, sticky=False)

    def do_step(self, current_time, step_size):
        try:
            return self.b.do_step(current_time, step_size) == OK
        except Exception as exc:
            self.b.fail("doStep", exc)
            return False

    # -- fast array protocol of the native binary (fmus/native/fmi2_cs.c) --------------
    # vrs / values are memoryviews over the host's C arrays (uint32 / float64), valid
    # during the call only: nothing may keep them.  Statuses are the binding's ints
    # (pythonfmu ignores the results of set_* and _set_fmu_state; the native binary
    # returns them as the fmi2Status).
    def _native_vrs(self, vrs):
        cache = self.__dict__.setdefault("_native_vrs_cache", {})
        key = bytes(vrs)
        hit = cache.get(key)
        if hit is None:
            hit = tuple(memoryview(key).cast("I").tolist())
            if len(cache) < 256:
                cache[key] = hit
        return hit

    def fmi2_get_real_into(self, vrs, values):
        try:
            out, status = self.b.get(self._native_vrs(vrs), True)
            values.cast("d")[:] = np.ascontiguousarray(out, dtype=float)
            return status
        except Exception as exc:
            return self.b.fail("fmi2GetReal", exc, sticky=False)

    def fmi2_set_real_from(self, vrs, values):
        try:
            return self.b.set(self._native_vrs(vrs), np.frombuffer(values, dtype=np.float64))
        except Exception as exc:
            return self.b.fail("fmi2SetReal", exc, sticky=False)

    # input / output derivatives (native binary only: pythonfmu's does not support them);
    # orders is a memoryview over the host's fmi2Integer (int32) array
    def fmi2_set_real_input_derivatives(self, vrs, orders, values):
        try:
            return self.b.set_input_derivatives(self._native_vrs(vrs),
                                                np.frombuffer(orders, dtype=np.int32),
                                                np.frombuffer(values, dtype=np.float64))
        except Exception as exc:
            return self.b.fail("fmi2SetRealInputDerivatives", exc, sticky=False)

    def fmi2_get_real_output_derivatives(self, vrs, orders, values):
        try:
            out, status = self.b.get_output_derivatives(self._native_vrs(vrs),
                                                        np.frombuffer(orders, dtype=np.int32))
            values.cast("d")[:] = np.ascontiguousarray(out, dtype=float)
            return status
        except Exception as exc:
            return self.b.fail("fmi2GetRealOutputDerivatives", exc, sticky=False)

    # -- FMU state: the whole binding state, data only ----------------------------------
    def _get_fmu_state(self):
        return self.b.get_state()

    def _set_fmu_state(self, state):
        # a rejected state is fmi2Error: FMI 2.0 has no Discard for fmi2SetFMUstate
        status = self.b.set_state(state)
        return 3 if status == 2 else status

    # pythonfmu calls these two on the class (static methods)
    @staticmethod
    def _fmu_state_to_bytes(state):
        return encode_state(state)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return state_from_bytes(data, "fmi2DeSerializeFMUstate")

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        units = sorted({v.unit for v in self.vars.values()
                        if isinstance(v, _UnitReal) and v.unit})
        if units:
            defs = Element("UnitDefinitions")
            for u in units:
                SubElement(defs, "Unit", {"name": u})
            pos = list(root).index(root.find("CoSimulation")) + 1
            root.insert(pos, defs)
        if self.b.stepped:
            outputs = root.find("ModelStructure").find("Outputs")
            if outputs is not None:      # plant outputs are states: no direct feedthrough
                for unknown in outputs:
                    unknown.set("dependencies", "")
        cs = root.find("CoSimulation")   # derivative capabilities (native binary: see build)
        if self.b.input_derivative_order:
            cs.set("canInterpolateInputs", "true")
        if self.b.output_derivative_order:
            cs.set("maxOutputDerivativeOrder", str(self.b.output_derivative_order))
        add_bounds(root, 2, self.b.bounds())
        return reproducible_xml(root, 2)


class PlantAdapter(_Adapter):
    """Plant FMU: input ``u``, outputs ``w``, ``x``, ``y``, ``x_inf`` (``eta``)."""

    ROLE = "plant"


class ControllerAdapter(_Adapter):
    """Controller FMU: inputs ``w``, ``x`` (z_j = j/M), output ``u`` (sampled, held)."""

    ROLE = "controller"


class SignalsAdapter(_Adapter):
    """Signal-source FMU of an example declaring the role ``signals`` (Example.fmu_roles):
    outputs evaluated at the communication points, e.g. r(t), d(t)."""

    ROLE = "signals"
