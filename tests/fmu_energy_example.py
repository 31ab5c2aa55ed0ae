"""The dummy example (tests/fmu_dummy_example.py) with one more plant output, the
ODE energy E(t) = |w(t)|^2: what adding a plant output takes (the plant and its
example, nothing else; docs/architecture.md, walkthrough 2)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from fmu_dummy_example import EXAMPLE as DUMMY, DummyPlant
from sbcontrol_core.examples import register


class EnergyPlant(DummyPlant):
    def outputs(self, M):
        out = super().outputs(M)
        out.extra["energy"] = float(self.w @ self.w)
        return out


EXAMPLE = register(replace(
    DUMMY, name="fmu-dummy-energy",
    description="the FMU dummy with the plant output energy = |w|^2 (test only)",
    make_plant=lambda p: EnergyPlant(p["w0"], p["x0"], p["N"]),
    diagnostics=lambda t, out, u, params: {**DUMMY.diagnostics(t, out, u, params),
                                           "energy": out["energy"]},
    diagnostic_names=DUMMY.diagnostic_names + ("energy",),
    output_descriptions={"energy": "ODE energy |w(t)|^2"}))
