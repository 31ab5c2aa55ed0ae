"""Helpers shared by the tests of the native FMI 2 and FMI 3 binaries
(test_fmu_native.py, test_fmu_native3.py): raw ctypes calls of the FMU-state API,
the state-byte rejection checks, fresh host processes, stock-binary builds."""
from __future__ import annotations

import ctypes as C
import functools
import os
import re
import struct
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fmu_support import TESTS, tmpdir

OK, WARNING, DISCARD, ERROR, FATAL = range(5)


def need_compiler():
    from fmus.native import find_compiler
    if find_compiler() is None:
        pytest.skip("no C compiler: the FMUs keep the stock pythonfmu binary")


def stock_build(name, M, out_dir, **kwargs):
    """build_example with SBCONTROL_STOCK_BINARY=1 (the pythonfmu / pythonfmu3 binary)."""
    from fmus.build import build_example
    old = os.environ.get("SBCONTROL_STOCK_BINARY")
    os.environ["SBCONTROL_STOCK_BINARY"] = "1"
    try:
        return build_example(name, M, out_dir, **kwargs)
    finally:
        if old is None:
            del os.environ["SBCONTROL_STOCK_BINARY"]
        else:
            os.environ["SBCONTROL_STOCK_BINARY"] = old


def stock_numbers(code, **values):
    """Run ``code`` in a fresh process with SBCONTROL_STOCK_BINARY=1 and return the dict
    ``result`` of arrays it defines: the stock pythonfmu(3) binaries never load into the
    test process, whose exit they could abort.  ``values`` become variables of the code
    (by repr).

    The helper ends by ``os._exit(0)`` right after saving the result, on purpose: its
    numbers are the reference, the stock binaries' teardown is not under test, and that
    teardown does fail -- 1 of 8 fmpy processes that simulated the stock pythonfmu 0.7.0
    csl2024 plant and then exited normally aborted after printing its result ("corrupted
    double-linked list", status 134; 0 of 16 with pythonfmu3 0.3.4's CS and ME, measured
    2026-12-18).  A normal exit would make the comparison tests flaky for a reason
    outside them; our binaries' exit is tested by the fresh-process tests instead
    (test_fresh_fmpy_processes_exit_with_their_own_status, the C hosts)."""
    import numpy as np
    out = tmpdir() / "stock_result.npz"
    script = "\n".join([
        f"import sys; sys.path[:0] = [{str(TESTS)!r}, {str(TESTS.parent)!r}]",
        "import os", "import numpy as np",
        *(f"{k} = {v!r}" for k, v in values.items()),
        code,
        f"np.savez({str(out)!r}, **{{k: np.asarray(v) for k, v in result.items()}})",
        "sys.stdout.flush(); sys.stderr.flush(); os._exit(0)  # see the docstring"])
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=900, cwd=str(TESTS.parent),
                       env={**os.environ, "SBCONTROL_STOCK_BINARY": "1"})
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def unzip(path):
    out = tmpdir() / Path(path).stem
    with zipfile.ZipFile(path) as z:
        z.extractall(out)
    return out


def fnv1a(data):
    """64-bit FNV-1a (the binaries' checksum); numba for long data."""
    import numpy as np
    a = np.frombuffer(bytes(data), np.uint8)
    if a.size < 100_000:
        h = 1469598103934665603
        for b in a.tolist():
            h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
        return h
    return int(_fnv1a_jit()(a))


@functools.lru_cache(maxsize=None)
def _fnv1a_jit():
    import numba
    import numpy as np

    @numba.njit
    def fnv(a):
        h = np.uint64(1469598103934665603)
        p = np.uint64(1099511628211)
        for b in a:
            h = (h ^ np.uint64(b)) * p
        return h
    return fnv


STATE_HDR = 72


def seal_state(header, payload):
    """Header + payload with the size and checksum fields recomputed as the binaries
    compute them (version 1: FNV-1a of the payload; version 2: of header bytes 0..63 and
    the payload), i.e. as anyone can: the checksum detects corruption, not tampering."""
    header = bytearray(header[:STATE_HDR])
    header[56:64] = struct.pack("=Q", len(payload))
    version = struct.unpack("=I", header[8:12])[0]
    covered = (bytes(header[:64]) if version >= 2 else b"") + payload
    header[64:72] = struct.pack("=Q", fnv1a(covered))
    return bytes(header) + payload


