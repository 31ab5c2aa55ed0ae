"""The native FMI 3.0 binary (fmus/native/fmi3.c) in place of pythonfmu3's.

Same numbers as the stock binary (fmpy FMU3Slave loop, simulate_fmu of the
model-exchange plant), fresh fmpy processes exit with their own status, and the
state machine, resource paths, FMU-state bytes and Python exceptions give the
statuses FMI 3.0 prescribes (raw C API through ctypes).
"""
from __future__ import annotations

import ctypes as C
import re
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmu_support import REAL, Instance3, build_kwargs, built3, example, has_example, tmpdir
from native_support import (HOST_SCRIPT, RawCalls, check_deserialize_reuses_the_state,
                            check_double_free_is_an_error, check_every_bit_flip_rejected,
                            check_state_bytes_rejected, check_sys_path_stable, need_compiler,
                            run_fresh_processes, slave_class, stock_build, stock_numbers, unzip)

pytest.importorskip("pythonfmu3", reason="pythonfmu3 not installable here (extra 'hosts')")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="x86_64-linux only")

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
DUMMY = "fmu-dummy"
N_PROCESSES = 5          # one per host-script mode (-m slow: 40)


_STOCK = {}


def native3(name=DUMMY, M=10):
    """{kind: path} of the FMI 3 FMUs as the builder makes them (native binary)."""
    need_compiler()
    from fmus.build import native_binary_wanted
    assert native_binary_wanted(3), "SBCONTROL_STOCK_BINARY is set"
    return built3(name, M)


def stock3(name=DUMMY, M=10):
    """The same FMUs with pythonfmu3's stock binary (SBCONTROL_STOCK_BINARY=1)."""
    if (name, M) not in _STOCK:
        _STOCK[(name, M)] = stock_build(name, M, tmpdir() / "stock3", fmi=3, **build_kwargs(name))
    return dict(_STOCK[(name, M)])


# ------------------------------------------------------------------- raw C API
LOG3 = C.CFUNCTYPE(None, C.c_void_p, C.c_int, C.c_char_p, C.c_char_p)
vp, sz, B, D, U = C.c_void_p, C.c_size_t, C.c_bool, C.c_double, C.c_uint32


def _protos(L):
    L.fmi3InstantiateCoSimulation.restype = vp
    L.fmi3InstantiateCoSimulation.argtypes = [C.c_char_p] * 3 + [B] * 4 + [
        C.POINTER(U), sz, vp, LOG3, vp]
    L.fmi3InstantiateModelExchange.restype = vp
    L.fmi3InstantiateModelExchange.argtypes = [C.c_char_p] * 3 + [B, B, vp, LOG3]
    L.fmi3FreeInstance.argtypes = [vp]
    L.fmi3FreeInstance.restype = None
    for f in ("ExitInitializationMode", "EnterEventMode", "Terminate", "Reset",
              "EnterContinuousTimeMode", "EnterStepMode", "EnterConfigurationMode"):
        getattr(L, "fmi3" + f).argtypes = [vp]
    L.fmi3EnterInitializationMode.argtypes = [vp, B, D, D, B, D]
    for f, t in (("Float64", D), ("Int32", C.c_int32)):
        getattr(L, f"fmi3Get{f}").argtypes = [vp, C.POINTER(U), sz, C.POINTER(t), sz]
        getattr(L, f"fmi3Set{f}").argtypes = [vp, C.POINTER(U), sz, C.POINTER(t), sz]
    L.fmi3DoStep.argtypes = [vp, D, D, B, C.POINTER(B), C.POINTER(B), C.POINTER(B),
                             C.POINTER(D)]
    L.fmi3UpdateDiscreteStates.argtypes = [vp] + [C.POINTER(B)] * 5 + [C.POINTER(D)]
    L.fmi3CompletedIntegratorStep.argtypes = [vp, B, C.POINTER(B), C.POINTER(B)]
    L.fmi3SetTime.argtypes = [vp, D]
    for f in ("SetContinuousStates", "GetContinuousStates", "GetContinuousStateDerivatives",
              "GetNominalsOfContinuousStates", "GetEventIndicators"):
        getattr(L, "fmi3" + f).argtypes = [vp, C.POINTER(D), sz]
    L.fmi3GetNumberOfContinuousStates.argtypes = [vp, C.POINTER(sz)]
    L.fmi3GetNumberOfEventIndicators.argtypes = [vp, C.POINTER(sz)]


