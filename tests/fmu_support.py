"""Shared helpers of the FMU tests: FMUs built once per test session.

``built(name, M)`` builds (memoized, into one temporary folder removed at exit)
the plant and controller FMUs of a registered example or of the dummy test
example ``fmu-dummy`` (tests/fmu_dummy_example.py).
"""
from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
DUMMY_FILE = TESTS / "fmu_dummy_example.py"
_TMP = Path(tempfile.mkdtemp(prefix="sbcontrol_fmu_tests_"))
atexit.register(shutil.rmtree, _TMP, True)

REAL = "csl2024"


def has_example(name):
    from sbcontrol_core.examples import example_names
    return name in example_names()


def example(name):
    if name == "fmu-dummy":
        import fmu_dummy_example
        return fmu_dummy_example.EXAMPLE
    from sbcontrol_core.examples import get_example
    return get_example(name)


def build_kwargs(name):
    if name == "fmu-dummy":
        return {"module": "fmu_dummy_example", "extra_files": (str(DUMMY_FILE),)}
    return {}


def fmu_dir(name, M):
    return _TMP / f"{name}_M{M}"


@functools.lru_cache(maxsize=None)
def built(name, M):
    """{role: path} of the FMUs of ``name`` at ``M`` (built once per session)."""
    from fmus.build import build_example
    return build_example(name, M, fmu_dir(name, M), **build_kwargs(name))


def tmpdir():
    return Path(tempfile.mkdtemp(dir=_TMP))


@functools.lru_cache(maxsize=None)
def host_unzipped(path):
    """One unzipped folder per FMU file and session for the native C hosts, which only
    read it: the numba cache that the first host process writes into its resources/
    serves the later ones (a fresh unzip costs each C-host run ~7 s of CPU compiling the
    csl2024 controller again).  Tests that check a fresh unzip extract their own."""
    from fmpy import extract
    return Path(extract(str(path), unzipdir=tempfile.mkdtemp(dir=_TMP, prefix="host_")))


class Instance:
    """Minimal fmpy wrapper: name-based get/set, captured log, status codes."""

    def __init__(self, path, name="inst", start=True, params=None):
        from sbcontrol.cosim import FmuInstance
        self.inst = FmuInstance(path, name, unzip_root=str(_TMP))
        self.fmu = self.inst.fmu
        self.vr = self.inst.vr
        self.md = self.inst.md
        if start:
            self.start(params)

    def start(self, params=None):
        self.fmu.setupExperiment(startTime=0.0)
        for n, v in (params or {}).items():
            if self.md_var(n).type == "Integer":
                self.fmu.setInteger([self.vr[n]], [int(v)])
            else:
                self.fmu.setReal([self.vr[n]], [float(v)])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def md_var(self, name):
        return self.inst.variables[name]

    def get(self, names):
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def set(self, names, values):
        self.fmu.setReal([self.vr[n] for n in names], list(map(float, values)))

    def step(self, t, h):
        """doStep status code (0 ok, 2 discard, ...), never raising."""
        return self.inst.raw("fmi2DoStep")(self.fmu.component, t, h, 1)

    def names(self, causality):
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    @property
    def messages(self):
        return self.inst.messages

    def close(self):
        self.inst.close()


@functools.lru_cache(maxsize=None)
def built3(name, M):
    """{kind: path} of the FMI 3.0 FMUs of ``name`` at ``M`` (once per session)."""
    from fmus.build import build_example
    return build_example(name, M, fmu_dir(name, M) / "fmi3", fmi=3, **build_kwargs(name))


class Instance3:
    """fmpy FMI 3 co-simulation instance with array-aware get/set by name."""

    def __init__(self, path, name="inst3", params=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Slave
        self.md = read_model_description(str(path))
        self.var = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(dir=_TMP))
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate()
        self.fmu.enterInitializationMode(startTime=0.0)
        for n, v in (params or {}).items():
            self.set(n, v)
        self.fmu.exitInitializationMode()

    def size(self, name):
        v = self.var[name]
        return int(np.prod([int(d.start) for d in v.dimensions])) if v.dimensions else 1

    def get(self, name):
        return np.array(self.fmu.getFloat64([self.var[name].valueReference], self.size(name)))

    def set(self, name, values):
        v = self.var[name]
        if v.type == "Int32":
            self.fmu.setInt32([v.valueReference], [int(x) for x in np.ravel(values)])
        else:
            self.fmu.setFloat64([v.valueReference], [float(x) for x in np.ravel(values)])

    def close(self):
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)
