"""Concurrent first instantiation of one FMU (issue 17, item 3): two host threads
instantiating the same native FMU at the same moment, 20 rounds (each round on a fresh
copy of the unzipped FMU, so each is a first import of its slave module), in a fresh
process; and a few such processes at once.  Both instances of every round must come
up and step (before: "has no attribute 'Csl2024Plant'" from a half-executed module, and
the helper setup could race).  FMI 2 and FMI 3 binaries."""
from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

from fmu_support import REAL, built, built3, has_example, tmpdir
from native_support import FMPY_START, need_compiler

pytestmark = [pytest.mark.skipif(not has_example(REAL), reason="csl2024 not written yet"),
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux only")]

# argv: fmi fmu rounds.  Prints "ROUND k ok" per round; exit 0 if every round worked.
SCRIPT = r"""
import shutil, sys, tempfile, threading
from pathlib import Path
from fmpy import extract, read_model_description
fmi, fmu, rounds = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
md = read_model_description(fmu)
base = Path(extract(fmu))
if fmi == 2:
    from fmpy.fmi2 import FMU2Slave as Slave
else:
    from fmpy.fmi3 import FMU3Slave as Slave
failures = []
""" + FMPY_START + r"""

def run(folder, name, barrier):
    try:
        f = Slave(guid=md.guid, unzipDirectory=str(folder),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        barrier.wait()
        start(f, fmi)
        f.doStep(0.0, 1e-3)
        f.terminate()
        f.freeInstance()
    except BaseException as exc:
        failures.append(f"{name}: {exc!r}")

for k in range(rounds):
    folder = Path(tempfile.mkdtemp()) / f"copy{k}"
    shutil.copytree(base, folder)
    barrier = threading.Barrier(2)
    threads = [threading.Thread(target=run, args=(folder, f"r{k}t{i}", barrier))
               for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    print("ROUND", k, "ok" if not failures else failures, flush=True)
    if failures:
        sys.exit(1)
"""


def _fmu(fmi):
    need_compiler()
    return built(REAL, 30)["plant"] if fmi == 2 else built3(REAL, 30)["plant_cs"]


def _run(fmi, rounds, processes):
    script = tmpdir() / "concurrent_instantiation.py"
    script.write_text(SCRIPT)
    fmu = _fmu(fmi)

    def one(_):
        return subprocess.run([sys.executable, str(script), str(fmi), str(fmu), str(rounds)],
                              capture_output=True, text=True, timeout=900)

    with ThreadPoolExecutor(processes) as pool:
        results = list(pool.map(one, range(processes)))
    bad = [(r.returncode, (r.stdout + r.stderr)[-3000:]) for r in results if r.returncode != 0]
    assert not bad, bad
    assert all(f"ROUND {rounds - 1} ok" in r.stdout for r in results)


@pytest.mark.parametrize("fmi", [2, 3])
def test_two_threads_instantiate_one_fmu_twenty_times(fmi):
    _run(fmi, rounds=20, processes=1)


@pytest.mark.parametrize("fmi", [2, 3])
def test_several_processes_instantiate_one_fmu_at_once(fmi):
    _run(fmi, rounds=2, processes=3)
