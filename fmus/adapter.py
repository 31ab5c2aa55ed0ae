"""FMI 2.0 co-simulation adapter (pythonfmu): variable registration only.

A generated slave module (see :mod:`fmus.build`) subclasses :class:`CoSimulation2`
and sets ``ROLE`` (an FMU role of the example: plant, controller, signals, ...),
``EXAMPLE``, ``EXAMPLE_MODULE``, ``M`` and ``LAYOUT``.  Every FMI call is delegated
to the role's binding (:func:`fmus.binding.make_binding`: semantics, errors,
state); this module maps pythonfmu's calls onto it and registers one scalar
variable per binding entry (value reference = index).  Exceptions are caught in one
place, the :func:`~fmus.binding.fmi_call` decorator.
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

import numpy as np

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu import Integer, Real
from pythonfmu.enums import Fmi2Status

from .binding import ERROR, OK, fmi_call, make_binding, weak_logger
from .model_description import add_bounds, reproducible_xml
from .state import StateBytes

__all__ = ["CoSimulation2"]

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


def _nans(self, status, vrs, *rest):
    return [float("nan")] * len(vrs)


def _zeros(self, status, vrs, *rest):
    return [0] * len(vrs)


class CoSimulation2(StateBytes, Fmi2Slave):
    """FMI 2 co-simulation FMU of one role of an example (set by the generated slave)."""

    DESERIALIZE = "fmi2DeSerializeFMUstate"
    ROLE = ""
    EXAMPLE = None
    EXAMPLE_MODULE = None
    M = None          # set by the generated slave, as ROLE, EXAMPLE, LAYOUT
    LAYOUT = None
    author = "sbcontrol"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = type(self).__name__
        # no reference cycle through the adapter (getters, setters and the log callback
        # hold the binding or a weak reference): fmi2FreeInstance frees the core at once
        self.b = make_binding(self.EXAMPLE, self.EXAMPLE_MODULE, self.ROLE, self.M,
                              self.LAYOUT, weak_logger(self, _STATUS))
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

    @fmi_call("fmi2GetReal", on_error=_nans)
    def get_real(self, vrs):
        return self.b.get(vrs, True)[0].tolist()

    @fmi_call("fmi2GetInteger", on_error=_zeros)
    def get_integer(self, vrs):
        return [int(v) if v == v else 0 for v in self.b.get(vrs, False)[0]]

    @fmi_call("fmi2SetReal")
    def set_real(self, vrs, values):
        return self.b.set(vrs, values, True)

    @fmi_call("fmi2SetInteger")
    def set_integer(self, vrs, values):
        return self.b.set(vrs, values, False)

    @fmi_call("fmi2DoStep", on_error=lambda self, status, *args: False, sticky=None)
    def do_step(self, current_time, step_size):
        return self.b.do_step(current_time, step_size) == OK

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

    # get / set: the host's bytes are the lookup key (a cache hit converts nothing)
    @fmi_call("fmi2GetReal")
    def fmi2_get_real_into(self, vrs, values):
        out, status = self.b.get(vrs.cast("I"), True, bytes(vrs))
        values.cast("d")[:] = np.ascontiguousarray(out, dtype=float)
        return status

    @fmi_call("fmi2SetReal")
    def fmi2_set_real_from(self, vrs, values):
        return self.b.set(vrs.cast("I"), values.cast("d"), True, bytes(vrs))

    # shared buffers (fmus/native/sbc_native.h SbcShared): the binary copies the per-step
    # Real values and derivatives itself and calls _sbc_refresh before reading outputs
    # whose inputs changed
    def _sbc_shared_buffers(self):
        return self.b.shared_buffers()

    @fmi_call("reading the outputs", on_error=lambda self, status: ERROR)
    def _sbc_refresh(self):
        return self.b.refresh()

    # input / output derivatives (native binary only: pythonfmu's does not support them);
    # orders is a memoryview over the host's fmi2Integer (int32) array
    @fmi_call("fmi2SetRealInputDerivatives")
    def fmi2_set_real_input_derivatives(self, vrs, orders, values):
        return self.b.set_input_derivatives(self._native_vrs(vrs),
                                            np.frombuffer(orders, dtype=np.int32),
                                            np.frombuffer(values, dtype=np.float64))

    @fmi_call("fmi2GetRealOutputDerivatives")
    def fmi2_get_real_output_derivatives(self, vrs, orders, values):
        out, status = self.b.get_output_derivatives(self._native_vrs(vrs),
                                                    np.frombuffer(orders, dtype=np.int32))
        values.cast("d")[:] = np.ascontiguousarray(out, dtype=float)
        return status

    # -- FMU state: the whole binding state, data only ----------------------------------
    def _get_fmu_state(self):
        return self.b.get_state()

    def _set_fmu_state(self, state):
        # a rejected state is fmi2Error: FMI 2.0 has no Discard for fmi2SetFMUstate
        status = self.b.set_state(state)
        return ERROR if status != OK else status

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
        if self.b.role.stepped:
            outputs = root.find("ModelStructure").find("Outputs")
            if outputs is not None:      # plant outputs are states: no direct feedthrough
                for unknown in outputs:
                    unknown.set("dependencies", "")
        cs = root.find("CoSimulation")   # derivative capabilities (native binary: see build)
        if self.b.derivative_order:
            if self.b.role.stepped:
                cs.set("canInterpolateInputs", "true")
            else:
                cs.set("maxOutputDerivativeOrder", str(self.b.derivative_order))
        add_bounds(root, 2, self.b.bounds())
        return reproducible_xml(root, 2)