class Raw3(RawCalls):
    """One instance of an unzipped native FMI 3 FMU, called through ctypes (statuses as ints)."""

    API = {"reset": "fmi3Reset", "get_state": "fmi3GetFMUState", "set_state": "fmi3SetFMUState",
           "free_state": "fmi3FreeFMUState", "size": "fmi3SerializedFMUStateSize",
           "serialize": "fmi3SerializeFMUState", "deserialize": "fmi3DeserializeFMUState",
           "free": "fmi3FreeInstance"}

    def __init__(self, folder, me=False, token=None, path=None, name="raw3", event_mode=False,
                 n_required=0):
        from fmpy import read_model_description
        self.folder = Path(folder)
        self.md = read_model_description(str(self.folder / "modelDescription.xml"))
        self.var = {v.name: v for v in self.md.modelVariables}
        iface = self.md.modelExchange if me else self.md.coSimulation
        ident = (iface or self.md.coSimulation or self.md.modelExchange).modelIdentifier
        self.lib = C.CDLL(str(self.folder / "binaries" / "x86_64-linux" / f"{ident}.so"))
        _protos(self.lib)
        self.declare_state_api()
        self.messages = []
        self._log = LOG3(lambda env, status, cat, msg: self.messages.append(
            (status, (cat or b"").decode(), (msg or b"").decode())))
        path = path if path is not None else str(self.folder / "resources") + "/"
        args = (name.encode(), (token or self.md.guid).encode(),
                path.encode() if isinstance(path, str) else path)
        if me:
            self.c = self.lib.fmi3InstantiateModelExchange(*args, False, False, None, self._log)
        else:
            req = (U * max(n_required, 1))()
            self.c = self.lib.fmi3InstantiateCoSimulation(*args, False, False, event_mode, False,
                                                          req, n_required, None, self._log, None)

    def size(self, name):
        v = self.var[name]
        return int(np.prod([int(d.start) for d in v.dimensions])) if v.dimensions else 1

    def init(self, start=0.0, exit=True):
        assert self.lib.fmi3EnterInitializationMode(self.c, False, 0.0, start, False, 0.0) == OK
        if exit:
            assert self.lib.fmi3ExitInitializationMode(self.c) == OK, self.messages

    def get(self, names, n=None, ctype=D, fn="fmi3GetFloat64"):
        names = [names] if isinstance(names, (str, int)) else names
        refs = [self.var[x].valueReference if isinstance(x, str) else x for x in names]
        n = n if n is not None else sum(self.size(x) if isinstance(x, str) else 1 for x in names)
        vals = (ctype * max(n, 1))()
        st = getattr(self.lib, fn)(self.c, (U * len(refs))(*refs), len(refs), vals, n)
        return st, np.array(vals[:n])

    def set(self, names, values, ctype=D, fn="fmi3SetFloat64", n=None):
        names = [names] if isinstance(names, (str, int)) else names
        refs = [self.var[x].valueReference if isinstance(x, str) else x for x in names]
        values = [v.item() if hasattr(v, "item") else v for v in np.ravel(values)]
        n = n if n is not None else len(values)
        return getattr(self.lib, fn)(self.c, (U * len(refs))(*refs), len(refs),
                                     (ctype * max(len(values), 1))(*values), n)

    def step(self, t, h):
        ev, term, early, last = B(True), B(True), B(True), D(np.nan)
        st = self.lib.fmi3DoStep(self.c, t, h, True, C.byref(ev), C.byref(term), C.byref(early),
                                 C.byref(last))
        return st, bool(term.value), last.value, bool(ev.value), bool(early.value)


def _folder(kind):
    return pytest.fixture(scope="module")(lambda: unzip(native3()[kind]))


def _instance(folder, me):
    def make(request):
        p = Raw3(request.getfixturevalue(folder), me=me)
        assert p.c, p.messages
        yield p
        p.free()
    return pytest.fixture(make)


cs_dir, ctrl_dir, me_dir = _folder("plant_cs"), _folder("controller_cs"), _folder("plant_me")
plant, me = _instance("cs_dir", False), _instance("me_dir", True)


