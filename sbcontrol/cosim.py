"""Closed loop through the plant and controller FMUs (fmpy), and the SSP writer.

The only module of ``sbcontrol_core`` that imports FMI tooling (fmpy, the FMU
builder in :mod:`fmus.build`).

Master algorithm (fixed communication step dt, Gauss-Seidel, identical to the
in-process loop of :mod:`sbcontrol_core.loop`): at t_k = k dt, k = 0..K,

1. read the plant outputs w, x, y, x_inf (eta) at t_k,
2. set them as controller inputs and read u_k (the controller FMU evaluates
   control(t_k, w, x) on the first read after its inputs changed),
3. record row k (diagnostics from the plant outputs, as in-process),
4. if k < K: set u_k on the plant, doStep(t_k, dt) on plant and controller.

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
import time as _time
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import resolve_parameters
from sbcontrol_core.loop import Recorder, sample_count

__all__ = ["run_fmu_closed_loop", "ensure_fmus", "FmuInstance", "write_ssp",
           "ssp_parameter_set", "parameter_assignments"]


def ensure_fmus(example, M=30, fmu_dir=None, module=None, extra_files=(), rebuild=False):
    """Paths {role: fmu} of ``example``'s FMUs at ``M``; (re)build if missing or stale."""
    from fmus import build
    out_dir = Path(fmu_dir) if fmu_dir is not None else build.default_build_dir(M)
    if rebuild or not build.is_fresh(example.name, out_dir, extra_files):
        build.build_example(example.name, M, out_dir, module=module, extra_files=extra_files)
    return build.fmu_paths(example.name, out_dir)


def parameter_assignments(example, values, role):
    """[(fmu variable name, value, is_integer)] for the parameters ``role`` reads."""
    from fmus.naming import parameter_names
    out = []
    for p in example.parameters:
        if p.target not in (role, "both"):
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

    def fast_getter(self, names):
        """Callable returning a numpy view of the values of ``names`` (one FMI call)."""
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference
        n = len(names)
        vr = (fmi2ValueReference * n)(*self.vrs(names))
        buf = (fmi2Real * n)()
        arr = np.ctypeslib.as_array(buf)
        get, comp = self.raw("fmi2GetReal"), self.fmu.component

        def getter():
            get(comp, vr, n, buf)
            return arr
        self._buffers[id(getter)] = (vr, buf)
        return getter

    def fast_setter(self, names):
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference
        n = len(names)
        vr = (fmi2ValueReference * n)(*self.vrs(names))
        buf = (fmi2Real * n)()
        arr = np.ctypeslib.as_array(buf)
        set_, comp = self.raw("fmi2SetReal"), self.fmu.component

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


def _as_slice(index):
    """A contiguous index list as a slice (views instead of fancy-index copies)."""
    if index and list(index) == list(range(index[0], index[0] + len(index))):
        return slice(index[0], index[0] + len(index))
    return np.asarray(index, dtype=int)


