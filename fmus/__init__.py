"""FMI adapters of sbcontrol: thin FMU classes over :mod:`sbcontrol_core`.

* :mod:`fmus.naming`  - the FMU variable interface (names, descriptions, layout);
  pure Python, shared by the adapters, the orchestration and the SSP writer.
* :mod:`fmus.adapter` - FMI 2.0 co-simulation plant and controller (pythonfmu).
* :mod:`fmus.adapter3` - FMI 3.0 plant (model exchange + co-simulation) and
  controller (co-simulation) with array variables (pythonfmu3).
* :mod:`fmus.build`   - builds the FMUs (used by the top-level ``build_fmu.py``).

No numerics live here: every FMI call maps to a ``Plant``/``Controller`` call.
"""
