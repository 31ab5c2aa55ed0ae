"""Crafted FMU-state bytes (issue 17, item 1): state bytes with valid checksums whose
decoded content does not fit the receiving instance -- an observer omega of 5,000,000
entries (it crashed the host in the numba observer core), a plant X of 2,000,000 entries
instead of the grid's node count (accepted before), a plant sub-step h below the h/16
floor of doStep (h = 1e-7 allocated 5.5 GB), unknown keys, out-of-range parameters --
are rejected with an FMI error status and a log message before anything of the
instance changes; the instance keeps working.  The cases run in a fresh host process
(fmpy over the native FMI 2 binary; the controller's, then the plant's), whose address
space is capped so a regression shows as a failure, not as a machine out of memory."""
from __future__ import annotations

import functools
import json
import subprocess
import sys

import pytest

from fmu_support import built, has_example, tmpdir
from native_support import need_compiler

NAME = "automatica2023-regulation"
M = 50
DT = 2e-3
pytestmark = [pytest.mark.skipif(not has_example(NAME), reason="regulation example missing"),
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux only")]

# argv: JSON [[fmu, role, [case, ...]], ...], one FMU after the other in this process.
# Steps the instance, saves its state, then per case restores crafted bytes (header and
# payload checksums recomputed, as anyone can), prints "CASE <role> <case> <status>",
# restores the saved state and steps again ("ALIVE <role> <case>").
SCRIPT = r"""
import json, resource, sys
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))   # a regression fails, no OOM
sys.path.insert(0, %(tests)r)
from native_support import craft_state_bytes
for fmu, role, cases in json.loads(sys.argv[1]):
    exec(BODY)
print("DONE", flush=True)
"""

BODY = r"""
md = read_model_description(fmu)
f = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=role)
f.instantiate()
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.exitInitializationMode()
vr = {v.name: v.valueReference for v in md.modelVariables}
inputs = [vr[v.name] for v in md.modelVariables if v.causality == "input"]
dt, k = %(dt)r, 0
def step():
    global k
    f.setReal(inputs, [0.1] * len(inputs))
    f.doStep(k * dt, dt)
    k += 1
for _ in range(3):
    step()
saved = f.getFMUstate()
data = f.serializeFMUstate(saved)
k_saved = k

def edit(state, case):
    core = state["core"]
    if case == "omega":
        core["ode"]["omega"] = np.zeros(5_000_000)
    elif case == "omega_short":
        core["ode"]["omega"] = np.zeros(1)
    elif case == "X":
        core["X"] = np.zeros(2_000_000)
    elif case == "h":
        core["h"] = 1e-7
    elif case == "h_nan":
        core["h"] = float("nan")
    elif case == "core_key":
        core["evil"] = 1.0
    elif case == "top_key":
        state["evil"] = 1.0
    elif case == "t_inf":
        state["t"] = float("inf")
    elif case == "count":
        core["ode"]["count"] = -5
    elif case == "dtype":
        core["ode"]["Bx"] = core["ode"]["Bx"].astype(np.float32)
    elif case == "parameter":
        state["values"][vr["plant_h"]] = 1e300
    return state

for case in cases:
    print("BEGIN", role, case, flush=True)
    try:
        crafted = f.deSerializeFMUstate(craft_state_bytes(data, lambda s: edit(s, case)))
        f.setFMUstate(crafted)
        f.freeFMUstate(crafted)
        status = 0
    except FMICallException as exc:
        status = 3 if "status 3" in str(exc) else -1
    print("CASE", role, case, status, flush=True)
    f.setFMUstate(saved)                             # the instance keeps working
    k = k_saved
    step()
    print("ALIVE", role, case, flush=True)
f.terminate()
f.freeInstance()
"""

CASES = {
    "controller": {
        "omega": "['omega'] must be a float64 array of shape (4,), got float64 (5000000,)",
        "omega_short": "['omega'] must be a float64 array of shape (4,)",
        "dtype": "['Bx'] must be a float64 array",
        "count": "['count'] = -5 must be >= 0",
        "core_key": "has unknown keys ['evil']"},
    "plant": {
        "X": "['X'] must be a float64 array of shape",
        "h": "['h'] = 1e-07 is outside",
        "h_nan": "['h'] = nan is not finite",
        "top_key": "has unknown keys ['evil']",
        "t_inf": "['t'] = inf is not finite",
        "parameter": "FMU state rejected: parameter values plant_h = 1e+300"},
}


@functools.lru_cache(maxsize=None)
def _run():
    """{role: {case: output of the case}}: one fresh host process runs the cases of both
    FMUs, the controller's and then the plant's (a process per FMU cost ~2 s more)."""
    from fmu_support import TESTS
    need_compiler()
    script = tmpdir() / "crafted_state.py"
    script.write_text(f"BODY = {BODY % {'dt': DT}!r}\n" + SCRIPT % {"tests": str(TESTS)})
    plan = [[str(built(NAME, M)[role]), role, ["genuine", *CASES[role]]] for role in sorted(CASES)]
    r = subprocess.run([sys.executable, str(script), json.dumps(plan)],
                       capture_output=True, text=True, timeout=900)
    out = r.stdout + r.stderr
    assert r.returncode == 0 and "DONE" in out, out[-3000:]
    return {role: {c: out.split(f"BEGIN {role} {c}\n", 1)[1].split("BEGIN ", 1)[0]
                   for c in cases} for _, role, cases in plan}


@pytest.mark.parametrize("role", sorted(CASES))
def test_crafted_state_is_an_error_with_a_message_and_the_instance_keeps_working(role):
    outs = _run()[role]
    # the crafting path itself keeps a genuine state restorable: the cases fail for
    # their edit, not for the resealing
    assert (f"CASE {role} genuine 0" in outs["genuine"]
            and f"ALIVE {role} genuine" in outs["genuine"]), outs
    for case, why in CASES[role].items():
        assert (f"CASE {role} {case} 3" in outs[case]
                and f"ALIVE {role} {case}" in outs[case]), outs[case]
        assert why in outs[case], (case, outs[case][-2000:])