def craft_state_bytes(data, edit):
    """Serialized FMU-state bytes whose decoded state is ``edit(state)`` (the binding's
    data-only format: sha256 line + JSON), with every checksum recomputed."""
    from fmus.state import decode_state, encode_state
    state = edit(decode_state(data[STATE_HDR:]))
    return seal_state(data[:STATE_HDR], encode_state(state))


def slave_class(folder):
    """The Python slave class an unzipped FMU's native binary instantiated."""
    res = Path(folder) / "resources"
    module = (res / "slavemodule.txt").read_text().split()[0]
    name = re.search(r"^class\s+(\w+)\s*\(", (res / f"{module}.py").read_text(), re.M).group(1)
    return getattr(sys.modules[module], name)


class RawCalls:
    """FMU-state and lifetime calls of a raw ctypes instance (``self.lib``, ``self.c``,
    ``self.messages``); ``API`` names the functions of the FMI version."""

    API: dict = {}

    def _f(self, key):
        return getattr(self.lib, self.API[key])

    def declare_state_api(self):
        """ctypes prototypes of the FMU-state functions (same C signatures in FMI 2 and 3)."""
        vp, sz = C.c_void_p, C.c_size_t
        protos = {"reset": [vp], "get_state": [vp, C.POINTER(vp)], "set_state": [vp, vp],
                  "free_state": [vp, C.POINTER(vp)], "size": [vp, vp, C.POINTER(sz)],
                  "serialize": [vp, vp, C.c_char_p, sz],
                  "deserialize": [vp, C.c_char_p, sz, C.POINTER(vp)], "free": [vp]}
        for key, args in protos.items():
            self._f(key).argtypes = args
        self._f("free").restype = None

    def reset(self):
        return self._f("reset")(self.c)

    def get_state(self, state=None):
        state = state if state is not None else C.c_void_p()
        return self._f("get_state")(self.c, C.byref(state)), state

    def set_state(self, state):
        return self._f("set_state")(self.c, state)

    def free_state(self, state):
        return self._f("free_state")(self.c, C.byref(state))

    def serialize(self, state):
        n = C.c_size_t(0)
        assert self._f("size")(self.c, state, C.byref(n)) == OK
        buf = C.create_string_buffer(n.value)
        assert self._f("serialize")(self.c, state, buf, n.value) == OK
        return buf.raw

    def deserialize(self, data):
        state = C.c_void_p()
        return self._f("deserialize")(self.c, data, len(data), C.byref(state)), state

    def logged(self, text):
        return any(text in m for _, _, m in self.messages)

    def free(self):
        if self.c:
            self._f("free")(self.c)
            self.c = None


def check_state_bytes_rejected(raw, other, step0):
    """Truncated, corrupted, foreign (``other``: an initialized instance of another FMU)
    and crafted state bytes are errors before Python sees them; a genuine state restores
    and leaves the error state.  ``raw`` is initialized; ``step0()`` -> doStep status."""
    _, state = raw.get_state()
    data = raw.serialize(state)
    for n in (0, 8, 71, 72, len(data) - 1):
        assert raw.deserialize(data[:n])[0] == ERROR, n
        assert raw.set_state(state) == OK                   # restore leaves the error state
    flipped = bytearray(data)
    flipped[-3] ^= 0xFF
    assert raw.deserialize(bytes(flipped))[0] == ERROR and raw.logged("checksum")
    assert raw.set_state(state) == OK
    _, ostate = other.get_state()
    assert raw.set_state(ostate) == ERROR and raw.logged("another FMU")
    assert raw.deserialize(other.serialize(ostate))[0] == ERROR
    assert other.free_state(ostate) == OK
    assert raw.set_state(state) == OK
    payload = b"not a state"                                    # valid header, bad payload
    status, crafted = raw.deserialize(seal_state(data[:72], payload))
    if status == OK:                          # the slave may defer the rejection to set
        assert raw.set_state(crafted) == ERROR
        assert raw.free_state(crafted) == OK
    else:
        assert status == ERROR
    assert step0() == ERROR                                     # error state ...
    assert raw.set_state(state) == OK                           # ... left by a restore
    assert step0() == OK
    assert raw.free_state(state) == OK and not state.value


def check_sys_path_stable(make):
    """Instantiating and freeing (``make()`` -> raw instance) does not grow sys.path."""
    make().free()
    n = len(sys.path)
    for _ in range(5):
        r = make()
        assert r.c, r.messages
        r.free()
    assert len(sys.path) == n