# ------------------------------------------------------------------ same numbers
def test_every_fmi3_fmu_carries_the_native_binary_and_nothing_else_changes():
    from fmus.native import MD_COPY, is_native
    native, stock = native3(), stock3()
    for kind in native:
        assert is_native(native[kind]) and not is_native(stock[kind]), kind
        with zipfile.ZipFile(native[kind]) as a, zipfile.ZipFile(stock[kind]) as b:
            assert set(a.namelist()) - set(b.namelist()) == {MD_COPY}
            assert a.read(MD_COPY) == a.read("modelDescription.xml")


def _cs_loop(paths, K, ex):
    p, c = Instance3(paths["plant_cs"], "p3"), Instance3(paths["controller_cs"], "c3")
    try:
        out = []
        for k in range(K):
            w, x = p.get("w"), p.get("x")
            c.set("w", w)
            c.set("x", x)
            u = c.get("u")
            p.set("u", u)
            p.fmu.doStep(k * ex.dt, ex.dt)
            c.fmu.doStep(k * ex.dt, ex.dt)
            out.append(np.concatenate([u, w, x, p.get("x_inf")]))
        return np.array(out)
    finally:
        p.close()
        c.close()


@pytest.mark.parametrize("name,M", [(DUMMY, 10)] + ([(REAL, 30)] if has_example(REAL) else []))
def test_cs_loop_gives_the_stock_binary_numbers(name, M):
    ex = example(name)
    native = _cs_loop(native3(name, M), 30, ex)
    stock = stock_numbers("from fmu_support import example\n"
                          "from test_fmu_native3 import _cs_loop\n"
                          "result = {'loop': _cs_loop(paths, 30, example(name))}",
                          paths={k: str(v) for k, v in stock3(name, M).items()},
                          name=name)["loop"]
    np.testing.assert_array_equal(native, stock)
    assert np.ptp(native[:, 0]) > 0 and np.all(np.isfinite(native))


def test_me_simulate_gives_the_stock_binary_numbers():
    from fmpy import simulate_fmu
    kw = dict(stop_time=0.05, output_interval=0.01, start_values={"u": 0.4},
              relative_tolerance=1e-8, output=["w", "x", "x_inf"])
    stock = stock_numbers("from fmpy import simulate_fmu\n"
                          "result = {'r': simulate_fmu(me, **kw)}",
                          me=str(stock3()["plant_me"]), kw=kw)["r"]
    runs = [stock, simulate_fmu(str(native3()["plant_me"]), **kw)]
    assert len(runs[0]) == len(runs[1]) == 6
    for n in ("w", "x", "x_inf"):
        np.testing.assert_array_equal(runs[1][n], runs[0][n], err_msg=n)
    assert np.ptp(runs[1]["x_inf"]) > 0


# -------------------------------------------------------------- fresh processes
MODES = ("loop", "keep", "ten", "simulate_me", "simulate")


@pytest.mark.parametrize("n", [N_PROCESSES, pytest.param(40, marks=pytest.mark.slow)])
def test_fresh_fmpy_processes_exit_with_their_own_status(n):
    """n fresh fmpy processes over five host scripts (FMU3Slave loop with and without
    removing the unzip folders, ten FMUs, simulate_fmu of the ME and the CS plant) exit
    with their own status (-m slow: 40)."""
    paths = native3()
    bad = run_fresh_processes(HOST_SCRIPT, lambda i: (3, paths["plant_cs"], paths["controller_cs"],
                                                      paths["plant_me"], 0.01,
                                                      MODES[i % len(MODES)], 10 + i), n)
    assert not bad, bad


# ---------------------------------------------------------------- instantiate
def test_every_fmi3_function_is_exported_and_unsupported_ones_are_errors(plant):
    import pythonfmu3
    header = (Path(pythonfmu3.__file__).parent / "pythonfmu-export" / "src" / "fmi" /
              "fmi3Functions.h")
    if header.exists():
        import re
        names = set(re.findall(r"^#define (fmi3\w+)\s+fmi3FullName", header.read_text(), re.M))
        assert len(names) == 75
        missing = [f for f in sorted(names) if not hasattr(plant.lib, f)]
        assert not missing
    assert plant.lib.fmi3EnterConfigurationMode(plant.c) == ERROR
    assert plant.logged("not supported") and plant.logged("structural parameters")
    assert plant.lib.fmi3Reset(plant.c) == OK


