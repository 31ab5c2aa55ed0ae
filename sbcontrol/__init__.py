"""sbcontrol: the application around the numerics of :mod:`sbcontrol_core`.

* :mod:`sbcontrol.cli`     - the ``sbcontrol`` command line
* :mod:`sbcontrol.results` - result.csv, summary.json, closed_loop.png
* :mod:`sbcontrol.cosim`   - the closed loop through the FMUs (fmpy) and the SSP writer

Imports point one way: ``sbcontrol`` -> ``fmus`` -> ``sbcontrol_core``.
"""