# host scripts' common part: an fmpy instance from instantiate to the end of initialization
FMPY_START = """
def start(f, fmi):
    f.instantiate()
    if fmi == 2:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
    else:
        f.enterInitializationMode(startTime=0.0)
    f.exitInitializationMode()
"""

# a host script for fresh processes: argv = fmi plant controller me_or_- h mode status.
# modes: loop (plant/controller pair, unzip folders removed), keep (folders kept), ten
# (5 pairs), simulate (simulate_fmu of the CS plant), simulate_me (of the ME plant),
# cosim (FMI 2: libcosim's fixed-step master, execution left to interpreter exit)
HOST_SCRIPT = """
import shutil, sys, tempfile
import numpy as np
from fmpy import extract, read_model_description, simulate_fmu
fmi, plant, ctrl, me, h, mode, status = sys.argv[1:]
fmi, h, status = int(fmi), float(h), int(status)
if mode.startswith("simulate"):
    kw = {"step_size": h} if fmi == 2 else {"start_values": {"u": 0.3}}
    r = simulate_fmu(me if mode == "simulate_me" else plant, stop_time=3 * h,
                     output_interval=h, **kw)
    assert all(np.isfinite(r[n]).all() for n in r.dtype.names)
    sys.exit(status)
if mode == "cosim":                             # libcosim's fixed-step master
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.WARNING)
    md = {r: read_model_description(p) for r, p in (("plant", plant), ("controller", ctrl))}
    vr = {r: {v.name: v.valueReference for v in m.modelVariables} for r, m in md.items()}
    ex = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    idx = {r: ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=p, instance_name=r))
           for r, p in (("plant", plant), ("controller", ctrl))}
    for n in [v.name for v in md["controller"].modelVariables if v.causality == "input"]:
        assert ex.connect_real_variables(idx["plant"], vr["plant"][n],
                                         idx["controller"], vr["controller"][n]) == 0
    assert ex.connect_real_variables(idx["controller"], vr["controller"]["u"],
                                     idx["plant"], vr["plant"]["u"]) == 0
    obs = CosimObserver.create_last_value()
    assert ex.add_observer(observer=obs)
    assert ex.simulate_until(target_time=int(round(30 * h * 1e9)))
    w = obs.last_real_values(slave_index=idx["plant"], variable_references=[vr["plant"]["w[1]"]])
    assert np.isfinite(w).all()
    sys.exit(status)            # the execution and its slaves go at interpreter exit

""" + FMPY_START + """

def open_fmu(path, name):
    md = read_model_description(path)
    d = extract(path, unzipdir=tempfile.mkdtemp())
    if fmi == 2:
        from fmpy.fmi2 import FMU2Slave as Slave
    else:
        from fmpy.fmi3 import FMU3Slave as Slave
    f = Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName=name)
    start(f, fmi)
    return f, d, {v.name: v for v in md.modelVariables}, md


def copy(src, svar, dst, dvar, names):
    if fmi == 2:
        dst.setReal([dvar[n].valueReference for n in names],
                    src.getReal([svar[n].valueReference for n in names]))
        return
    for n in names:
        size = int(np.prod([int(d.start) for d in svar[n].dimensions])) if svar[n].dimensions else 1
        dst.setFloat64([dvar[n].valueReference], src.getFloat64([svar[n].valueReference], size))


pairs = 5 if mode == "ten" else 1
fmus = [open_fmu(path, f"{name}{i}") for i in range(pairs)
        for path, name in ((plant, "plant"), (ctrl, "controller"))]
for i in range(pairs):
    (p, _, pvar, _), (c, _, cvar, cmd) = fmus[2 * i], fmus[2 * i + 1]
    cin = [v.name for v in cmd.modelVariables if v.causality == "input"]
    for k in range(30 if pairs == 1 else 5):
        copy(p, pvar, c, cvar, cin)
        copy(c, cvar, p, pvar, ["u"])
        p.doStep(k * h, h)
        c.doStep(k * h, h)
for f, d, _, _ in fmus:
    f.terminate()
    f.freeInstance()
    if mode != "keep":
        shutil.rmtree(d)
sys.exit(status)
"""