def test_instantiate_checks_token_interface_and_options(cs_dir, me_dir):
    wrong = Raw3(cs_dir, token="{00000000-0000-0000-0000-000000000000}")
    assert not wrong.c and wrong.logged("does not match")
    no_me = Raw3(cs_dir, me=True)
    assert not no_me.c and no_me.logged("no ModelExchange interface")
    no_cs = Raw3(me_dir, me=False)
    assert not no_cs.c and no_cs.logged("no CoSimulation interface")
    ev = Raw3(cs_dir, event_mode=True)
    assert not ev.c and ev.logged("hasEventMode is false")
    inter = Raw3(cs_dir, n_required=1)
    assert not inter.c and inter.logged("intermediate update")


@pytest.mark.parametrize("folder", ["jürgen", "a+b", "with space", "pct%41"])
def test_resource_paths_are_plain_native_paths(cs_dir, folder):
    base = tmpdir() / folder
    shutil.copytree(cs_dir, base)
    for path in (str(base / "resources") + "/", str(base / "resources"),
                 (base / "resources").as_uri()):
        raw = Raw3(base, path=path)
        assert raw.c, (path, raw.messages)
        raw.init()
        assert raw.get("x_inf")[0] == OK
        raw.free()


@pytest.mark.parametrize("path, why", [
    (None, "NULL or empty"), ("", "NULL or empty"), ("relative/resources", "not an absolute"),
    ("/nonexistent/sbcontrol/resources/", "does not exist"),
    ("file://otherhost/tmp/x", "cannot be decoded")])
def test_bad_resource_path_returns_null_with_a_message(cs_dir, path, why):
    raw = Raw3(cs_dir, path=path if path is not None else C.c_char_p())
    assert not raw.c
    assert raw.messages and raw.messages[0][0] == ERROR and raw.logged(why), raw.messages


def test_sys_path_does_not_grow_per_instantiation(cs_dir):
    check_sys_path_stable(lambda: Raw3(cs_dir))


# --------------------------------------------------------------- state machine
def test_cs_calls_outside_their_states_are_errors(plant):
    assert plant.step(0.0, 0.01)[0] == ERROR and plant.logged("not allowed in Instantiated")
    assert plant.lib.fmi3Reset(plant.c) == OK
    assert plant.get("x_inf")[0] == ERROR                      # no getter before init mode
    assert plant.lib.fmi3Reset(plant.c) == OK
    assert plant.lib.fmi3ExitInitializationMode(plant.c) == ERROR
    assert plant.lib.fmi3Reset(plant.c) == OK
    plant.init(exit=False)
    assert plant.step(0.0, 0.01)[0] == ERROR                   # inside initialization mode
    assert plant.lib.fmi3Reset(plant.c) == OK
    plant.init()
    for f in ("EnterEventMode", "EnterContinuousTimeMode", "EnterStepMode"):
        assert getattr(plant.lib, "fmi3" + f)(plant.c) == ERROR, f
        assert plant.lib.fmi3Reset(plant.c) == OK
        plant.init()
    assert plant.lib.fmi3SetTime(plant.c, 0.0) == ERROR and plant.logged("model-exchange function")
    assert plant.lib.fmi3Reset(plant.c) == OK
    plant.init()
    assert plant.lib.fmi3Terminate(plant.c) == OK
    assert plant.step(0.0, 0.01)[0] == ERROR and plant.logged("not allowed in Terminated")


