"""Plant != model (issue 19, item 1): a physical parameter set for the plant alone changes the
plant and not the controller, in-process and through the FMUs."""
import json

import numpy as np
import pytest

from fmu_support import REAL, built, fmu_dir
from sbcontrol.cli import main
from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example, plant_parameters, resolve_parameters
from sbcontrol_core.loop import CoreIO, Recorder, run_closed_loop, run_master, sample_count

T_END = 0.1


def _max_diff(a, b):
    ca, cb = a.columns(), b.columns()
    assert list(ca) == list(cb)
    return max(max(float(np.max(np.abs(ca[k] - cb[k]))) for k in ca),
               float(np.max(np.abs(a.x - b.x))))


def _assembled(ex, controller_values, plant_values, t_end=T_END, M=30):
    """The loop put together by hand: plant and controller from the given value sets."""
    io = CoreIO(ex.make_plant(plant_values), ex.make_controller(controller_values, M), M,
                ex.dt)
    rec = run_master(io, Recorder(ex, controller_values, sample_count(t_end, ex.dt), ex.dt),
                     ex.dt)
    return rec.result({})


def test_plant_params_change_the_plant_and_not_the_controller_in_process():
    ex = get_example(REAL)
    values = resolve_parameters(ex)
    plant_values = dict(values, r=25.0)
    res = run_closed_loop(ex, t_end=T_END, plant_params={"r": 25.0})
    # bit for bit the loop of a plant with r = 25 and a controller with r = 20
    assert _max_diff(res, _assembled(ex, values, plant_values)) == 0.0
    # ... and neither the nominal loop nor the loop whose controller also knows r = 25
    assert _max_diff(res, run_closed_loop(ex, t_end=T_END)) > 1e-4
    assert _max_diff(res, run_closed_loop(ex, t_end=T_END, params={"r": 25.0})) > 1e-4
    assert res.settings["params"]["r"] == 20.0 and res.settings["plant_params"]["r"] == 25.0
    assert {k: v for k, v in res.settings["plant_params"].items() if k != "r"} == \
        {k: v for k, v in res.settings["params"].items() if k != "r"}


def test_a_controller_parameter_cannot_be_the_plants_own():
    ex = get_example(REAL)
    with pytest.raises(SbcontrolError, match="k0 of csl2024 is not physical"):
        plant_parameters(ex, resolve_parameters(ex), {"k0": 3.0})
    with pytest.raises(SbcontrolError, match="out of range"):      # still validated
        plant_parameters(ex, resolve_parameters(ex), {"N_plant": 2})
    assert [p.name for p in ex.parameters if p.physical] == ["r"]


def test_cli_plant_set_records_both_sets_and_rejects_a_controller_name(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", REAL, "--t-end", "0.02", "--plant-set", "r=25", "--out", str(out),
                 "--no-plot"]) == 0
    info = json.loads((out / "summary.json").read_text())
    assert info["settings"]["params"]["r"] == 20.0
    assert info["settings"]["plant_params"]["r"] == 25.0
    assert "plant.r=25" in info["changed_parameters"]
    assert "plant.r=25" in capsys.readouterr().out
    assert main(["run", REAL, "--t-end", "0.02", "--plant-set", "k1=3", "--out",
                 str(tmp_path / "no")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "k1 of csl2024 is not physical" in err
    assert not (tmp_path / "no").exists()           # rejected before anything is made


def test_show_says_which_parameters_are_physical(capsys):
    assert main(["show", REAL]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("  ")]
    at = lines[0].index(" model ") + 1                    # the column under its header
    rows = {line.split()[0]: line[at:].split()[0] for line in lines[1:]}
    assert rows["r"] == "physical" and rows["k0"] == "controller"
    assert rows["w0[2]"] == "plant" and rows["n_series"] == "controller"


def test_plant_fmu_gets_its_own_values_and_the_controller_fmu_the_nominal_ones():
    from sbcontrol.cosim import parameter_assignments, run_fmu_closed_loop
    ex = get_example(REAL)
    built(REAL, 30)
    res = run_fmu_closed_loop(ex, t_end=T_END, M=30, fmu_dir=fmu_dir(REAL, 30),
                              plant_params={"r": 25.0})
    ref = run_closed_loop(ex, t_end=T_END, plant_params={"r": 25.0})
    assert _max_diff(res, ref) <= 1e-9                    # the mixed loop, through FMI
    assert _max_diff(res, run_closed_loop(ex, t_end=T_END)) > 1e-4
    assert _max_diff(res, run_closed_loop(ex, t_end=T_END, params={"r": 25.0})) > 1e-4
    assert res.settings["plant_params"]["r"] == 25.0 and res.settings["params"]["r"] == 20.0
    # the plant FMU is handed r = 25, the controller FMU r = 20
    plant = dict((n, v) for n, v, _ in parameter_assignments(ex, res.settings["plant_params"],
                                                             "plant"))
    ctrl = dict((n, v) for n, v, _ in parameter_assignments(ex, res.settings["params"],
                                                            "controller"))
    assert plant["r"] == 25.0 and ctrl["r"] == 20.0


@pytest.mark.parametrize("module", ["automatica2023", "automatica2023_regulation"])
def test_hyperbolic_plant_has_its_own_transport_speeds(module):
    """lambda_factor scales the plant's speeds, so its travel times
    phi_k(1) = int_0^1 dz / lambda_k(z) (2.4) shrink by the factor; the controller and its
    kernel keep the nominal system (it does not read lambda_factor).  The regulation
    example has it through the shared builder, and its plant keeps the disturbance."""
    import importlib

    from sbcontrol_core.examples import automatica2023 as hyp
    mod = importlib.import_module(f"sbcontrol_core.examples.{module}")
    ex = mod.EXAMPLE
    assert ex.parameter("lambda_factor").physical
    assert "lambda_factor" not in [n for n, _, _ in _assignments(ex, "controller")]
    assert "lambda_factor" in [n for n, _, _ in _assignments(ex, "plant")]
    nominal = mod.make_plant({}).system
    assert nominal is mod.system()
    faster = mod.make_plant({"lambda_factor": 1.25}).system
    np.testing.assert_allclose(faster.phi1, nominal.phi1 / 1.25, rtol=1e-12)
    np.testing.assert_allclose(faster.Delta_minus, np.array(hyp.DELTA_MINUS_PAPER) / 1.25,
                               rtol=2e-4)
    assert (faster.n_d, faster.name) == (nominal.n_d, nominal.name)
    assert mod.make_plant({"lambda_factor": 1.25}).system is faster      # built once


def test_the_hyperbolic_examples_share_the_standard_parameters():
    """One builder (examples/_hyperbolic.py): the regulation example's kernel, plant and
    predictor parameters are automatica2023's, except the defaults it passes."""
    from sbcontrol_core.examples import automatica2023, automatica2023_regulation
    a, r = automatica2023.EXAMPLE, automatica2023_regulation.EXAMPLE
    shared = [p.name for p in a.parameters if p.name != "tracking"]
    assert shared == [p.name for p in r.parameters if p.name in shared]
    for name in shared:
        pa, pr = a.parameter(name), r.parameter(name)
        differs = [f for f in pa.__dataclass_fields__ if getattr(pa, f) != getattr(pr, f)]
        assert differs == (["default"] if name == "cascaded" else []), name


def _assignments(ex, role):
    from sbcontrol.cosim import parameter_assignments
    return parameter_assignments(ex, resolve_parameters(ex), role)
