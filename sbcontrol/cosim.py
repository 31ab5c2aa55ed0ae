"""Closed loop through the plant and controller FMUs (fmpy), and the SSP writer.

Part of the application package (it imports fmpy and the FMU builder
:mod:`fmus.build`); the master algorithm itself is the core's
:func:`sbcontrol_core.loop.run_master`, driven here by the FMU I/O strategy :class:`FmuIO`.

Master algorithm (fixed communication step dt, Gauss-Seidel, identical to the
in-process loop of :mod:`sbcontrol_core.loop`): at t_k = k dt, k = 0..K,

1. read the plant outputs w, x, y, x_inf (eta) at t_k,
2. set them as controller inputs and read u_k (the controller FMU evaluates
   control(t_k, w, x) on the first read after its inputs changed),
3. record row k (diagnostics from the plant outputs, as in-process),
4. if k < K: set u_k on the plant, doStep(t_k, dt) on plant and controller.

With ``hold_order`` p > 0 (an input polynomial over the sample, parabolic n_w = 0)
the master also reads u', .., u^(p) at t_k from the controller
(fmi2GetRealOutputDerivatives) and hands them to the plant
(fmi2SetRealInputDerivatives) before its doStep, as the in-process loop does;
``hold_dt`` is set to dt.

``fast=True`` marshals through preallocated ctypes arrays and calls
fmi2GetReal/fmi2SetReal directly; ``fast=False`` uses fmpy's per-call
``getReal``/``setReal`` (list conversions each call).  Both give identical
numbers.
"""
from __future__ import annotations

import ctypes
import itertools
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

from sbcontrol_core.base import PlantOutputs, SbcontrolError
from sbcontrol_core.examples import plant_parameters, resolve_parameters
from sbcontrol_core.loop import Recorder, run_master, sample_count, with_hold_span

__all__ = ["run_fmu_closed_loop", "ensure_fmus", "FmuInstance", "FmuIO", "WiredFmuIO",
           "wiring", "write_ssp", "ssp_parameter_set", "parameter_assignments"]


def ensure_fmus(example, M=30, fmu_dir=None, module=None, extra_files=(), rebuild=False):
    """Paths {role: fmu} of ``example``'s FMUs at ``M``; (re)build if missing or stale."""
    from fmus import build
    out_dir = Path(fmu_dir) if fmu_dir is not None else build.default_build_dir(M)
    if rebuild or not build.is_fresh(example.name, out_dir, extra_files):
        build.build_example(example.name, M, out_dir, module=module, extra_files=extra_files)
    return build.fmu_paths(example.name, out_dir, module=module)  # {"plant": .., "controller": ..}


def parameter_assignments(example, values, role):
    """[(fmu variable name, value, is_integer)] for the parameters ``role`` reads."""
    from fmus.naming import parameter_names
    out = []
    spec = example.fmu_role(role)
    wanted = spec.parameter_names(example) if spec is not None else None
    for p in example.parameters:
        if (p.name not in wanted) if wanted is not None else p.target not in (role, "both"):
            continue
        vals = values[p.name] if p.size else (values[p.name],)
        for name, v in zip(parameter_names(p), vals):
            out.append((name, int(v) if p.integer else float(v), p.integer))
    return out


_COUNTER = itertools.count(1)
_LOG_SINKS = {}      # instance name -> message list of the live FmuInstance
_CALLBACKS = []


def _callbacks():
    """One process-wide fmi2CallbackFunctions with fmpy's formatting proxy.

    fmpy's native logger proxy keeps a single global pointer to the Python
    logger; per-instance callbacks would leave it dangling once an instance is
    gone (a later FMU's log message then crashes the process).  So one logger,
    kept alive forever, dispatches by instance name (others are printed as
    fmpy does).
    """
    if _CALLBACKS:
        return _CALLBACKS[0]
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    def _log(env, name, status, category, message):
        name = (name or b"").decode(errors="replace")
        entry = (int(status), (category or b"").decode(errors="replace"),
                 (message or b"").decode(errors="replace"))
        sink = _LOG_SINKS.get(name)
        if sink is not None:
            sink.append(entry)
        else:
            label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][min(entry[0], 5)]
            print(f"[{label}] {entry[2]}")

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(_log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(cb))
    except Exception:       # pragma: no cover - the proxy only formats varargs
        pass
    _CALLBACKS.append(cb)
    return cb