def run_fresh_processes(script_text, argv, n):
    """Run ``n`` fresh Python processes of ``script_text`` (argv(i): its arguments; the
    last is the exit status expected), two at a time; the failures."""
    script = tmpdir() / "host_script.py"
    script.write_text(script_text)

    def run(i):
        args = [str(a) for a in argv(i)]
        out = subprocess.run([sys.executable, str(script), *args], capture_output=True,
                             text=True, timeout=600)
        return i, int(args[-1]), out.returncode, out.stderr[-1500:]

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(run, range(n)))
    return [(i, rc, err) for i, want, rc, err in results if rc != want]


def check_every_bit_flip_rejected(raw):
    """Every single-bit flip of a serialized state (header and payload) is rejected with
    an error before Python sees it (the checksum covers the whole header; the reserved
    field must be zero); the instance keeps working (``raw`` initialized)."""
    _, state = raw.get_state()
    data = bytearray(raw.serialize(state))
    f = raw._f("deserialize")
    out = C.c_void_p()
    accepted = []
    for i in range(len(data)):
        for bit in range(8):
            data[i] ^= 1 << bit
            buf = bytes(data)
            if f(raw.c, buf, len(buf), C.byref(out)) != ERROR or out.value:
                accepted.append((i, bit))
            data[i] ^= 1 << bit
    assert not accepted, f"{len(accepted)} of {8 * len(data)} flips accepted: {accepted[:10]}"
    assert raw.set_state(state) == OK                   # leaves the error state
    assert raw.free_state(state) == OK


def _rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def check_deserialize_reuses_the_state(raw, n=300):
    """DeSerialize into a non-NULL *FMUstate reuses it (same pointer, its previous content
    released: memory does not grow with n calls; it leaked 4-17 kB per call)."""
    _, state = raw.get_state()
    data = raw.serialize(state)
    f = raw._f("deserialize")
    assert f(raw.c, data, len(data), C.byref(state)) == OK
    first = state.value
    for _ in range(20):                                  # warm-up (allocator pools)
        assert f(raw.c, data, len(data), C.byref(state)) == OK
    before = _rss_kb()
    for _ in range(n):
        assert f(raw.c, data, len(data), C.byref(state)) == OK and state.value == first
    grown = _rss_kb() - before
    assert grown < max(1024, n * len(data) // 1024 // 4), (grown, len(data))
    assert raw.set_state(state) == OK
    assert raw.free_state(state) == OK
    stale = C.c_void_p(first)                            # freed: reusing it is an error
    assert f(raw.c, data, len(data), C.byref(stale)) == ERROR and raw.logged("freed")


# a fresh process: argv = test module, unzipped FMU folder.  Double frees and uses of
# freed handles through the raw C API of the module's Raw class.
DOUBLE_FREE_SCRIPT = """
import ctypes as C, importlib, sys
sys.path.insert(0, %(tests)r)
mod = importlib.import_module(sys.argv[1])
OK, ERROR = 0, 3
p = mod.%(raw)s(sys.argv[2])
assert p.c, p.messages
p.init()
st, s = p.get_state()
copy = C.c_void_p(s.value)
assert p.free_state(s) == OK and not s.value
assert p.free_state(copy) == ERROR, "double free of a copied FMU state pointer"
assert p.set_state(copy) == ERROR, "a freed FMU state was restored"
st, s2 = p.get_state()
assert p.free_state(s2) == OK
c = C.c_void_p(p.c)
p.free()
p._f("free")(c)                                  # double free of the instance: ignored
p.c = c.value
assert p.reset() == ERROR, "a freed instance was reset"
print("DONE", flush=True)
"""


def check_double_free_is_an_error(module, raw_class, folder):
    """DOUBLE_FREE_SCRIPT in fresh processes under glibc with MALLOC_CHECK_ and, where
    installed, under jemalloc (which hands freed memory back unchanged: the magic-number
    guard let a double free through there)."""
    script = tmpdir() / "double_free.py"
    script.write_text(DOUBLE_FREE_SCRIPT % {"tests": str(TESTS), "raw": raw_class})
    envs = [{"MALLOC_CHECK_": "3"}]
    jemalloc = Path("/usr/lib/x86_64-linux-gnu/libjemalloc.so.2")
    if jemalloc.exists():
        envs.append({"LD_PRELOAD": str(jemalloc)})
    for extra in envs:
        r = subprocess.run([sys.executable, str(script), module, str(folder)],
                           capture_output=True, text=True, timeout=600,
                           env={**os.environ, **extra})
        assert r.returncode == 0 and "DONE" in r.stdout, (extra, r.stdout[-2000:],
                                                           r.stderr[-3000:])
    return len(envs)
