"""Adding a plant output touches the plant and its example only (issue 16, item 3):
tests/fmu_energy_example.py adds ``energy`` = |w|^2 to the dummy plant; it appears as a
plant FMU output (FMI 2 and 3), in the FMU closed loop and in result.csv."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_support import TESTS, tmpdir

NAME, M = "fmu-dummy-energy", 10
FILES = (str(TESTS / "fmu_dummy_example.py"), str(TESTS / "fmu_energy_example.py"))


def _example():
    import fmu_energy_example
    return fmu_energy_example.EXAMPLE


def _build(fmi):
    from fmus.build import build_example
    out = tmpdir() / f"energy{fmi}"
    return out, build_example(NAME, M, out, fmi=fmi, module="fmu_energy_example",
                              extra_files=FILES)


def test_a_new_plant_output_reaches_the_fmu_the_loop_and_the_csv():
    from fmpy import read_model_description
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol.results import read_csv, write_csv
    from sbcontrol_core.loop import run_closed_loop
    ex = _example()
    out_dir, paths = _build(2)
    var = {v.name: v for v in read_model_description(str(paths["plant"])).modelVariables}
    assert var["energy"].causality == "output" and "energy" in var["energy"].description
    assert not any(v.name == "energy" for v in
                   read_model_description(str(paths["controller"])).modelVariables)
    ref = run_closed_loop(ex, t_end=0.2, M=M)
    res = run_fmu_closed_loop(ex, t_end=0.2, M=M, fmu_dir=out_dir, module="fmu_energy_example",
                              extra_files=FILES)
    # the column is the plant's |w|^2 at every sample, in-process and through the FMUs
    for r in (ref, res):
        np.testing.assert_allclose(r.diagnostics["energy"], np.sum(r.w ** 2, axis=1),
                                   rtol=1e-14, atol=0)
    np.testing.assert_array_equal(res.diagnostics["energy"], ref.diagnostics["energy"])
    np.testing.assert_array_equal(res.u, ref.u)
    csv = tmpdir() / "energy.csv"
    write_csv(res, csv)
    np.testing.assert_array_equal(read_csv(csv)["energy"], res.diagnostics["energy"])


def test_a_new_plant_output_is_an_fmi3_array_output():
    pytest.importorskip("pythonfmu3")
    from fmpy import read_model_description
    _, paths = _build(3)
    for kind in ("plant_cs", "plant_me"):
        var = {v.name: v for v in read_model_description(str(paths[kind])).modelVariables}
        assert var["energy"].causality == "output", kind
