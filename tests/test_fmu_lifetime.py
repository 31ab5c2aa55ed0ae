"""Freeing an FMU instance frees its core at once (no reference cycle through the
adapter): memory stays flat over instantiate/free cycles (measured with the native
binary and fmpy: 0 kB per cycle for the automatica2023 controller, 412 kB before)."""
import gc
import weakref

import pytest

from fmu_support import example


@pytest.mark.parametrize("base, role", [("CoSimulation2", "plant"), ("CoSimulation2", "controller"),
                                        ("CoSimulation3", "plant"),
                                        ("CoSimulation3", "controller"),
                                        ("ModelExchange3", "plant")])
def test_adapter_frees_its_core_without_the_cycle_collector(base, role):
    import fmus.adapter as a2
    from fmus.naming import layout_from_plant
    from sbcontrol_core.examples import resolve_parameters
    if base.endswith("3"):
        a3 = pytest.importorskip("fmus.adapter3")
        cls = getattr(a3, base)
    else:
        cls = getattr(a2, base)
    ex = example("fmu-dummy")
    values = resolve_parameters(ex)
    lay = layout_from_plant(ex.make_plant(values), 10, ex.make_controller(values, 10)).to_dict()
    slave = type("Slave", (cls,), {"ROLE": role, "EXAMPLE": "fmu-dummy",
                                   "EXAMPLE_MODULE": "fmu_dummy_example", "M": 10, "LAYOUT": lay})
    gc.disable()
    try:
        inst = slave(instance_name="x", resources=".", visible=False)
        core = weakref.ref(inst.b.core)
        inst.b.log("a message through the weak log callback", 0)
        del inst
        assert core() is None
    finally:
        gc.enable()


def test_a_process_leaves_no_temporary_folder_behind(tmp_path):
    """The native binary compiled per process and the rope model module of an unwritable
    cache live in temporary folders that go with the process (they had piled up in /tmp:
    one sbcontrol_native_* per build, 169 on this machine)."""
    import os
    import subprocess
    import sys
    code = ("import fmus.native as n; p = n._binary(2); assert p is not None and p.exists(); "
            "from sbcontrol_core.hyperbolic.ropes import RopeModel; RopeModel(k0=4.375)")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    env = dict(os.environ, TMPDIR=str(tmp), SBCONTROL_CACHE=str(blocker))
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in tmp.iterdir()) == []