def test_me_state_machine(me):
    nx = C.c_size_t(0)
    assert me.lib.fmi3GetNumberOfContinuousStates(me.c, C.byref(nx)) == OK
    n = len([v for v in me.md.modelVariables if re.fullmatch(r"s_\d+", v.name)])
    assert nx.value == n == len(me.md.derivatives) > 0      # one scalar state s_i each
    x = (D * n)()
    assert me.lib.fmi3SetContinuousStates(me.c, x, n) == ERROR         # Instantiated
    assert me.lib.fmi3Reset(me.c) == OK
    me.init()                                                          # -> Event Mode
    assert me.step(0.0, 0.01)[0] == ERROR and me.logged("not allowed in Event Mode")
    assert me.lib.fmi3Reset(me.c) == OK
    me.init()
    assert me.lib.fmi3SetContinuousStates(me.c, x, n) == ERROR         # Event Mode
    assert me.lib.fmi3Reset(me.c) == OK
    me.init()
    assert me.lib.fmi3EnterContinuousTimeMode(me.c) == OK
    assert me.lib.fmi3GetContinuousStates(me.c, x, n) == OK
    assert me.lib.fmi3GetContinuousStates(me.c, x, n - 1) == ERROR and me.logged("the FMU has")
    assert me.lib.fmi3Reset(me.c) == OK
    me.init()
    assert me.lib.fmi3EnterContinuousTimeMode(me.c) == OK
    flags = [B(True) for _ in range(5)]
    t_next = D(7.0)
    assert me.lib.fmi3UpdateDiscreteStates(me.c, *map(C.byref, flags), C.byref(t_next)) == ERROR
    assert me.lib.fmi3Reset(me.c) == OK
    me.init()
    assert me.lib.fmi3EnterContinuousTimeMode(me.c) == OK
    assert me.lib.fmi3GetContinuousStates(me.c, x, n) == OK
    dx = (D * n)()
    assert me.lib.fmi3SetTime(me.c, 0.001) == OK
    assert me.lib.fmi3SetContinuousStates(me.c, x, n) == OK
    assert me.lib.fmi3GetContinuousStateDerivatives(me.c, dx, n) == OK
    assert np.all(np.isfinite(dx[:])) and np.any(np.array(dx[:]) != 0)
    enter, term = B(True), B(True)
    assert me.lib.fmi3CompletedIntegratorStep(me.c, True, C.byref(enter), C.byref(term)) == OK
    assert not enter.value and not term.value
    assert me.lib.fmi3EnterEventMode(me.c) == OK
    assert me.lib.fmi3UpdateDiscreteStates(me.c, *map(C.byref, flags), C.byref(t_next)) == OK
    assert [f.value for f in flags] == [False] * 5 and t_next.value == 0.0
    assert me.lib.fmi3EnterContinuousTimeMode(me.c) == OK
    assert me.lib.fmi3Terminate(me.c) == OK


def test_me_derivatives_match_the_core(me):
    """fmi3GetContinuousStateDerivatives = the core's state_derivative at the set state."""
    from sbcontrol_core.examples import resolve_parameters
    ex = example(DUMMY)
    core = ex.make_plant(resolve_parameters(ex))
    me.init()
    assert me.set("u", [0.4]) == OK
    assert me.lib.fmi3EnterContinuousTimeMode(me.c) == OK
    n = len(core.continuous_state())
    s = np.linspace(0.3, -0.2, n)
    assert me.lib.fmi3SetContinuousStates(me.c, (D * n)(*s), n) == OK
    dx = (D * n)()
    assert me.lib.fmi3GetContinuousStateDerivatives(me.c, dx, n) == OK
    core.set_continuous_state(s, [0.4])
    np.testing.assert_array_equal(np.array(dx[:]), core.state_derivative([0.4]))


def test_set_rules_sizes_and_unknown_references(plant):
    assert plant.set("x0", [0.5]) == OK                        # parameter before init
    # an output with initial="exact" passes FMI 3's check before initialization; the
    # binding still refuses outputs (an error, logged)
    assert plant.set("x_inf", [1.0]) == ERROR and plant.logged("outputs never")
    assert plant.lib.fmi3Reset(plant.c) == OK
    assert plant.set([10_000], [1.0]) == ERROR and plant.logged("not the value reference")
    assert plant.lib.fmi3Reset(plant.c) == OK
    assert plant.set("N", [12.0]) == ERROR                     # Float64 access to an Int32
    assert plant.logged("not the value reference of a Float64")
    assert plant.lib.fmi3Reset(plant.c) == OK
    assert plant.set("w0", [1.0, 2.0, 3.0]) == ERROR and plant.logged("nValues is 3")
    assert plant.lib.fmi3Reset(plant.c) == OK
    assert plant.set("time", [1.0]) == ERROR and plant.logged("causality independent")
    assert plant.lib.fmi3Reset(plant.c) == OK
    assert plant.set("N", [12], ctype=C.c_int32, fn="fmi3SetInt32") == OK
    plant.init()
    st, n = plant.get("N", ctype=C.c_int32, fn="fmi3GetInt32")
    assert st == OK and n.tolist() == [12]
    assert plant.set("u", [0.1]) == OK                         # input after init
    assert plant.set("x0", [0.5]) == ERROR and plant.logged("variability fixed")
    assert plant.lib.fmi3Reset(plant.c) == OK
    plant.init()
    assert plant.set("x_inf", [1.0]) == ERROR and plant.logged("causality output")
    assert plant.lib.fmi3Reset(plant.c) == OK
    plant.init()
    st, vals = plant.get(["w", "x_inf", "time"])
    assert st == OK and len(vals) == 4 and vals[3] == 0.0