class FmuInstance:
    """One FMI 2 co-simulation instance through fmpy, with collected log messages."""

    def __init__(self, path, instance_name, unzip_root=None, logging_on=True):
        instance_name = f"{instance_name}#{next(_COUNTER)}"   # unique: routes the log
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        self.path = Path(path)
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages = []
        self._unzip = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="sbc_fmu_", dir=unzip_root))

        _LOG_SINKS[instance_name] = self.messages
        self._instance_name = instance_name
        self._callbacks = _callbacks()
        cb = self._callbacks
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        try:
            self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
        except Exception as exc:
            shutil.rmtree(self._unzip, ignore_errors=True)
            raise SbcontrolError(f"cannot instantiate {self.path.name}: {exc}; FMU log: "
                                 f"{[m for _, _, m in self.messages]}") from exc
        self._buffers = {}

    # -- plain fmpy calls -----------------------------------------------------------
    def call(self, what, *args, **kwargs):
        """fmpy call; non-OK status -> SbcontrolError with the FMU's log."""
        try:
            return getattr(self.fmu, what)(*args, **kwargs)
        except Exception as exc:
            log = "; ".join(m for _, _, m in self.messages[-5:])
            raise SbcontrolError(f"{self.md.modelName}.{what} failed: {exc}"
                                 + (f" -- FMU log: {log}" if log else "")) from exc

    def initialize(self, assignments=(), start_time=0.0):
        self.call("setupExperiment", startTime=start_time)
        reals = [(self.vr[n], v) for n, v, is_int in assignments if not is_int]
        ints = [(self.vr[n], v) for n, v, is_int in assignments if is_int]
        if reals:
            self.call("setReal", [r for r, _ in reals], [v for _, v in reals])
        if ints:
            self.call("setInteger", [r for r, _ in ints], [v for _, v in ints])
        self.call("enterInitializationMode")
        self.call("exitInitializationMode")
        errors = [m for s, _, m in self.messages if s >= 3]
        if errors:
            raise SbcontrolError(f"{self.md.modelName}: initialization failed: {errors[-1]}")

    def vrs(self, names):
        return [self.vr[n] for n in names]

    # -- fast path -----------------------------------------------------------------
    def raw(self, fname):
        """The ctypes function (argtypes set by fmpy): no status check, no call logging."""
        return self.fmu._functions[fname]

    def _marshal(self, names, fname):
        """(value references, count, ctypes buffer, numpy view of it, raw function)."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference
        n = len(names)
        vr = (fmi2ValueReference * n)(*self.vrs(names))
        buf = (fmi2Real * n)()
        return vr, n, buf, np.ctypeslib.as_array(buf), self.raw(fname)

    def fast_getter(self, names):
        """Callable returning a numpy view of the values of ``names`` (one FMI call)."""
        vr, n, buf, arr, get = self._marshal(names, "fmi2GetReal")
        comp = self.fmu.component

        def getter():
            get(comp, vr, n, buf)
            return arr
        self._buffers[id(getter)] = (vr, buf)
        return getter

    def fast_setter(self, names):
        """Callable setting the values of ``names`` from an array (one FMI call)."""
        vr, n, buf, arr, set_ = self._marshal(names, "fmi2SetReal")
        comp = self.fmu.component

        def setter(values):
            arr[:] = values
            set_(comp, vr, n, buf)
        self._buffers[id(setter)] = (vr, buf)
        return setter

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass
        shutil.rmtree(self._unzip, ignore_errors=True)
        _LOG_SINKS.pop(self._instance_name, None)


class FmuIO:
    """I/O strategy of :func:`sbcontrol_core.loop.run_master` through a plant and a
    controller FMU (Gauss-Seidel: the controller sees the plant outputs of t_k).

    ``fast=True`` marshals through preallocated ctypes arrays and calls
    fmi2GetReal/fmi2SetReal/fmi2DoStep directly; ``fast=False`` uses fmpy's
    ``getReal``/``setReal``/``doStep`` (list conversions each call).  Both give
    identical numbers.
    """

    def __init__(self, plant, ctrl, M, fast=True, hold_order=0):
        self.plant, self.ctrl = plant, ctrl
        names = [v.name for v in plant.md.modelVariables if v.causality == "output"]
        c_in = [v.name for v in ctrl.md.modelVariables if v.causality == "input"]
        u_names = [v.name for v in ctrl.md.modelVariables if v.causality == "output"]
        count = lambda pred: sum(1 for n in names if pred(n))
        n_x = count(lambda n: n.startswith("x[")) // (M + 1)
        self.sizes = {"n_w": count(lambda n: n.startswith("w[")), "n_x": n_x, "M": int(M),
                      "n_y": count(lambda n: n == "y" or n.startswith("y[")),
                      "n_eta": count(lambda n: n == "eta" or n.startswith("eta["))}
        if names != PlantOutputs.output_names(**self.sizes) or \
                c_in != names[:len(c_in)]:
            raise SbcontrolError(f"{plant.path.name} / {ctrl.path.name}: variables are not "
                                 f"in the order of PlantOutputs (rebuild the FMUs)")
        self.n_in = len(c_in)
        if fast:
            self._get_plant = plant.fast_getter(names)
            self._set_ctrl = ctrl.fast_setter(c_in)
            self._get_u = ctrl.fast_getter(u_names)
            self._set_u = plant.fast_setter(u_names)
            self._p_step, self._c_step = plant.raw("fmi2DoStep"), ctrl.raw("fmi2DoStep")
        else:
            p_vr, cin_vr = plant.vrs(names), ctrl.vrs(c_in)
            u_vr_c, u_vr_p = ctrl.vrs(u_names), plant.vrs(u_names)
            self._get_plant = lambda: np.array(plant.call("getReal", p_vr))
            self._set_ctrl = lambda v: ctrl.call("setReal", cin_vr, v.tolist())
            self._get_u = lambda: np.array(ctrl.call("getReal", u_vr_c))
            self._set_u = lambda u: plant.call("setReal", u_vr_p, u.tolist())
        self.fast = fast
        self._pass_derivatives = self._derivative_passing(u_names, int(hold_order))

    def _derivative_passing(self, u_names, p):
        """None, or a callable that copies u^(1..p)(t_k) from the controller to the plant."""
        if not p:
            return None
        check_derivative_capabilities(self.plant.md, self.ctrl.md, p)
        vr_c = [v for v in self.ctrl.vrs(u_names) for _ in range(p)]
        vr_p = [v for v in self.plant.vrs(u_names) for _ in range(p)]
        orders = list(range(1, p + 1)) * len(u_names)

        def pass_derivatives():
            d = self.ctrl.call("getRealOutputDerivatives", vr_c, orders)
            self.plant.call("setRealInputDerivatives", vr_p, orders, d)
        return pass_derivatives

    def outputs(self):
        return PlantOutputs.from_vector(self._get_plant().copy(), **self.sizes)

    def control(self, t, out):
        self._set_ctrl(np.concatenate([np.ravel(out.w), np.ravel(out.x)]))
        u = self._get_u().copy()
        if not np.all(np.isfinite(u)):
            raise SbcontrolError(f"controller FMU returned u = {u.tolist()} at t = {t}: "
                                 f"{self.ctrl.messages[-1:]}")
        return u

    def step(self, t, u, dt):
        self._set_u(u)
        if self._pass_derivatives is not None:
            self._pass_derivatives()
        if self.fast:
            st = self._p_step(self.plant.fmu.component, t, dt, 1)
            sc = self._c_step(self.ctrl.fmu.component, t, dt, 1)
            if st or sc:
                raise SbcontrolError(
                    f"doStep at t = {t} failed (plant {st}, controller {sc}): "
                    f"{(self.plant.messages + self.ctrl.messages)[-2:]}")
        else:
            self.plant.call("doStep", currentCommunicationPoint=t, communicationStepSize=dt)
            self.ctrl.call("doStep", currentCommunicationPoint=t, communicationStepSize=dt)


def check_derivative_capabilities(plant_md, ctrl_md, p):
    """SbcontrolError unless the FMUs can pass an input polynomial of degree ``p``."""
    c_max = int(ctrl_md.coSimulation.maxOutputDerivativeOrder or 0)
    if c_max < p or not plant_md.coSimulation.canInterpolateInputs:
        raise SbcontrolError(
            f"hold_order = {p} needs a controller FMU with maxOutputDerivativeOrder >= {p} "
            f"(has {c_max}) and a plant FMU with canInterpolateInputs "
            f"(has {plant_md.coSimulation.canInterpolateInputs}): rebuild the FMUs with the "
            f"native binary (a C compiler; not SBCONTROL_STOCK_BINARY=1)")


def wiring(mds):
    """Connections of FMUs wired by name: {(role, input): (source role, output)}.

    ``mds``: {role: fmpy model description}.  Every input must be the output of the
    same name of exactly one other FMU."""
    outs = {r: {v.name for v in md.modelVariables if v.causality == "output"}
            for r, md in mds.items()}
    conn = {}
    for role, md in mds.items():
        for v in md.modelVariables:
            if v.causality != "input":
                continue
            src = [r for r in mds if r != role and v.name in outs[r]]
            if len(src) != 1:
                raise SbcontrolError(f"input {role}.{v.name} must be the output of exactly one "
                                     f"other FMU, found {src}")
            conn[(role, v.name)] = (src[0], v.name)
    return conn


class WiredFmuIO:
    """I/O strategy of :func:`sbcontrol_core.loop.run_master` through the FMUs of an
    example with ``fmu_roles`` (e.g. plant, controller, signals), wired by name
    (:func:`wiring`); Gauss-Seidel like :class:`FmuIO`:

    at t_k read the sampled FMUs without inputs (signal sources) and the stepped ones
    (plants: no direct feedthrough), set the other sampled FMUs' (controllers') inputs
    and read their outputs; the step sets the stepped FMUs' inputs from the values of
    t_k (held over the step) and steps every FMU.  The controller role's ``estimates``
    hook turns its monitoring outputs into the diagnostics' ``estimates``.
    """

    def __init__(self, example, instances, M, fast=True):
        self.example, self.inst, self.M = example, dict(instances), int(M)
        mds = {r: i.md for r, i in self.inst.items()}
        self.conn = wiring(mds)
        self.outs = {r: [v.name for v in md.modelVariables if v.causality == "output"]
                     for r, md in mds.items()}
        self.ins = {r: [v.name for v in md.modelVariables if v.causality == "input"]
                    for r, md in mds.items()}
        stepped = {r for r in self.inst
                   if (example.fmu_role(r).step is not None if example.fmu_role(r)
                       else r == "plant")}
        self.first = [r for r in self.inst if r in stepped or not self.ins[r]]
        self.later = [r for r in self.inst if r not in self.first]
        self.stepped = [r for r in self.inst if r in stepped]
        pos = {r: {n: k for k, n in enumerate(self.outs[r])} for r in self.inst}
        # inputs of role r: (source role, index array into its outputs), in input order
        self.src = {r: [(self.conn[(r, n)][0], pos[self.conn[(r, n)][0]][n]) for n in self.ins[r]]
                    for r in self.inst}
        plant_names = self.outs["plant"]
        count = lambda pred: sum(1 for n in plant_names if pred(n))
        self.sizes = {"n_w": count(lambda n: n.startswith("w[")),
                      "n_x": count(lambda n: n.startswith("x[")) // (self.M + 1), "M": self.M,
                      "n_y": count(lambda n: n == "y" or n.startswith("y[")),
                      "n_eta": count(lambda n: n == "eta" or n.startswith("eta["))}
        if plant_names[:len(PlantOutputs.output_names(**self.sizes))] != \
                PlantOutputs.output_names(**self.sizes):
            raise SbcontrolError("plant FMU outputs are not in the order of PlantOutputs")
        self.n_plant = len(PlantOutputs.output_names(**self.sizes))
        c_outs = self.outs["controller"]
        self.u_idx = np.array([k for k, n in enumerate(c_outs) if n == "u" or n.startswith("u[")])
        self.spec_c = example.fmu_role("controller")
        self.vals = {}
        self.estimates = None
        self.fast = fast
        if fast:
            self._get = {r: i.fast_getter(self.outs[r]) for r, i in self.inst.items()}
            self._set = {r: i.fast_setter(self.ins[r]) for r, i in self.inst.items() if self.ins[r]}
            self._do = {r: (i.raw("fmi2DoStep"), i.fmu.component) for r, i in self.inst.items()}
        else:
            self._get = {r: (lambda i=i, vr=i.vrs(self.outs[r]): np.array(i.call("getReal", vr)))
                         for r, i in self.inst.items()}
            self._set = {r: (lambda v, i=i, vr=i.vrs(self.ins[r]): i.call("setReal", vr, list(map(float, v))))
                         for r, i in self.inst.items() if self.ins[r]}

    def _gather(self, r):
        return np.array([self.vals[src][k] for src, k in self.src[r]], dtype=float)

    def outputs(self):
        for r in self.first:
            self.vals[r] = np.array(self._get[r](), dtype=float)
        return PlantOutputs.from_vector(self.vals["plant"][:self.n_plant], **self.sizes)

    def control(self, t, out):
        for r in self.later:
            self._set[r](self._gather(r))
            self.vals[r] = np.array(self._get[r](), dtype=float)
        c = self.vals["controller"]
        u = c[self.u_idx].copy()
        if not np.all(np.isfinite(u)):
            raise SbcontrolError(f"controller FMU returned u = {u.tolist()} at t = {t}: "
                                 f"{self.inst['controller'].messages[-1:]}")
        if self.spec_c is not None and self.spec_c.estimates is not None:
            groups = {}
            for k, n in enumerate(self.outs["controller"]):
                groups.setdefault(n.split("[")[0], []).append(c[k])
            self.estimates = self.spec_c.estimates(
                {g: np.array(v) for g, v in groups.items()}, self.M)
        return u

    def step(self, t, u, dt):
        for r in self.stepped:
            if self.ins[r]:
                self._set[r](self._gather(r))
        for r in self.first + self.later:
            if self.fast:
                fn, comp = self._do[r]
                st = fn(comp, t, dt, 1)
                if st:
                    raise SbcontrolError(f"{r}: doStep at t = {t} failed ({st}): "
                                         f"{self.inst[r].messages[-2:]}")
            else:
                self.inst[r].call("doStep", currentCommunicationPoint=t,
                                  communicationStepSize=dt)


def _check_fmu_parameters(example, values):
    """Reject non-default values of parameters no FMU of the loop reads."""
    read = set()
    for role in _roles(example):
        read.update(n for n, _, _ in parameter_assignments(example, values, role))
    from fmus.naming import parameter_names
    for p in example.parameters:
        names = parameter_names(p)
        unread = p.target == "in-process" or (example.fmu_roles and not set(names) & read)
        if unread and values[p.name] != p.validate(p.default):
            raise SbcontrolError(f"parameter {p.name} is not read by the FMUs (in-process "
                                 f"only); the FMU loop runs with its default {p.default!r}")


def _roles(example):
    extra = [r.name for r in (example.fmu_roles or ()) if r.name not in ("plant", "controller")]
    return ["plant", "controller"] + extra


def run_fmu_closed_loop(example, t_end=None, dt=None, M=30, params=None, progress=None,
                        fmu_dir=None, fast=True, module=None, extra_files=(),
                        plant_params=None):
    """Sampled closed loop of ``example`` through its FMUs (see module docstring).

    Same signature and result as :func:`sbcontrol_core.loop.run_closed_loop`
    (``settings["mode"] == "fmu"``); FMUs are taken from ``fmu_dir`` (default
    ``fmus/build/M<M>``) and built first if missing or stale.  ``plant_params``: the
    plant FMU's own values of physical parameters (the other FMUs get ``params``).
    """
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    K = sample_count(t_end, dt)
    values = with_hold_span(example, resolve_parameters(example, params), params, dt)
    plant_values = plant_parameters(example, values, plant_params)
    _check_fmu_parameters(example, values)
    _check_fmu_parameters(example, plant_values)
    paths = ensure_fmus(example, M, fmu_dir, module=module, extra_files=extra_files)
    if values.get("hold_order", 0) and not example.fmu_roles:   # refuse before loading
        from fmpy import read_model_description
        check_derivative_capabilities(read_model_description(str(paths["plant"])),
                                      read_model_description(str(paths["controller"])),
                                      int(values["hold_order"]))
    if example.fmu_roles:
        roles, make_io = _roles(example), (lambda inst: WiredFmuIO(example, inst, M, fast))
    else:
        roles = ["plant", "controller"]
        make_io = lambda inst: FmuIO(inst["plant"], inst["controller"], M, fast,  # noqa: E731
                                     values.get("hold_order", 0))
    inst = {}
    try:
        for role in roles:
            inst[role] = FmuInstance(paths[role], role)
        for role, i in inst.items():
            i.initialize(parameter_assignments(
                example, plant_values if role == "plant" else values, role))
        rec = run_master(make_io(inst), Recorder(example, values, K, dt, progress,
                                                 label=f"{example.name} (FMU)"), dt)
    except SbcontrolError:
        raise
    except Exception as exc:
        raise SbcontrolError(f"FMU closed loop failed: {type(exc).__name__}: {exc}") from exc
    finally:
        for i in inst.values():
            i.close()
    return rec.result({"t_end": float(t_end), "dt": float(dt), "M": int(M), "params": values,
                       "plant_params": plant_values, "mode": "fmu", "fmus": {r: str(p) for r, p in paths.items()},
                       "marshalling": "fast" if fast else "fmpy"})


# ---------------------------------------------------------------------------- SSP
_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
ET.register_namespace("ssc", _SSC)
ET.register_namespace("ssd", _SSD)
ET.register_namespace("ssv", _SSV)


def _xml_bytes(root):
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _ssv(assignments):
    """A ParameterSet (.ssv) document of [(name, value, is_integer)]."""
    root = ET.Element(f"{{{_SSV}}}ParameterSet", {"version": "1.0", "name": "parameters"})
    params = ET.SubElement(root, f"{{{_SSV}}}Parameters")
    for name, value, is_int in assignments:
        p = ET.SubElement(params, f"{{{_SSV}}}Parameter", {"name": name})
        if is_int:
            ET.SubElement(p, f"{{{_SSV}}}Integer", {"value": str(int(value))})
        else:
            ET.SubElement(p, f"{{{_SSV}}}Real", {"value": repr(float(value))})
    return _xml_bytes(root)


def ssp_parameter_set(example, values):
    """fmpy.ssp ParameterSet of the closed loop (fmpy.ssp ignores SSD ParameterBindings)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet
    ps = ParameterSet(name="parameters")
    for role in _roles(example):
        for name, value, is_int in parameter_assignments(example, values, role):
            p = Parameter(name=f"{role}.{name}")
            p.type, p.value = ("Integer" if is_int else "Real"), value
            ps.parameters.append(p)
    return ps


