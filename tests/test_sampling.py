"""One owner of time (issue 15, item 1): the sample time derives every internal step; an
explicitly set step works at any value or is rejected with the reason; state feedback
reports only the columns that apply, in strict JSON (item 6)."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.examples import get_example, resolve_parameters
from sbcontrol_core.loop import with_hold_span
from sbcontrol_core.sampling import Sampling

REG = "automatica2023-regulation"


def test_sampling_rules():
    s = Sampling(1e-3)
    assert s.step("dtau", "free") == 1e-3 and s.step("dtau", "free", 7e-4) == 7e-4
    assert s.step("observer_dt", "multiple", 3e-3) == 3e-3
    assert s.step("hold_dt", "equal", 1e-3) == 1e-3
    with pytest.raises(SbcontrolError, match="no integer multiple"):
        s.step("observer_dt", "multiple", 1.5e-3)
    with pytest.raises(SbcontrolError, match="no integer multiple"):
        s.step("observer_dt", "multiple", 5e-4)       # finer than the samples it gets
    with pytest.raises(SbcontrolError, match="differs from the sample time"):
        s.step("hold_dt", "equal", 2e-3)
    with pytest.raises(SbcontrolError):
        s.step("dtau", "free", -1.0)
    with pytest.raises(SbcontrolError):
        Sampling(0.0)


@pytest.mark.parametrize("name", [REG, "automatica2023"])
def test_sample_time_owns_the_internal_steps(name):
    """Left unset, the predictor step, the observer step and the plant resolution are the
    sample time (so --dt alone refines the whole loop); set, they are kept when their rule
    allows them."""
    ex = get_example(name)
    values = resolve_parameters(ex, {})
    steps = [p.name for p in ex.parameters if p.step]
    assert {"dtau", "plant_h"} <= set(steps)
    for dt in (4e-3, 1e-3, 5e-4):
        out = with_hold_span(ex, values, {}, dt)
        assert all(out[k] == dt for k in steps), out
    given = {"dtau": 3e-4, "plant_h": 2.5e-4}
    out = with_hold_span(ex, resolve_parameters(ex, given), given, 1e-3)
    assert out["dtau"] == 3e-4 and out["plant_h"] == 2.5e-4


def test_observer_step_must_be_a_multiple_of_the_sample_time():
    ex = get_example(REG)
    given = {"observer_dt": 2e-3}
    assert with_hold_span(ex, resolve_parameters(ex, given), given, 1e-3)["observer_dt"] == 2e-3
    given = {"observer_dt": 1.5e-3}
    with pytest.raises(SbcontrolError, match="observer_dt = 0.0015 is no integer multiple"):
        with_hold_span(ex, resolve_parameters(ex, given), given, 1e-3)


def _cli(*args, cwd):
    code = "import sys; from sbcontrol.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=dict(os.environ),
                          capture_output=True, text=True, timeout=600)


def test_cli_rejects_a_mismatched_observer_step_in_one_line(tmp_path):
    r = _cli("run", REG, "--out", str(tmp_path / "o"), "--dt", "1e-3", "--t-end", "0.01",
             "--M", "20", "--set", "observer_dt=1.5e-3", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    msg = [line for line in r.stderr.splitlines() if "observer_dt" in line]
    assert len(msg) == 1 and "integer multiple of the sample time" in msg[0], r.stderr
    assert not (tmp_path / "o" / "result.csv").exists()


def _strict(text):
    def bad(token):
        raise ValueError(f"non-standard JSON token {token}")
    return json.loads(text, parse_constant=bad)


def test_state_feedback_reports_the_columns_that_apply(tmp_path):
    """feedback=state: no observer, so no e_wo / e_x columns (not NaN columns counted as
    divergence): exit status 0, summary.json strict JSON."""
    from sbcontrol.cli import main
    out = tmp_path / "state"
    # in this process (the exit status is main's return value; a fresh interpreter cost
    # ~2 s of imports and cache loads): the fresh-process CLI run is the test above
    assert main(["run", REG, "--out", str(out), "--t-end", "0.1", "--M", "20", "--no-plot",
                 "--set", "feedback=state"]) == 0
    with open(out / "result.csv") as fh:
        header = next(csv.reader(fh))
    assert "e_y" in header and "e_wo" not in header and "e_x" not in header
    info = _strict((out / "summary.json").read_text())
    assert info["status"] == "ok"
    assert "final_abs_e_wo" not in info and "final_abs_e_y" in info


def test_summary_is_strict_json_when_values_do_not_exist(tmp_path):
    """A NaN in the recorded rows (a diverged loop) or a timing of zero evaluations is
    written as null, never as a bare NaN token."""
    import numpy as np
    from sbcontrol.results import write_results
    from sbcontrol_core.loop import ClosedLoopResult
    res = ClosedLoopResult(example="automatica2023", time=np.array([0.0, 1.0]),
                           u=np.zeros((2, 2)), w=np.array([[0.0] * 3, [np.nan] * 3]),
                           x_inf=np.array([0.1, np.inf]), diagnostics={"inv[1]": np.array([0.0, np.nan])},
                           x=np.zeros((2, 4, 3)), settings={"dt": 1.0, "params": {}, "note": np.float64(np.nan)})
    info = write_results(res, str(tmp_path), plot=False)
    text = (tmp_path / "summary.json").read_text()
    parsed = _strict(text)
    assert info["status"] == "diverged" and parsed["final_x_inf"] is None
    assert parsed["controller_time_per_evaluation_s"] is None
    assert parsed["settings"]["note"] is None