def run_fmu_closed_loop(example, t_end=None, dt=None, M=30, params=None, progress=None,
                        fmu_dir=None, fast=True, module=None, extra_files=()):
    """Sampled closed loop of ``example`` through its FMUs (see module docstring).

    Same signature and result as :func:`sbcontrol_core.loop.run_closed_loop`
    (``settings["mode"] == "fmu"``); FMUs are taken from ``fmu_dir`` (default
    ``fmus/build/M<M>``) and built first if missing or stale.
    """
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    K = sample_count(t_end, dt)
    values = resolve_parameters(example, params)
    paths = ensure_fmus(example, M, fmu_dir, module=module, extra_files=extra_files)
    plant = FmuInstance(paths["plant"], "plant")
    ctrl = None
    try:
        ctrl = FmuInstance(paths["controller"], "controller")
        plant.initialize(parameter_assignments(example, values, "plant"))
        ctrl.initialize(parameter_assignments(example, values, "controller"))
        names = [v.name for v in plant.md.modelVariables if v.causality == "output"]
        c_in = [v.name for v in ctrl.md.modelVariables if v.causality == "input"]
        u_names = [v.name for v in ctrl.md.modelVariables if v.causality == "output"]
        idx = {n: i for i, n in enumerate(names)}
        w_idx = [idx[n] for n in names if n.startswith("w[")]
        x_idx = [idx[n] for n in names if n.startswith("x[")]
        y_idx = [idx[n] for n in names if n == "y" or n.startswith("y[")]
        eta_idx = [idx[n] for n in names if n == "eta" or n.startswith("eta[")]
        cin_idx = _as_slice([idx[n] for n in c_in])
        w_idx, x_idx, y_idx = _as_slice(w_idx), _as_slice(x_idx), _as_slice(y_idx)
        has_eta = bool(eta_idx)
        eta_idx = _as_slice(eta_idx) if has_eta else None
        n_x = len([n for n in names if n.startswith("x[")]) // (M + 1)
        if fast:
            get_plant = plant.fast_getter(names)
            set_ctrl = ctrl.fast_setter(c_in)
            get_u = ctrl.fast_getter(u_names)
            set_u = plant.fast_setter(u_names)
            p_step, c_step = plant.raw("fmi2DoStep"), ctrl.raw("fmi2DoStep")
            p_comp, c_comp = plant.fmu.component, ctrl.fmu.component
        else:
            p_vr, cin_vr = plant.vrs(names), ctrl.vrs(c_in)
            u_vr_c, u_vr_p = ctrl.vrs(u_names), plant.vrs(u_names)
        rec = Recorder(example, values, K, dt, progress, label=f"{example.name} (FMU)")
        times = rec.times
        for k in range(K + 1):
            if fast:
                y = get_plant().copy()
                c0 = _time.perf_counter()
                set_ctrl(y[cin_idx])
                u = get_u().copy()
                rec.controller_time += _time.perf_counter() - c0
            else:
                y = np.array(plant.call("getReal", p_vr))
                c0 = _time.perf_counter()
                ctrl.call("setReal", cin_vr, y[cin_idx].tolist())
                u = np.array(ctrl.call("getReal", u_vr_c))
                rec.controller_time += _time.perf_counter() - c0
            if not np.all(np.isfinite(u)):
                raise SbcontrolError(f"controller FMU returned u = {u.tolist()} at t = "
                                     f"{times[k]}: {ctrl.messages[-1:]}")
            out = {"w": y[w_idx], "x": y[x_idx].reshape(n_x, M + 1), "y": y[y_idx],
                   "x_inf": float(y[idx["x_inf"]])}
            if has_eta:
                out["eta"] = y[eta_idx]
            rec.record(k, out, u)
            if k < K:
                if fast:
                    set_u(u)
                    st = p_step(p_comp, times[k], dt, 1)
                    sc = c_step(c_comp, times[k], dt, 1)
                    if st or sc:
                        raise SbcontrolError(
                            f"doStep at t = {times[k]} failed (plant {st}, controller {sc}): "
                            f"{(plant.messages + ctrl.messages)[-2:]}")
                else:
                    plant.call("setReal", u_vr_p, u.tolist())
                    plant.call("doStep", currentCommunicationPoint=times[k],
                               communicationStepSize=dt)
                    ctrl.call("doStep", currentCommunicationPoint=times[k],
                              communicationStepSize=dt)
    except SbcontrolError:
        raise
    except Exception as exc:
        raise SbcontrolError(f"FMU closed loop failed: {type(exc).__name__}: {exc}") from exc
    finally:
        plant.close()
        if ctrl is not None:
            ctrl.close()
    return rec.result({"t_end": float(t_end), "dt": float(dt), "M": int(M), "params": values,
                       "mode": "fmu", "fmus": {r: str(p) for r, p in paths.items()},
                       "marshalling": "fast" if fast else "fmpy"})


