"""sbcontrol_core.state (issue 17, item 1): a state to restore is checked against the
receiving object before anything changes -- keys, types, array dtypes and exact shapes,
finite scalars, the ranges the object's own methods enforce -- and a genuine state is
restored exactly, also one taken on another sub-step grid of a hyperbolic plant."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from sbcontrol_core.base import SbcontrolError
from sbcontrol_core.state import Optional, Range, check_object_state, check_state


def test_check_state_rules():
    template = {"t": 0.0, "X": np.zeros(3), "n": 2, "on": True, "name": "a",
                "held": (np.zeros(2), np.zeros(1)), "t0": Optional(0.0), "h": Range(1.0, 0.5, 2.0)}
    good = {"t": 1.5, "X": np.ones(3), "n": 7, "on": False, "name": "b",
            "held": (np.ones(2), np.ones(1)), "t0": None, "h": 0.75}
    check_state(good, template)
    check_state({**good, "t0": 3.0, "t": 2}, template)            # an int is a number
    bad = [({**good, "extra": 1}, "unknown keys"), ({k: v for k, v in good.items() if k != "n"},
                                                       "lacks the keys"),
           ({**good, "X": np.ones(4)}, "shape (3,)"), ({**good, "X": np.ones(3, np.float32)},
                                                        "float64 array"),
           ({**good, "X": [0.0, 0.0, 0.0]}, "must be an array"), ({**good, "t": np.inf}, "finite"),
           ({**good, "t": "1"}, "must be a number"), ({**good, "n": -1}, ">= 0"),
           ({**good, "n": True}, "must be an int"), ({**good, "on": 1}, "must be a bool"),
           ({**good, "held": (np.ones(2),)}, "tuple of 2"), ({**good, "t0": np.nan}, "finite"),
           ({**good, "h": 0.1}, "outside"), ({**good, "h": np.nan}, "finite"),
           ({**good, "name": None}, "must be a str"), ("x", "must be a dict")]
    for state, why in bad:
        with pytest.raises(SbcontrolError, match=why.replace("(", r"\(").replace(")", r"\)")):
            check_state(state, template)


def _regulation():
    from sbcontrol_core.examples import get_example, resolve_parameters
    ex = get_example("automatica2023-regulation")
    p = resolve_parameters(ex)
    return ex, p


def test_plant_state_of_another_substep_grid_restores_and_a_crafted_h_is_rejected():
    ex, p = _regulation()
    plant = ex.make_plant(p)
    h0 = plant.h
    plant.step(np.array([0.1, -0.1]), h0 / 2)                 # moves onto the h0/2 grid
    state = plant.get_state()
    assert state["h"] == pytest.approx(h0 / 2) and state["X"].size != ex.make_plant(p).X.size
    fresh = ex.make_plant(p)
    fresh.set_state(state)
    np.testing.assert_array_equal(fresh.X, state["X"])
    assert fresh.h == state["h"]
    for h, why in ((1e-7, "outside"), (np.nan, "finite"), (10 * h0, "outside")):
        target = ex.make_plant(p)
        before = target.get_state()
        with pytest.raises(SbcontrolError, match=why):
            target.set_state({**state, "h": h})
        after = target.get_state()                            # nothing changed
        assert after["h"] == before["h"] and np.array_equal(after["X"], before["X"])
    with pytest.raises(SbcontrolError, match="shape"):
        ex.make_plant(p).set_state({**state, "X": np.zeros(2_000_000)})


def test_regulator_observer_shapes_are_checked_and_a_genuine_state_restores():
    ex, p = _regulation()
    ctrl = ex.make_controller(p, 20)
    state = ctrl.get_state()
    crafted = copy.deepcopy(state)
    crafted["ode"]["omega"] = np.zeros(5_000_000)
    with pytest.raises(SbcontrolError, match=r"\['omega'\] must be a float64 array of shape"):
        ctrl.set_state(crafted)
    crafted = copy.deepcopy(state)
    crafted["own"]["evil"] = 1
    with pytest.raises(SbcontrolError, match="unknown keys"):
        ctrl.set_state(crafted)
    for own, ode in (("t0", "t"),):                           # None before the first sample,
        ok = copy.deepcopy(state)                             # a number after it
        ok["own"][own], ok["ode"][ode] = 0.5, 0.5
        check_object_state(ctrl, ok)
    ctrl.set_state(state)
    assert ctrl.get_state()["ode"]["omega"].shape == state["ode"]["omega"].shape
