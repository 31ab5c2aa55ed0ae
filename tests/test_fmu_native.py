"""The native FMI 2.0 CS binary (fmus/native/fmi2_cs.c) in place of pythonfmu's.

Same numbers as the stock binary (fmpy simulate_fmu, FMU2Slave loop), fresh
processes and the native C host exit with their own status, and every
state-machine / resource-URI / FMU-state case returns the status FMI 2.0
prescribes (checked through the raw C API with ctypes).
"""
from __future__ import annotations

import ctypes as C
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmu_support import REAL, TESTS, built, example, has_example, host_unzipped, tmpdir
from native_support import (HOST_SCRIPT, RawCalls, check_deserialize_reuses_the_state,
                            check_double_free_is_an_error, check_every_bit_flip_rejected,
                            check_state_bytes_rejected, check_sys_path_stable, need_compiler,
                            run_fresh_processes, slave_class, stock_build, stock_numbers, unzip)

pytestmark = [pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet"),
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux64 only")]

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
DO_STEP_STATUS, PENDING_STATUS, LAST_SUCCESSFUL_TIME, TERMINATED = range(4)
CO_SIMULATION, MODEL_EXCHANGE = 1, 0


_NATIVE = {}
_STOCK = {}


def stock_fmus():
    """{role: path} of csl2024 FMUs with pythonfmu's stock binary (SBCONTROL_STOCK_BINARY=1:
    the builder otherwise installs the native one), built once into their own folder."""
    if not _STOCK:
        _STOCK.update(stock_build(REAL, 30, tmpdir() / "stock"))
    return dict(_STOCK)


def native_fmus():
    """{role: path} of csl2024 FMUs as the builder makes them (native binary installed by
    fmus.build.build_example, with build_info.json): the session's build of
    fmu_support.built, which the C hosts of test_fmu_hosts.py run too (one unzip)."""
    need_compiler()
    if not _NATIVE:
        from fmus.build import native_binary_wanted
        assert native_binary_wanted(2), "SBCONTROL_STOCK_BINARY is set"
        _NATIVE.update(built(REAL, 30))                                 # installs the binary
    return dict(_NATIVE)


# ------------------------------------------------------------------- raw C API
LOGGER = C.CFUNCTYPE(None, C.c_void_p, C.c_char_p, C.c_int, C.c_char_p, C.c_char_p)


class Callbacks(C.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", C.c_void_p), ("freeMemory", C.c_void_p),
                ("stepFinished", C.c_void_p), ("componentEnvironment", C.c_void_p)]


class Raw(RawCalls):
    """One instance of an unzipped native FMU, called through ctypes (statuses as ints)."""

    API = {"reset": "fmi2Reset", "get_state": "fmi2GetFMUstate", "set_state": "fmi2SetFMUstate",
           "free_state": "fmi2FreeFMUstate", "size": "fmi2SerializedFMUstateSize",
           "serialize": "fmi2SerializeFMUstate", "deserialize": "fmi2DeSerializeFMUstate",
           "free": "fmi2FreeInstance"}

    def __init__(self, folder, guid=None, uri=None, fmu_type=CO_SIMULATION, name="raw"):
        from fmpy import read_model_description
        self.folder = Path(folder)
        self.md = read_model_description(str(self.folder / "modelDescription.xml"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        ident = self.md.coSimulation.modelIdentifier
        self.lib = C.CDLL(str(self.folder / "binaries" / "linux64" / f"{ident}.so"))
        self._protos()
        self.messages = []
        self._logger = LOGGER(lambda env, inst, status, cat, msg: self.messages.append(
            (status, (cat or b"").decode(), (msg or b"").decode())))
        self._cb = Callbacks(self._logger, None, None, None, None)
        uri = uri if uri is not None else (self.folder / "resources").as_uri()
        self.c = self.lib.fmi2Instantiate(name.encode(), fmu_type,
                                          (guid or self.md.guid).encode(),
                                          uri.encode() if isinstance(uri, str) else uri,
                                          C.byref(self._cb), 0, 0)

    def _protos(self):
        L, vp, sz = self.lib, C.c_void_p, C.c_size_t
        L.fmi2Instantiate.restype = vp
        L.fmi2Instantiate.argtypes = [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p,
                                      C.POINTER(Callbacks), C.c_int, C.c_int]
        L.fmi2FreeInstance.argtypes = [vp]
        L.fmi2FreeInstance.restype = None
        for f in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
                  "fmi2Reset", "fmi2CancelStep"):
            getattr(L, f).argtypes = [vp]
        L.fmi2SetupExperiment.argtypes = [vp, C.c_int, C.c_double, C.c_double, C.c_int,
                                          C.c_double]
        for f, t in (("Real", C.c_double), ("Integer", C.c_int)):
            getattr(L, f"fmi2Get{f}").argtypes = [vp, C.POINTER(C.c_uint), sz, C.POINTER(t)]
            getattr(L, f"fmi2Set{f}").argtypes = [vp, C.POINTER(C.c_uint), sz, C.POINTER(t)]
        L.fmi2DoStep.argtypes = [vp, C.c_double, C.c_double, C.c_int]
        L.fmi2GetStatus.argtypes = [vp, C.c_int, C.POINTER(C.c_int)]
        L.fmi2GetRealStatus.argtypes = [vp, C.c_int, C.POINTER(C.c_double)]
        L.fmi2GetBooleanStatus.argtypes = [vp, C.c_int, C.POINTER(C.c_int)]
        self.declare_state_api()

    # --- calls (status ints) ---
    def init(self, start=0.0):
        assert self.lib.fmi2SetupExperiment(self.c, 0, 0.0, start, 0, 0.0) == OK
        assert self.lib.fmi2EnterInitializationMode(self.c) == OK
        assert self.lib.fmi2ExitInitializationMode(self.c) == OK

    def _arr(self, names, ctype, values=None):
        vrs = (C.c_uint * len(names))(*[self.vr[n] if isinstance(n, str) else n for n in names])
        vals = (ctype * len(names))(*(values if values is not None else [0] * len(names)))
        return vrs, vals

    def get(self, names):
        vrs, vals = self._arr(names, C.c_double)
        return self.lib.fmi2GetReal(self.c, vrs, len(names), vals), list(vals)

    def set(self, names, values):
        vrs, vals = self._arr(names, C.c_double, values)
        return self.lib.fmi2SetReal(self.c, vrs, len(names), vals)

    def set_int(self, names, values):
        vrs, vals = self._arr(names, C.c_int, values)
        return self.lib.fmi2SetInteger(self.c, vrs, len(names), vals)

    def step(self, t, h):
        return self.lib.fmi2DoStep(self.c, t, h, 1)

    def terminated(self):
        v = C.c_int(-1)
        return self.lib.fmi2GetBooleanStatus(self.c, TERMINATED, C.byref(v)), v.value

    def last_time(self):
        v = C.c_double(np.nan)
        return self.lib.fmi2GetRealStatus(self.c, LAST_SUCCESSFUL_TIME, C.byref(v)), v.value

    def step_status(self):
        v = C.c_int(-1)
        return self.lib.fmi2GetStatus(self.c, DO_STEP_STATUS, C.byref(v)), v.value


@pytest.fixture(scope="module")
def plant_dir():
    return unzip(native_fmus()["plant"])


@pytest.fixture(scope="module")
def ctrl_dir():
    return unzip(native_fmus()["controller"])


@pytest.fixture
def plant(plant_dir):
    p = Raw(plant_dir)
    assert p.c, p.messages
    yield p
    p.free()


# ------------------------------------------------------------------ same numbers
def test_install_swaps_the_binary_and_keeps_everything_else():
    from fmus.native import MD_COPY, is_native
    paths = native_fmus()
    stock = stock_fmus()
    for role in paths:
        assert is_native(paths[role]) and not is_native(stock[role])
        with zipfile.ZipFile(paths[role]) as a, zipfile.ZipFile(stock[role]) as b:
            names_a, names_b = set(a.namelist()), set(b.namelist())
            jit = "resources/sbcontrol_core/_numba_cache/"
            assert {n for n in names_a - names_b if not n.startswith(jit)} == {MD_COPY}
            # the bundled numba cache is derived data: which overloads it holds depends on
            # what the building tree had compiled before (fmus.build.bundle_jit_cache)
            assert jit + "manifest.json" in names_a and jit + "manifest.json" in names_b
            for n in names_b:
                if not n.endswith(".so") and n != "modelDescription.xml" and not n.startswith(jit):
                    assert a.read(n) == b.read(n), n
            # the derivative capabilities only with the binary that implements them
            md_a, md_b = a.read("modelDescription.xml"), b.read("modelDescription.xml")
            assert a.read(MD_COPY) == md_a
            flag = {"plant": b' canInterpolateInputs="true"',
                    "controller": b' maxOutputDerivativeOrder="8"'}[role]
            assert flag in md_a and flag not in md_b and md_a.replace(flag, b"") == md_b


def test_simulate_fmu_gives_the_stock_binary_numbers():
    from fmpy import simulate_fmu
    dt = example(REAL).dt
    run = ("from fmpy import simulate_fmu\n"
           "result = {'r': simulate_fmu(plant, stop_time=40 * dt, step_size=dt, "
           "output_interval=dt, start_values={'u': 0.25})}")
    runs = [stock_numbers(run, plant=str(stock_fmus()["plant"]), dt=dt)["r"],
            simulate_fmu(str(native_fmus()["plant"]), stop_time=40 * dt, step_size=dt,
                         output_interval=dt, start_values={"u": 0.25})]
    assert runs[0].dtype.names == runs[1].dtype.names and len(runs[0]) == 41
    for name in runs[0].dtype.names:
        np.testing.assert_array_equal(runs[1][name], runs[0][name], err_msg=name)
    assert np.ptp(runs[1]["w[1]"]) > 0


_STOCK_LOOPS = {}


def _stock_closed_loops():
    """{fast: {'time', 'u', 'w'}} of the stock binaries' closed loop, both master paths in
    one stock process (SBCONTROL_STOCK_BINARY=1 there: the stock folder is fresh)."""
    if not _STOCK_LOOPS:
        ref = stock_numbers(
            "from sbcontrol.cosim import run_fmu_closed_loop\n"
            "from sbcontrol_core.examples import get_example\n"
            "ex = get_example(name)\n"
            "result = {}\n"
            "for fast in (True, False):\n"
            "    r = run_fmu_closed_loop(ex, t_end=30 * ex.dt, M=30, fmu_dir=d, fast=fast)\n"
            "    result.update({f'{k}_{fast}': v for k, v in (('time', r.time), ('u', r.u),\n"
            "                                                ('w', r.w))})",
            name=REAL, d=str(stock_fmus()["plant"].parent))
        for fast in (True, False):
            _STOCK_LOOPS[fast] = {k: ref[f"{k}_{fast}"] for k in ("time", "u", "w")}
    return _STOCK_LOOPS


@pytest.mark.parametrize("fast", [True, False])
def test_closed_fmu_loop_gives_the_stock_binary_numbers(fast):
    from fmus.native import is_native
    from sbcontrol.cosim import run_fmu_closed_loop
    ex = example(REAL)
    native, stock = native_fmus(), stock_fmus()
    res = run_fmu_closed_loop(ex, t_end=30 * ex.dt, M=30, fmu_dir=native["plant"].parent,
                              fast=fast)
    ref = _stock_closed_loops()[fast]
    assert is_native(native["plant"]) and not is_native(stock["plant"])
    np.testing.assert_array_equal(res.time, ref["time"])
    np.testing.assert_array_equal(res.u, ref["u"])
    np.testing.assert_array_equal(res.w, ref["w"])
    assert np.all(np.isfinite(res.w)) and res.w.shape[0] == 31


# -------------------------------------------------------------- fresh processes
MODES = ("loop", "keep", "ten", "simulate", "cosim")


def _has_libcosim():
    try:
        import libcosimpy.CosimExecution  # noqa: F401
    except Exception:   # pragma: no cover - CI installs it (extra "hosts")
        return False
    return True


@pytest.mark.slow       # 60 processes; by default fresh processes run in the FMI 3, C-host,
#                         bundled-code, relocation and libcosim tests
@pytest.mark.parametrize("n", [60])
def test_fresh_fmpy_processes_exit_with_their_own_status(n):
    """n fresh processes over five host scripts (fmpy FMU2Slave loop with and without
    removing the unzip folders, ten FMUs, fmpy simulate_fmu, a libcosim execution of the
    plant + controller) exit with their own status (-m slow: 60)."""
    paths = native_fmus()
    modes = MODES if _has_libcosim() else MODES[:-1]
    bad = run_fresh_processes(HOST_SCRIPT, lambda i: (2, paths["plant"], paths["controller"],
                                                      "-", 1e-3, modes[i % len(modes)], 10 + i),
                              n)
    assert not bad, bad


def test_terminate_at_interpreter_shutdown_is_a_warning_not_an_error():
    """libcosim destroys an execution left alive at interpreter exit and calls
    fmi2Terminate then: the slave's terminate() cannot run, but nothing is lost, so the
    binary ends the instance with fmi2Warning and a reason (it said fmi2Error before)."""
    if not _has_libcosim():
        pytest.skip("libcosimpy not installed")
    # the dummy pair: the same native binary, whose terminate path is under test, without
    # the ~7 s of CPU the csl2024 controller spends compiling in libcosim's fresh unzip;
    # csl2024 under libcosim: test_fmu_hosts.py (in process) and -m slow (fresh processes)
    paths = built("fmu-dummy", 10)
    from fmus.native import is_native
    assert is_native(paths["plant"]) and is_native(paths["controller"])
    script = tmpdir() / "cosim_host.py"
    script.write_text(HOST_SCRIPT)
    r = subprocess.run([sys.executable, str(script), "2", str(paths["plant"]),
                        str(paths["controller"]), "-", "1e-3", "cosim", "7"],
                       capture_output=True, text=True, timeout=300)
    out = r.stdout + r.stderr
    assert r.returncode == 7, out[-2000:]
    assert "status=error" not in out, out[-2000:]
    assert out.count("fmi2Terminate: the Python interpreter is shutting down") == 2, out[-2000:]


def _host_exe():
    from fmus.native import find_compiler
    exe = tmpdir() / "fmu_host"
    subprocess.run([find_compiler(), "-O2", "-o", str(exe), str(TESTS / "c_host" / "fmu_host.c"),
                    "-ldl", "-lpthread"], check=True)
    return exe


def test_native_c_host_needs_no_preload_and_returns_from_main():
    from host_support import write_host_config
    from sbcontrol_core.loop import run_closed_loop
    paths = native_fmus()
    exe = _host_exe()
    work = tmpdir()
    dt, steps = example(REAL).dt, 10
    cfg = write_host_config(paths["plant"], paths["controller"], work, dt, steps,
                            libpy="/nonexistent/libpython.so", unzipped=host_unzipped)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}     # no PYTHONHOME/PATH, no preload

    def run(i):
        args = [str(exe), "--native"] + (["--thread"] if i % 2 == 1 else []) + [str(cfg)]
        out = subprocess.run(args, capture_output=True, text=True, env=env, cwd=str(work),
                             timeout=600)
        return i, out.returncode, out.stdout, out.stderr[-1500:]

    # one after the other: the threaded run finds the numba cache the plain one wrote into
    # the shared unzip (two cold runs side by side compiled the controller twice)
    results = [run(i) for i in range(2)]
    bad = [(i, rc, err) for i, rc, _, err in results if rc != 0]
    assert not bad, bad
    ref = run_closed_loop(example(REAL), t_end=steps * dt)
    for _, _, stdout, _ in results:                    # a plain and a threaded run
        data = np.loadtxt(stdout.splitlines())
        np.testing.assert_allclose(data[:, 0], ref.time, atol=1e-12)
        np.testing.assert_allclose(data[:, 1], ref.u[:, 0], rtol=0, atol=1e-8)
        np.testing.assert_allclose(data[:, 2:4], ref.w, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- instantiate
def test_instantiate_checks_guid_and_fmu_type(plant_dir):
    wrong = Raw(plant_dir, guid="{00000000-0000-0000-0000-000000000000}")
    assert not wrong.c and wrong.logged("does not match")
    me = Raw(plant_dir, fmu_type=MODEL_EXCHANGE)
    assert not me.c and me.logged("fmi2CoSimulation only")


@pytest.mark.parametrize("folder", ["jürgen", "a+b", "with space", "pct%41"])
@pytest.mark.parametrize("form", ["file:///", "file:/", "file://localhost/", "FILE://LocalHost/"])
def test_resource_uri_forms_and_escapes(plant_dir, folder, form):
    from urllib.parse import quote
    base = tmpdir() / folder
    shutil.copytree(plant_dir, base)
    raw = Raw(base, uri=form + quote(str(base / "resources").lstrip("/")))
    assert raw.c, raw.messages
    raw.init()
    assert raw.get(["w[1]"])[0] == OK
    raw.free()
    if folder in ("jürgen", "a+b"):     # unescaped UTF-8 / '+' as some hosts pass them
        raw = Raw(base, uri=form + str(base / "resources").lstrip("/"))
        assert raw.c, raw.messages
        raw.free()


@pytest.mark.parametrize("uri, why", [
    ("http://host/x", "not a file: URI"), ("file://otherhost/tmp/x", "remote host"),
    ("file:relative/resources", "not an absolute"), ("", "empty"),
    ("file:///tmp/%4", "percent escape"), ("file:///tmp/%zz/x", "percent escape"),
    ("file:///tmp/a%00b", "percent escape"), ("file:///nonexistent/sbcontrol/resources",
                                              "does not exist")])
def test_bad_resource_uri_returns_null_with_a_message(plant_dir, uri, why):
    raw = Raw(plant_dir, uri=uri)
    assert not raw.c
    assert raw.messages and raw.messages[0][0] == ERROR and raw.logged(why), raw.messages


def test_missing_slave_module_name_returns_null(plant_dir):
    base = tmpdir() / "broken"
    shutil.copytree(plant_dir, base)
    (base / "resources" / "slavemodule.txt").unlink()
    raw = Raw(base)
    assert not raw.c and raw.logged("slave module name")


def test_sys_path_does_not_grow_per_instantiation(plant_dir):
    check_sys_path_stable(lambda: Raw(plant_dir))


# --------------------------------------------------------------- state machine
def test_calls_outside_their_states_are_errors(plant_dir):
    p = Raw(plant_dir)
    assert p.step(0.0, 1e-3) == ERROR and p.logged("not allowed in state instantiated")
    assert p.lib.fmi2Reset(p.c) == OK
    assert p.get(["w[1]"])[0] == ERROR                        # no getter before init mode
    assert p.lib.fmi2Reset(p.c) == OK
    assert p.lib.fmi2ExitInitializationMode(p.c) == ERROR
    assert p.lib.fmi2Reset(p.c) == OK
    assert p.lib.fmi2SetupExperiment(p.c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert p.lib.fmi2EnterInitializationMode(p.c) == OK
    assert p.step(0.0, 1e-3) == ERROR                         # inside initialization mode
    p.free()


def test_set_rules_and_unknown_references(plant):
    assert plant.set(["r"], [0.5]) == OK                       # parameter before init
    assert plant.set(["w[1]"], [1.0]) == ERROR                # output
    assert plant.logged("'w[1]' (causality output")
    assert plant.lib.fmi2Reset(plant.c) == OK
    assert plant.set([10_000], [1.0]) == ERROR and plant.logged("not the value reference")
    assert plant.lib.fmi2Reset(plant.c) == OK
    assert plant.set_int(["u"], [1]) == ERROR                  # Integer access to a Real
    assert plant.lib.fmi2Reset(plant.c) == OK
    plant.init()
    assert plant.set(["u"], [0.1]) == OK                       # input after init
    assert plant.set(["r"], [0.5]) == ERROR                    # fixed parameter after init
    assert plant.logged("variability fixed")


def test_an_error_is_sticky_until_reset_or_restore(plant):
    plant.init()
    status, state = plant.get_state()
    assert status == OK
    assert plant.get([10_000])[0] == ERROR
    assert plant.step(0.0, 1e-3) == ERROR and plant.logged("error state")
    assert plant.get(["w[1]"])[0] == OK                        # getters stay usable (debug)
    assert plant.lib.fmi2SetFMUstate(plant.c, state) == OK
    assert plant.step(0.0, 1e-3) == OK
    assert plant.lib.fmi2FreeFMUstate(plant.c, C.byref(state)) == OK


def test_do_step_time_must_follow_the_fmu_clock(plant):
    plant.init(start=0.5)
    assert plant.step(0.0, 1e-3) == ERROR and plant.logged("differs from the FMU's time")
    assert plant.lib.fmi2Reset(plant.c) == OK
    plant.init(start=0.5)
    assert plant.step(0.5, 0.0) == ERROR                       # h must be > 0
    assert plant.lib.fmi2Reset(plant.c) == OK
    plant.init(start=0.5)
    assert plant.step(0.5, 1e-3) == OK and plant.step(0.501, 1e-3) == OK
    assert plant.step(0.501, 1e-3) == ERROR                    # jumps back


def test_discard_is_not_termination_and_the_step_can_be_retried(plant):
    plant.init()
    assert plant.step(0.0, 1e-3) == OK
    assert plant.set(["u"], [float("nan")]) == WARNING        # status int from the slave
    assert plant.step(1e-3, 1e-3) == DISCARD
    assert plant.terminated() == (OK, 0)
    assert plant.last_time() == (OK, 1e-3)
    assert plant.step_status() == (OK, DISCARD)
    assert plant.step(1e-3, 1e-3) == DISCARD                   # same step, same input again:
    assert plant.terminated() == (OK, 1)                        # the slave gives up (fmpy
    assert plant.set(["u"], [0.2]) == OK                        # would retry for ever)
    assert plant.step(1e-3, 1e-3) == OK and plant.step_status() == (OK, OK)
    assert plant.terminated() == (OK, 0)
    assert plant.lib.fmi2Terminate(plant.c) == OK
    assert plant.terminated() == (OK, 1)
    assert plant.step(2e-3, 1e-3) == ERROR and plant.set(["u"], [0.0]) == ERROR
    assert plant.lib.fmi2Reset(plant.c) == OK
    plant.init()
    assert plant.terminated() == (OK, 0)


def test_the_reason_of_a_discard_is_logged_as_discard(plant):
    """A rejected step logs its reason with status fmi2Discard (category logStatusDiscard),
    the status the call returns; fmuCheck counted an fmi2Error message from an FMU whose
    doStep returned fmi2Discard."""
    def reasons(n, text):
        return [(s, cat) for s, cat, m in plant.messages[n:] if text in m]
    plant.init()
    assert plant.set(["u"], [float("nan")]) == WARNING
    n = len(plant.messages)
    assert plant.step(0.0, 1e-3) == DISCARD
    assert reasons(n, "is not finite") == [(DISCARD, "logStatusDiscard")], plant.messages[n:]
    assert plant.set(["u"], [0.0]) == OK
    n = len(plant.messages)
    assert plant.step(0.0, 1e5) == DISCARD                    # too many sub-steps: refused
    assert reasons(n, "StepRejected") == [(DISCARD, "logStatusDiscard")], plant.messages[n:]
    assert plant.step(0.0, 1e-3) == OK


def test_cancel_step_without_pending_step_is_an_error(plant):
    plant.init()
    assert plant.lib.fmi2CancelStep(plant.c) == ERROR
    assert plant.lib.fmi2Reset(plant.c) == OK


# ------------------------------------------------------------------ FMU states
def test_state_pointer_rules(plant):
    plant.init()
    status, state = plant.get_state()
    assert status == OK and state.value
    first = state.value
    assert plant.step(0.0, 1e-3) == OK
    status, state = plant.get_state(state)                     # reuse a non-NULL state
    assert status == OK and state.value == first
    assert plant.lib.fmi2FreeFMUstate(plant.c, C.byref(state)) == OK
    assert state.value is None                                  # *FMUstate = NULL
    assert plant.lib.fmi2FreeFMUstate(plant.c, C.byref(state)) == OK   # freeing NULL is a no-op


def test_state_round_trip_restores_values_and_clock(plant):
    plant.init()
    assert plant.set(["u"], [0.3]) == OK
    for k in range(3):
        assert plant.step(k * 1e-3, 1e-3) == OK
    status, state = plant.get_state()
    data = plant.serialize(state)
    names = ["w[1]", "w[2]", "x[5]"]
    saved = plant.get(names)[1]
    for k in range(3, 6):
        assert plant.step(k * 1e-3, 1e-3) == OK
    later = plant.get(names)[1]
    assert later != saved
    status, copy = plant.deserialize(data)
    assert status == OK and copy.value
    assert plant.lib.fmi2SetFMUstate(plant.c, copy) == OK
    assert plant.get(names)[1] == saved
    assert plant.last_time() == (OK, 3e-3)
    assert plant.step(3e-3, 1e-3) == OK and plant.step(4e-3, 1e-3) == OK
    assert plant.step(5e-3, 1e-3) == OK and plant.get(names)[1] == later
    for s in (state, copy):
        assert plant.lib.fmi2FreeFMUstate(plant.c, C.byref(s)) == OK


def test_truncated_corrupted_foreign_and_crafted_state_bytes_are_errors(plant, ctrl_dir):
    plant.init()
    ctrl = Raw(ctrl_dir)
    try:
        ctrl.init()
        check_state_bytes_rejected(plant, ctrl, lambda: plant.step(0.0, 1e-3))
    finally:
        ctrl.free()


def test_every_single_bit_flip_of_a_state_is_rejected(plant):
    plant.init()
    assert plant.step(0.0, 1e-3) == OK
    check_every_bit_flip_rejected(plant)
    assert plant.step(1e-3, 1e-3) == OK


def test_deserialize_reuses_a_given_state(plant):
    plant.init()
    check_deserialize_reuses_the_state(plant)


def test_double_free_and_freed_handles_are_errors_not_crashes(plant_dir):
    """A freed FMU state or instance is caught by the registry of live handles (the
    magic-number store before free() is dead code to gcc -O2)."""
    assert check_double_free_is_an_error("test_fmu_native", "Raw", plant_dir) >= 1


def test_output_derivatives_after_non_finite_inputs_are_an_error(ctrl_dir):
    """The controller's u^(k) of an input set it cannot evaluate (non-finite) is no
    derivative: fmi2Error with NaN (it returned fmi2OK with the stale 0.0)."""
    c = Raw(ctrl_dir)
    try:
        c.init()
        L, vp = c.lib, C.c_void_p
        L.fmi2GetRealOutputDerivatives.argtypes = [vp, C.POINTER(C.c_uint), C.c_size_t,
                                                   C.POINTER(C.c_int), C.POINTER(C.c_double)]
        vr, order, value = (C.c_uint * 1)(c.vr["u"]), (C.c_int * 1)(1), (C.c_double * 1)(0.0)
        assert L.fmi2GetRealOutputDerivatives(c.c, vr, 1, order, value) == OK
        assert np.isfinite(value[0])
        inputs = [v.name for v in c.md.modelVariables if v.causality == "input"]
        assert c.set(inputs[:1], [float("nan")]) == WARNING
        assert L.fmi2GetRealOutputDerivatives(c.c, vr, 1, order, value) == ERROR
        assert np.isnan(value[0]) and c.logged("not finite")
    finally:
        c.free()


def test_python_exception_is_an_error_with_traceback_and_the_instance_recovers(
        plant, plant_dir, monkeypatch):
    plant.init()
    _, state = plant.get_state()

    def broken(self, t, h):
        raise ZeroDivisionError("injected bug")
    monkeypatch.setattr(slave_class(plant_dir), "do_step", broken)
    assert plant.step(0.0, 1e-3) == ERROR
    assert plant.logged("Traceback (most recent call last)") and plant.logged("injected bug")
    assert plant.get(["w[1]"])[0] == OK                        # objects alive, getters work
    monkeypatch.undo()
    assert plant.step(0.0, 1e-3) == ERROR                      # error state until restore
    assert plant.lib.fmi2SetFMUstate(plant.c, state) == OK
    assert plant.step(0.0, 1e-3) == OK
    assert plant.lib.fmi2FreeFMUstate(plant.c, C.byref(state)) == OK


def test_status_ints_returned_by_python_methods_are_the_fmi_status(plant, plant_dir,
                                                                  monkeypatch):
    plant.init()
    cls = slave_class(plant_dir)
    # a non-finite input reaches the slave (a finite one is copied by the binary itself,
    # see test_fmu_shared_buffers.py)
    for code in (OK, WARNING, DISCARD):
        monkeypatch.setattr(cls, "fmi2_set_real_from", lambda self, v, x, code=code: code)
        assert plant.set(["u"], [float("nan")]) == code
    monkeypatch.setattr(cls, "fmi2_set_real_from", lambda self, v, x: 7)
    assert plant.set(["u"], [float("nan")]) == ERROR and plant.logged("not an fmi2Status")


def test_install_refuses_an_fmu_of_another_fmi_version(tmp_path):
    from fmus.native import install_into_fmu
    fmu = tmp_path / "x.fmu"
    with zipfile.ZipFile(fmu, "w") as z:        # FMI 3.0 is served too (fmi3.c)
        z.writestr("modelDescription.xml", '<fmiModelDescription fmiVersion="1.0"><CoSimulation'
                                           ' modelIdentifier="x"/></fmiModelDescription>')
    before = fmu.read_bytes()
    with pytest.raises(ValueError, match="FMI 2.0"):
        install_into_fmu(fmu)
    assert fmu.read_bytes() == before


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_binaries_compile_with_warnings_as_errors(tmp_path, fmi):
    """-Wall -Wextra -Wshadow -Wconversion (compile_binary's flags) with -Werror."""
    import warnings

    from fmus.native import WARNINGS, compile_binary
    need_compiler()
    assert {"-Wall", "-Wextra"} <= set(WARNINGS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # a failed compile warns: an error here
        assert compile_binary(tmp_path / "x.so", extra_flags=["-Werror"], fmi=fmi)


def test_python_helpers_are_a_module_reading_the_binary_type_codes(plant_dir):
    """fmus/native/helpers.py (embedded in the binaries) maps the XML types to the codes
    the binary passes (its T_* order), Enumeration to the integer type."""
    from fmus.native import helpers
    tags = ("Real", "Integer", "Boolean", "String")
    guid, rows, cats, cs = helpers.describe2(str(plant_dir / "resources"), tags)
    from fmpy import read_model_description
    md = read_model_description(str(plant_dir / "modelDescription.xml"))
    assert guid == md.guid and cs and "logStatusError" in cats
    by_name = {r[6]: r for r in rows}
    for v in md.modelVariables:
        assert tags[by_name[v.name][1]] == v.type, v.name
        assert by_name[v.name][0] == v.valueReference
    reordered = tags[::-1]                              # codes follow the binary's table
    rows2 = helpers.describe2(str(plant_dir / "resources"), reordered)[1]
    assert all(reordered[b[1]] == tags[a[1]] for a, b in zip(rows, rows2))


def test_compile_binary_without_compiler_falls_back(monkeypatch, tmp_path):
    from fmus import native
    monkeypatch.setattr(native, "find_compiler", lambda: None)
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert native.compile_binary(tmp_path / "x.so") is False
    assert not (tmp_path / "x.so").exists()


# ------------------------------------------------ any pythonfmu slave, all types
_PLAIN_SLAVE = '''
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status


class PlainSlave(Fmi2Slave):
    author = "sbcontrol tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x, self.n, self.flag, self.label, self.gain = 1.0, 3, True, "h\\u00e9llo", 2.0
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(Integer("n", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Boolean("flag", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(String("label", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        self.log("100% done at %d", Fmi2Status.warning)
        self.log("quiet", Fmi2Status.ok)
        if self.n < 0:
            return False
        if self.n == 99:
            raise RuntimeError("boom")
        self.x += self.gain * step_size * (1 if self.flag else -1)
        return True
'''


@pytest.fixture(scope="module")
def plain_dir():
    need_compiler()
    from pythonfmu import FmuBuilder

    from fmus.native import install_into_fmu
    work = tmpdir()
    script = work / "plain_slave.py"
    script.write_text(_PLAIN_SLAVE)
    fmu = FmuBuilder.build_FMU(script, dest=work)
    assert install_into_fmu(fmu)
    return unzip(fmu)


def test_any_pythonfmu_slave_with_all_variable_types(plain_dir):
    p = Raw(plain_dir)
    assert p.c, p.messages
    L, vp = p.lib, C.c_void_p
    L.fmi2GetString.argtypes = [vp, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_char_p)]
    L.fmi2SetString.argtypes = [vp, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_char_p)]
    L.fmi2GetBoolean.argtypes = [vp, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]
    L.fmi2SetBoolean.argtypes = [vp, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]
    L.fmi2GetInteger.argtypes = [vp, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]
    vr = lambda n: (C.c_uint * 1)(p.vr[n])  # noqa: E731
    p.init()
    s = (C.c_char_p * 1)()
    assert L.fmi2GetString(p.c, vr("label"), 1, s) == OK and s[0].decode() == "h\u00e9llo"
    assert L.fmi2SetString(p.c, vr("label"), 1, (C.c_char_p * 1)("ça".encode())) == OK
    assert L.fmi2GetString(p.c, vr("label"), 1, s) == OK and s[0].decode() == "ça"
    b = (C.c_int * 1)(0)
    assert L.fmi2SetBoolean(p.c, vr("flag"), 1, b) == OK
    assert L.fmi2GetBoolean(p.c, vr("flag"), 1, b) == OK and b[0] == 0
    assert p.set(["gain"], [4.0]) == OK                      # tunable parameter after init
    assert p.step(0.0, 0.5) == OK and p.get(["x"]) == (OK, [-1.0])
    fmt = [m for st, cat, m in p.messages if st == WARNING]
    assert fmt and fmt[-1] == "100%% done at %%d"            # printf-safe format, no args
    assert not p.logged("quiet")                            # fmi2OK messages need loggingOn
    assert p.set_int(["n"], [-1]) == OK and p.step(0.5, 0.5) == DISCARD
    n = (C.c_int * 1)(0)
    assert L.fmi2GetInteger(p.c, vr("n"), 1, n) == OK and n[0] == -1
    assert p.set_int(["n"], [99]) == OK and p.step(0.5, 0.5) == ERROR
    assert p.logged("RuntimeError: boom") and p.logged("Traceback")
    assert p.lib.fmi2Reset(p.c) == OK
    p.init()
    assert p.get(["x"]) == (OK, [1.0]) and p.step(0.0, 0.5) == OK
    p.free()


def test_instances_stepped_concurrently_from_host_threads(plant_dir):
    """ctypes releases the GIL: the binary takes it itself in each call."""
    import threading

    def run(out, key):
        p = Raw(plant_dir, name=f"thread{key}")
        try:
            p.init()
            assert p.set(["u"], [0.1 * (key + 1)]) == OK
            for k in range(40):
                assert p.step(k * 1e-3, 1e-3) == OK
            out[key] = p.get(["w[1]", "w[2]"])
        finally:
            p.free()

    seq, par = {}, {}
    for key in range(3):
        run(seq, key)
    threads = [threading.Thread(target=run, args=(par, key)) for key in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert par == seq and len(set(str(v) for v in seq.values())) == 3


def test_fmpy_simulation_ends_when_a_step_is_always_discarded():
    """fmpy retries a discarded step while fmi2Terminated is false: the second identical
    discard makes the slave give up, so the run ends at the last successful time."""
    script = textwrap.dedent(f"""
        import sys
        from fmpy import simulate_fmu
        r = simulate_fmu({str(native_fmus()['plant'])!r}, stop_time=0.01, step_size=1e-3,
                         start_values={{"u": float("nan")}})
        print(len(r), r["time"][-1])
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    rows, t_last = out.stdout.splitlines()[-1].split()    # (fmpy prints the log before)
    assert float(t_last) == 0.0 and int(rows) <= 3, out.stdout[-2000:]
    assert "discarded twice" in out.stdout
