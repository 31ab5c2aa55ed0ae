"""rope-transport through its FMUs (fmpy, FMI 2): equal to the in-process loop, closed and
open loop (the open loop's controller FMU carries the nominal plant as its state)."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_support import built, example, fmu_dir

NAME = "rope-transport"


@pytest.mark.parametrize("loop", ["closed", "open"])
def test_rope_fmu_loop_equals_in_process(loop):
    from sbcontrol.cosim import run_fmu_closed_loop
    from sbcontrol_core.loop import run_closed_loop
    ex = example(NAME)
    built(NAME, 30)
    params = {"loop": loop, "t0": 0.3}        # the transition (and the nominal input) starts
    ref = run_closed_loop(ex, t_end=1.0, M=30, params=params)
    res = run_fmu_closed_loop(ex, t_end=1.0, M=30, params=params, fmu_dir=fmu_dir(NAME, 30))
    ca, cb = ref.columns(), res.columns()
    assert list(ca) == list(cb)
    diffs = {k: float(np.max(np.abs(ca[k] - cb[k]))) for k in ca}
    diffs["x"] = float(np.max(np.abs(ref.x - res.x)))
    assert max(diffs.values()) <= 1e-9, diffs
    assert np.max(np.abs(res.u)) > 0.01                 # the tricopters do move