def test_rejected_parameter_is_an_error_not_a_silent_ok(plant):
    assert plant.set("N", [1], ctype=C.c_int32, fn="fmi3SetInt32") == ERROR   # below min 3
    assert plant.logged("outside")


def test_an_error_is_sticky_until_reset_or_restore(plant):
    plant.init()
    status, state = plant.get_state()
    assert status == OK
    assert plant.get([10_000], n=1)[0] == ERROR
    assert plant.step(0.0, 0.01)[0] == ERROR and plant.logged("error state")
    assert plant.get("x_inf")[0] == OK                         # getters stay usable (debug)
    assert plant.lib.fmi3SetFMUState(plant.c, state) == OK
    assert plant.step(0.0, 0.01)[0] == OK
    assert plant.lib.fmi3FreeFMUState(plant.c, C.byref(state)) == OK and not state.value


def test_do_step_follows_the_fmu_clock_and_reports_last_successful_time(plant):
    plant.init(start=0.5)
    assert plant.step(0.0, 0.01)[0] == ERROR and plant.logged("differs from the FMU's time")
    assert plant.lib.fmi3Reset(plant.c) == OK
    plant.init(start=0.5)
    st, term, last, ev, early = plant.step(0.5, 0.01)
    assert (st, term, ev, early) == (OK, False, False, False) and last == pytest.approx(0.51)
    assert plant.step(0.51, 0.0)[0] == ERROR                   # h must be > 0


def test_discard_is_not_termination_and_the_step_can_be_retried(plant):
    plant.init()
    assert plant.step(0.0, 0.01)[0] == OK
    assert plant.set("u", [float("nan")]) == WARNING
    st, term, last, _, _ = plant.step(0.01, 0.01)
    assert st == DISCARD and not term and last == pytest.approx(0.01)
    st, term, last, _, _ = plant.step(0.01, 0.01)               # same step again: give up
    assert st == DISCARD and term and plant.logged("discarded twice")
    assert plant.set("u", [0.2]) == OK
    st, term, last, _, _ = plant.step(0.01, 0.01)
    assert st == OK and not term and last == pytest.approx(0.02)


def test_python_exception_is_an_error_with_traceback_and_the_instance_recovers(
        plant, cs_dir, monkeypatch):
    plant.init()
    _, state = plant.get_state()
    cls = slave_class(cs_dir)

    def broken(self, t, h):
        raise ZeroDivisionError("injected bug")
    monkeypatch.setattr(cls, "do_step", broken)
    assert plant.step(0.0, 0.01)[0] == ERROR
    assert plant.logged("Traceback (most recent call last)") and plant.logged("injected bug")
    assert plant.get("x_inf")[0] == OK                         # objects alive, getters work
    monkeypatch.undo()
    assert plant.step(0.0, 0.01)[0] == ERROR                   # error state until restore
    assert plant.lib.fmi3SetFMUState(plant.c, state) == OK
    assert plant.step(0.0, 0.01)[0] == OK
    assert plant.lib.fmi3FreeFMUState(plant.c, C.byref(state)) == OK


