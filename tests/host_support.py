"""Helpers of the tests that run the FMUs in hosts we did not write (test only).

* :func:`write_host_config`, :func:`host_environment`: prepare a run of the native C
  host ``tests/c_host/fmu_host.c``::

      python tests/host_support.py PLANT.fmu CONTROLLER.fmu WORKDIR [--dt 0.001] [--steps 50]

  unzips both FMUs into WORKDIR, writes WORKDIR/host.cfg (libpython, unzip folders,
  model identifiers, GUIDs, step, value references) and prints the environment a
  host that embeds Python needs (PYTHONHOME, PYTHONPATH).
* :func:`build_container`: one FMU Container (fmu-manipulation-toolbox) holding the
  plant and controller FMUs wired as the closed loop; it exposes the plant outputs
  ``w[...]``, ``x_inf`` and the controller output ``u``.
"""
from __future__ import annotations

import argparse
import os
import shutil
import site
import sys
import tempfile
from pathlib import Path

from fmus.native import libpython

__all__ = ["libpython", "host_environment", "write_host_config", "build_container"]


def host_environment():
    """PYTHONHOME / PYTHONPATH for an interpreter embedded in a native host."""
    paths = [p for p in site.getsitepackages() + [site.getusersitepackages()]
             if os.path.isdir(p)]
    return {"PYTHONHOME": sys.base_prefix, "PYTHONPATH": os.pathsep.join(paths)}


def write_host_config(plant, controller, work, dt, steps, libpy=None, unzipped=None):
    """Unzip the FMUs into ``work`` and write ``work/host.cfg``; return its path.
    ``unzipped(fmu) -> folder``: use those folders instead of unzipping into ``work``."""
    from fmpy import extract, read_model_description
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    paths = {"plant": plant, "controller": controller}
    md = {r: read_model_description(str(p)) for r, p in paths.items()}
    dirs = {r: unzipped(p) if unzipped else extract(str(p), unzipdir=str(work / r))
            for r, p in paths.items()}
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


def build_container(paths, out, step_size, exposed=None, sequential=True):
    """Build ``out`` (.fmu) from ``paths`` = {"plant": fmu, "controller": fmu}.

    ``sequential=True`` steps the embedded FMUs one after the other inside each
    container step (plant first); ``step_size`` is the internal communication step.
    """
    from fmpy import read_model_description
    from fmu_manipulation_toolbox.assembly import AssemblyNode

    out = Path(out)
    md = {r: read_model_description(str(p)) for r, p in paths.items()}
    c_in = [v.name for v in md["controller"].modelVariables if v.causality == "input"]
    u = [v.name for v in md["controller"].modelVariables if v.causality == "output"]
    if exposed is None:
        exposed = [v.name for v in md["plant"].modelVariables
                   if v.causality == "output" and (v.name.startswith("w[") or v.name == "x_inf")]
    with tempfile.TemporaryDirectory(prefix="sbc_container_") as tmp:
        tmp = Path(tmp)
        for role, p in paths.items():
            shutil.copy2(p, tmp / f"{role}.fmu")
        node = AssemblyNode(out.name, step_size=step_size, sequential=sequential,
                            auto_link=False, auto_input=False, auto_output=False)
        node.add_fmu("plant.fmu")
        node.add_fmu("controller.fmu")
        for name in c_in:
            node.add_link("plant.fmu", name, "controller.fmu", name)
        for name in u:
            node.add_link("controller.fmu", name, "plant.fmu", name)
            node.add_output("controller.fmu", name, name)
        for name in exposed:
            node.add_output("plant.fmu", name, name)
        node.make_fmu(tmp)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(tmp / out.name), out)
    return out


if __name__ == "__main__":
    sys.exit(main())
