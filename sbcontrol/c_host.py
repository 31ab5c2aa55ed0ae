"""Prepare a run of the native C host (tests/c_host/fmu_host.c).

    python -m fmus.c_host PLANT.fmu CONTROLLER.fmu WORKDIR [--dt 0.001] [--steps 50]

unzips both FMUs into WORKDIR, writes WORKDIR/host.cfg (libpython, unzip folders,
model identifiers, GUIDs, step, value references) and prints the environment a
host that embeds Python needs (PYTHONHOME, PYTHONPATH).
"""
from __future__ import annotations

import argparse
import os
import site
import sys
from pathlib import Path

from fmus.native import libpython

__all__ = ["libpython", "host_environment", "write_host_config"]


def host_environment():
    """PYTHONHOME / PYTHONPATH for an interpreter embedded in a native host."""
    paths = [p for p in site.getsitepackages() + [site.getusersitepackages()]
             if os.path.isdir(p)]
    return {"PYTHONHOME": sys.base_prefix, "PYTHONPATH": os.pathsep.join(paths)}


def write_host_config(plant, controller, work, dt, steps, libpy=None):
    """Unzip the FMUs into ``work`` and write ``work/host.cfg``; return its path."""
    from fmpy import extract, read_model_description
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    paths = {"plant": plant, "controller": controller}
    md = {r: read_model_description(str(p)) for r, p in paths.items()}
    dirs = {r: extract(str(p), unzipdir=str(work / r)) for r, p in paths.items()}
    vr = {r: {v.name: v.valueReference for v in m.modelVariables} for r, m in md.items()}
    c_in = [v.name for v in md["controller"].modelVariables if v.causality == "input"]
    u = [v.name for v in md["controller"].modelVariables if v.causality == "output"]
    libpy = libpy or libpython()
    if libpy is None:
        raise RuntimeError("this Python has no shared libpython (build with --enable-shared)")
    cfg = [libpy]
    for r in ("plant", "controller"):
        cfg += [str(Path(dirs[r]).resolve()), md[r].coSimulation.modelIdentifier, md[r].guid]
    cfg += [repr(float(dt)), str(int(steps))]
    cfg += [str(len(c_in))] + [str(vr["plant"][n]) for n in c_in]
    cfg += [str(len(c_in))] + [str(vr["controller"][n]) for n in c_in]
    cfg += [str(len(u))] + [str(vr["controller"][n]) for n in u]
    cfg += [str(len(u))] + [str(vr["plant"][n]) for n in u]
    path = work / "host.cfg"
    path.write_text("\n".join(cfg) + "\n")
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("plant")
    parser.add_argument("controller")
    parser.add_argument("work")
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--steps", type=int, default=50)
    args = parser.parse_args(argv)
    cfg = write_host_config(args.plant, args.controller, args.work, args.dt, args.steps)
    env = host_environment()
    print(f"wrote {cfg}")
    for k, v in env.items():
        print(f"export {k}={v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