def write_ssp(example, path, M=30, params=None, fmu_dir=None, t_end=None, dt=None,
              module=None, extra_files=()):
    """Write an SSP 1.0 archive of the closed loop plant <-> controller.

    SystemStructure.ssd: components ``plant`` and ``controller``
    (resources/plant.fmu, resources/controller.fmu), connections plant.w/x ->
    controller.w/x and controller.u -> plant.u, one ParameterBinding per
    component referencing ``resources/<role>.ssv``, DefaultExperiment.  An example with
    ``fmu_roles`` gets one component per role (e.g. also ``signals``), wired by name
    (:func:`wiring`).
    """
    values = resolve_parameters(example, params)
    paths = ensure_fmus(example, M, fmu_dir, module=module, extra_files=extra_files)
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    from fmpy import read_model_description
    mds = {r: read_model_description(str(p)) for r, p in paths.items()}

    root = ET.Element(f"{{{_SSD}}}SystemStructureDescription",
                      {"version": "1.0", "name": f"sbcontrol_{example.name}_closed_loop"})
    system = ET.SubElement(root, f"{{{_SSD}}}System",
                           {"name": "closed_loop", "description": example.description})
    elements = ET.SubElement(system, f"{{{_SSD}}}Elements")
    for role in _roles(example):
        comp = ET.SubElement(elements, f"{{{_SSD}}}Component",
                             {"name": role, "type": "application/x-fmu-sharedlibrary",
                              "source": f"resources/{role}.fmu"})
        conns = ET.SubElement(comp, f"{{{_SSD}}}Connectors")
        for v in mds[role].modelVariables:
            if v.causality in ("input", "output"):
                c = ET.SubElement(conns, f"{{{_SSD}}}Connector",
                                  {"name": v.name, "kind": v.causality})
                ET.SubElement(c, f"{{{_SSC}}}Real",
                              {"unit": v.unit} if getattr(v, "unit", None) else {})
        binds = ET.SubElement(comp, f"{{{_SSD}}}ParameterBindings")
        ET.SubElement(binds, f"{{{_SSD}}}ParameterBinding", {"source": f"resources/{role}.ssv"})
    if example.fmu_roles:     # wired by name (e.g. signals -> plant.d, controller.r)
        pairs = [(src, (role, name)) for (role, name), src in wiring(mds).items()]
    else:
        c_inputs = [v.name for v in mds["controller"].modelVariables if v.causality == "input"]
        u_names = [v.name for v in mds["controller"].modelVariables if v.causality == "output"]
        pairs = ([(("plant", n), ("controller", n)) for n in c_inputs]
                 + [(("controller", n), ("plant", n)) for n in u_names])
    connections = ET.SubElement(system, f"{{{_SSD}}}Connections")
    for (a, av), (b, bv) in pairs:
        ET.SubElement(connections, f"{{{_SSD}}}Connection",
                      {"startElement": a, "startConnector": av, "endElement": b,
                       "endConnector": bv})
    units = sorted({v.unit for md in mds.values() for v in md.modelVariables
                    if getattr(v, "unit", None)})
    if units:
        unit_defs = ET.SubElement(root, f"{{{_SSD}}}Units")
        for u in units:
            ET.SubElement(ET.SubElement(unit_defs, f"{{{_SSC}}}Unit", {"name": u}),
                          f"{{{_SSC}}}BaseUnit")
    ET.SubElement(root, f"{{{_SSD}}}DefaultExperiment",
                  {"startTime": "0.0", "stopTime": repr(float(t_end))})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", _xml_bytes(root))
        for role, p in paths.items():
            z.write(p, f"resources/{role}.fmu")
            z.writestr(f"resources/{role}.ssv",
                       _ssv(parameter_assignments(example, values, role)))
    return path
