"""Calibrating the actuator model from a recording of the voltage and the displacement.

The recording (any rosbag2 MCAP bag, read by :func:`pfh_ros.analysis.recording.read_recording`)
gives the voltage at the stack and the displacement of one, two or all three stages. The model
is :class:`pfh_ros.model.nonideal.NonidealModel` started at rest under the first voltage and
run through the recorded voltage by its compiled kernel; :func:`scipy.optimize.least_squares`
(trust-region reflective, bounded) fits the parameters that the data can show, each stage's
residual weighted by the inverse of its stroke:

- the static chain: ``d33`` always, ``flexure_gain`` when the PSA and the APA are measured,
  ``hydraulic_gain`` when the PHA and a stage before it are (the output piston's diameter
  follows it, so that the file stays consistent); each measured stage's sensitivity and the
  gain ratios between measured stages are reported;
- the reflected-load mode: ``output_piston_mass`` (its frequency) and
  ``seal_viscous_friction`` (its damping and the lag of the output);
- hysteresis: Bouc-Wen ``alpha``, ``beta``, ``gamma`` (fitted as beta + gamma and
  beta - gamma >= 0, so that |gamma| <= beta holds), or the Prandtl-Ishlinskii hysteretic
  fraction, its play thresholds fixed as configured and started from the linear least squares
  of the displacement on the voltage and the mean play output;
- with ``creep``: ``creep_per_decade`` (the recording must hold the voltage);
- with ``friction``: ``seal_coulomb_friction``;
- a sensor offset per measured stage (reported, not written: it belongs to the sensor).

The stack's own mode (18 kHz for the paper's values) lies far above the Nyquist frequency of a
recording at 1 kHz: it is reported as not identifiable and left as configured, as is everything
else not listed. Intervals: ``t * sqrt(diag(s^2 (J^T J)^-1))`` from the Jacobian at the solution,
the residuals weighted by each stage's own scatter; a parameter is *determined* when its
interval's half-width is below ``determined_relative_ci`` of its value. A parameter the data
leaves undetermined is put back to its configured value and the rest fitted again.

Settings: ``config/fit.yaml``; refusals (:class:`FitError`) say in one line what is missing.

Layers: :mod:`.settings` (``config/fit.yaml``, :class:`FitError`), :mod:`.samples` (a bag on the
model's grid), :mod:`.problem` (the least-squares problem), :mod:`.solver` (:func:`fit`),
:mod:`.report` (:class:`FitResult`). The command line, the report's text and the parameter file
it writes are :mod:`pfh_ros.cli.fit`.
"""

from pfh_ros.analysis.fit.problem import Problem, predict
from pfh_ros.analysis.fit.report import Estimate, FitResult, rms_error
from pfh_ros.analysis.fit.samples import Samples, load_samples, longest_hold, samples_from
from pfh_ros.analysis.fit.settings import FIT_SPECS, MODELS, FitError, FitSettings
from pfh_ros.analysis.fit.solver import fit

__all__: list[str] = [
    "FIT_SPECS",
    "MODELS",
    "Estimate",
    "FitError",
    "FitSettings",
    "FitResult",
    "Problem",
    "Samples",
    "fit",
    "load_samples",
    "longest_hold",
    "predict",
    "rms_error",
    "samples_from",
]