# ---------------------------------------------------------------------------- SSP
def _ssv(assignments, prefix=""):
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             '<ssv:ParameterSet xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
             'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
             'version="1.0" name="parameters">', "  <ssv:Parameters>"]
    for name, value, is_int in assignments:
        kind = f'<ssv:Integer value="{int(value)}"/>' if is_int else \
            f'<ssv:Real value="{float(value)!r}"/>'
        lines.append(f"    <ssv:Parameter name={quoteattr(prefix + name)}>{kind}</ssv:Parameter>")
    lines += ["  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


def ssp_parameter_set(example, values):
    """fmpy.ssp ParameterSet of the closed loop (fmpy.ssp ignores SSD ParameterBindings)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet
    ps = ParameterSet(name="parameters")
    for role in ("plant", "controller"):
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
    component referencing ``resources/<role>.ssv``, DefaultExperiment.
    """
    values = resolve_parameters(example, params)
    paths = ensure_fmus(example, M, fmu_dir, module=module, extra_files=extra_files)
    t_end = example.t_end if t_end is None else t_end
    dt = example.dt if dt is None else dt
    from fmpy import read_model_description
    mds = {r: read_model_description(str(p)) for r, p in paths.items()}

    def connectors(md):
        out = []
        for v in md.modelVariables:
            if v.causality in ("input", "output"):
                unit = f' unit={quoteattr(v.unit)}' if getattr(v, "unit", None) else ""
                out.append(f'        <ssd:Connector name={quoteattr(v.name)} kind="{v.causality}">'
                           f'<ssc:Real{unit}/></ssd:Connector>')
        return out

    c_inputs = [v.name for v in mds["controller"].modelVariables if v.causality == "input"]
    u_names = [v.name for v in mds["controller"].modelVariables if v.causality == "output"]
    conns = [(("plant", n), ("controller", n)) for n in c_inputs] + \
            [(("controller", n), ("plant", n)) for n in u_names]
    units = sorted({v.unit for md in mds.values() for v in md.modelVariables
                    if getattr(v, "unit", None)})
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             '<ssd:SystemStructureDescription '
             'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
             'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
             f'version="1.0" name="sbcontrol_{example.name}_closed_loop">',
             f'  <ssd:System name="closed_loop" description={quoteattr(example.description)}>',
             "    <ssd:Elements>"]
    for role in ("plant", "controller"):
        lines.append(f'      <ssd:Component name="{role}" type="application/x-fmu-sharedlibrary" '
                     f'source="resources/{role}.fmu">')
        lines.append("        <ssd:Connectors>")
        lines += ["  " + c for c in connectors(mds[role])]
        lines.append("        </ssd:Connectors>")
        lines.append("        <ssd:ParameterBindings>")
        lines.append(f'          <ssd:ParameterBinding source="resources/{role}.ssv"/>')
        lines.append("        </ssd:ParameterBindings>")
        lines.append("      </ssd:Component>")
    lines.append("    </ssd:Elements>")
    lines.append("    <ssd:Connections>")
    for (a, av), (b, bv) in conns:
        lines.append(f'      <ssd:Connection startElement="{a}" startConnector={quoteattr(av)} '
                     f'endElement="{b}" endConnector={quoteattr(bv)}/>')
    lines.append("    </ssd:Connections>")
    lines.append("  </ssd:System>")
    if units:
        lines.append("  <ssd:Units>")
        lines += [f'    <ssc:Unit name={quoteattr(u)}><ssc:BaseUnit/></ssc:Unit>' for u in units]
        lines.append("  </ssd:Units>")
    lines.append(f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{float(t_end)!r}"/>')
    lines.append("</ssd:SystemStructureDescription>")
    lines.append("")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", "\n".join(lines))
        for role, p in paths.items():
            z.write(p, f"resources/{role}.fmu")
            z.writestr(f"resources/{role}.ssv",
                       _ssv(parameter_assignments(example, values, role)))
    return path