def test_fmi3_messages_never_name_fmi2_functions_or_statuses(plant, ctrl_dir):
    """The binding is shared by both FMI versions: its messages name no FMI 2 call or
    status ("fmi2Discard" reached FMI 3 logs)."""
    plant.init()
    assert plant.set("u", [float("nan")]) == WARNING
    assert plant.step(0.0, 0.01)[0] == DISCARD and plant.step(0.0, 0.01)[0] == DISCARD
    assert plant.set("u", [0.0]) == OK and plant.step(0.0, 0.01)[0] == OK
    _, state = plant.get_state()
    from native_support import craft_state_bytes
    crafted = craft_state_bytes(plant.serialize(state), lambda st: {**st, "evil": 1})
    status, cstate = plant.deserialize(crafted)
    assert status == ERROR or plant.set_state(cstate) == ERROR
    assert plant.get([10_000], n=1)[0] == ERROR and plant.step(0.01, 0.01)[0] == ERROR
    assert plant.free_state(state) == OK
    assert len(plant.messages) >= 5
    assert not [m for _, _, m in plant.messages if "fmi2" in m], plant.messages


# --------------------------------------------------------------- FMU state bytes
def test_every_single_bit_flip_of_a_state_is_rejected(plant):
    plant.init()
    assert plant.step(0.0, 0.01)[0] == OK
    check_every_bit_flip_rejected(plant)
    assert plant.step(0.01, 0.01)[0] == OK


def test_deserialize_reuses_a_given_state(plant):
    plant.init()
    check_deserialize_reuses_the_state(plant)


def test_double_free_and_freed_handles_are_errors_not_crashes(cs_dir):
    assert check_double_free_is_an_error("test_fmu_native3", "Raw3", cs_dir) >= 1


def test_state_pointer_rules(plant):
    plant.init()
    st, s = plant.get_state()
    first = s.value
    assert st == OK and first
    assert plant.get_state(s)[0] == OK and s.value == first          # reused, not leaked
    assert plant.lib.fmi3FreeFMUState(plant.c, C.byref(s)) == OK and s.value is None
    assert plant.lib.fmi3FreeFMUState(plant.c, C.byref(s)) == OK     # NULL: nothing to do


def test_state_round_trip_restores_values_and_clock(plant):
    plant.init()
    assert plant.set("u", [0.3]) == OK
    assert plant.step(0.0, 0.01)[0] == OK
    _, state = plant.get_state()
    data = plant.serialize(state)
    assert data[:8] == b"SBCFMU3\0" and b"pickle" not in data
    x_saved = plant.get("x")[1]
    assert plant.step(0.01, 0.01)[0] == OK and plant.step(0.02, 0.01)[0] == OK
    st, restored = plant.deserialize(data)
    assert st == OK
    assert plant.lib.fmi3SetFMUState(plant.c, restored) == OK
    np.testing.assert_array_equal(plant.get("x")[1], x_saved)
    assert plant.step(0.01, 0.01)[0] == OK                     # clock restored to 0.01
    for s in (state, restored):
        assert plant.lib.fmi3FreeFMUState(plant.c, C.byref(s)) == OK


def test_truncated_corrupted_foreign_and_crafted_state_bytes_are_errors(plant, ctrl_dir, me):
    plant.init()
    ctrl = Raw3(ctrl_dir)
    try:
        ctrl.init()
        check_state_bytes_rejected(plant, ctrl, lambda: plant.step(0.0, 0.01)[0])
    finally:
        ctrl.free()
    me.init()                                  # same FMU family, other interface and token
    _, mstate = me.get_state()
    assert plant.deserialize(me.serialize(mstate))[0] == ERROR
    assert me.free_state(mstate) == OK


def test_fmpy_master_with_discrete_update_flags_at_true_completes(me_dir):
    """A master that starts every output of fmi3UpdateDiscreteStates at true (fmusim)
    runs the event iteration once and integrates to the end."""
    me = Raw3(me_dir, me=True)
    try:
        me.init()
        flags = [B(True) for _ in range(5)]
        t_next = D(1.0)
        for _ in range(3):            # the master loops while discreteStatesNeedUpdate
            assert me.lib.fmi3UpdateDiscreteStates(me.c, *map(C.byref, flags),
                                                   C.byref(t_next)) == OK
            if not flags[0].value:
                break
        assert [f.value for f in flags] == [False] * 5
        assert me.lib.fmi3EnterContinuousTimeMode(me.c) == OK
        n = C.c_size_t()
        me.lib.fmi3GetNumberOfContinuousStates(me.c, C.byref(n))
        x, dx = (D * n.value)(), (D * n.value)()
        h = 1e-4
        for k in range(1, 51):        # explicit Euler to t = 5 ms
            assert me.lib.fmi3GetContinuousStates(me.c, x, n.value) == OK
            assert me.lib.fmi3GetContinuousStateDerivatives(me.c, dx, n.value) == OK
            assert me.lib.fmi3SetTime(me.c, k * h) == OK
            xs = (D * n.value)(*(np.array(x[:]) + h * np.array(dx[:])))
            assert me.lib.fmi3SetContinuousStates(me.c, xs, n.value) == OK
        assert me.lib.fmi3Terminate(me.c) == OK
        assert np.all(np.isfinite(x[:]))
    finally:
        me.free()


