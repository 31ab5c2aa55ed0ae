"""FMI adapters of sbcontrol: thin FMU classes over :mod:`sbcontrol_core`.

Runtime (bundled into every FMU, no pythonfmu import except in the adapters):

* :mod:`fmus.variables`, :mod:`fmus.binding` - what an FMU of one role does,
  FMI-version neutral: ``Variables`` -> ``Binding`` -> ``SteppedBinding`` (plants) /
  ``SampledBinding`` (controllers, signal sources).
* :mod:`fmus.state`, :mod:`fmus.model_description` - FMU state bytes (data only) and
  the reproducible modelDescription.
* :mod:`fmus.adapter` - FMI 2.0 co-simulation (pythonfmu), :mod:`fmus.adapter3` - FMI
  3.0 co-simulation and model exchange (pythonfmu3): variable registration only.

Build time: :mod:`fmus.build` (one FMU per role, used by ``build_fmu.py``),
:mod:`fmus.naming` (layout, module and class names), :mod:`fmus.native` (our FMI
binaries).  No numerics live here: every FMI call maps to a core call.
"""
