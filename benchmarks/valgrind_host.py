"""fmpy host script for benchmarks/valgrind_host.sh (by hand: too slow for CI).

FMU2Slave loop of the csl2024 plant + controller with the native binary built with
-g -O1 (same fmi2_cs.c), 30 steps, terminate, free, remove the unzip folders, exit.
Usage: python benchmarks/valgrind_host.py PLANT.fmu CONTROLLER.fmu [STEPS]
"""
import shutil
import sys
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmus.native import compile_binary


def open_fmu(path, name):
    md = read_model_description(path)
    d = extract(path, unzipdir=tempfile.mkdtemp(prefix="vg_"))
    ident = md.coSimulation.modelIdentifier
    compile_binary(Path(d) / "binaries" / "linux64" / f"{ident}.so", extra_flags=("-g", "-O1"))
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=ident, instanceName=name)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f, d, {v.name: v.valueReference for v in md.modelVariables}, md


def main(plant, ctrl, steps=30):
    (p, pd, pvr, _), (c, cd, cvr, cmd) = open_fmu(plant, "plant"), open_fmu(ctrl, "controller")
    cin = [v.name for v in cmd.modelVariables if v.causality == "input"]
    h = 1e-3
    for k in range(steps):
        c.setReal([cvr[n] for n in cin], p.getReal([pvr[n] for n in cin]))
        p.setReal([pvr["u"]], c.getReal([cvr["u"]]))
        p.doStep(k * h, h)
        c.doStep(k * h, h)
    print("w =", p.getReal([pvr["w[1]"], pvr["w[2]"]]), flush=True)
    for f, d in ((p, pd), (c, cd)):
        f.terminate()
        f.freeInstance()
        shutil.rmtree(d)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 30)