# ------------------------------------------------------------------ native host
def _raw_run(folder, me, u, steps, h):
    """Reference for the C host: the same run through ctypes in this process."""
    r = Raw3(folder, me=me)
    try:
        r.init(exit=False)
        assert r.set("u", [u]) == OK
        assert r.lib.fmi3ExitInitializationMode(r.c) == OK
        rows, t = [], 0.0
        if me:
            flags, t_next = [B(True) for _ in range(5)], D(1.0)
            assert r.lib.fmi3UpdateDiscreteStates(r.c, *map(C.byref, flags), C.byref(t_next)) == OK
            assert r.lib.fmi3EnterContinuousTimeMode(r.c) == OK
            n = C.c_size_t()
            r.lib.fmi3GetNumberOfContinuousStates(r.c, C.byref(n))
            x, dx = (D * n.value)(), (D * n.value)()
        for k in range(1, steps + 1):
            if me:
                assert r.lib.fmi3GetContinuousStates(r.c, x, n.value) == OK
                assert r.lib.fmi3GetContinuousStateDerivatives(r.c, dx, n.value) == OK
                t = k * h
                xs = (D * n.value)(*[a + h * b for a, b in zip(x, dx)])
                assert r.lib.fmi3SetTime(r.c, t) == OK
                assert r.lib.fmi3SetContinuousStates(r.c, xs, n.value) == OK
            else:
                st, _, t, _, _ = r.step(t, h)
                assert st == OK
            rows.append([t, *r.get("x")[1]])
        return np.array(rows)
    finally:
        r.free()


@pytest.mark.parametrize("kind", ["cs", pytest.param("me", marks=pytest.mark.slow)])
def test_native_c_host_needs_no_environment_and_returns_from_main(kind, cs_dir, me_dir):
    """tests/c_host/fmu3_host.c dlopens the FMU binary with nothing but PATH set (no
    LD_PRELOAD, no PYTHONHOME), runs it and returns from main: 5/5 runs, numbers equal
    to the same run through ctypes in this process."""
    import os
    import subprocess

    from fmpy import read_model_description

    from fmu_support import TESTS
    from fmus.native import find_compiler
    need_compiler()
    exe = tmpdir() / "fmu3_host"
    subprocess.run([find_compiler(), "-O2", "-o", str(exe), str(TESTS / "c_host" / "fmu3_host.c"),
                    "-ldl"], check=True)
    folder = Path(cs_dir if kind == "cs" else me_dir)
    md = read_model_description(str(folder / "modelDescription.xml"))
    iface = md.coSimulation if kind == "cs" else md.modelExchange
    var = {v.name: v for v in md.modelVariables}
    n_x = int(var["x"].dimensions[0].start)
    h, steps, u = (0.01, 20, 0.4) if kind == "cs" else (1e-4, 50, 0.4)
    args = [str(exe), kind, str(folder / "binaries" / "x86_64-linux" / f"{iface.modelIdentifier}.so"),
            str(folder / "resources") + "/", md.guid, str(var["u"].valueReference), str(u),
            str(var["x"].valueReference), str(n_x), str(steps), str(h)]
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    runs = [subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
            for _ in range(5)]
    assert [r.returncode for r in runs] == [0] * 5, [r.stderr[-1500:] for r in runs]
    data = np.loadtxt(runs[0].stdout.splitlines())
    assert data.shape == (steps, 1 + n_x)
    np.testing.assert_allclose(data, _raw_run(folder, kind == "me", u, steps, h), rtol=0,
                               atol=1e-13)
    assert all(r.stdout == runs[0].stdout for r in runs)
