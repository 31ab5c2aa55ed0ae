"""Helpers for third-party FMI hosts (kept out of sbcontrol_core).

``build_container``: one FMU Container (fmu-manipulation-toolbox) holding the
plant and controller FMUs wired as the closed loop; it exposes the plant
outputs ``w[...]``, ``x_inf`` and the controller output ``u``.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

__all__ = ["build_container"]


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
