# pfh-fit: calibrating the actuator model from a recording (pfh_ros/analysis/fit.py).
# The recording's topics come from analyze.yaml (displacements_topic, voltage_topics), the
# parameters not fitted from the base parameter file (actuator.yaml unless --params says).
# Command-line options override these.
model: bouc_wen                     # linear, bouc_wen or prandtl_ishlinskii (the hysteresis fitted)
float64_stage: pha                  # the stage a Float64 displacement topic measures, unless --stages
hold: zoh                           # the drive between samples: zoh (as actuator_node) or foh
# s: a recording that starts at a voltage other than 0 V is taken to start after the drive rose
# to it from rest at 0 V and held it this long (as actuator_node under a waveform_node that holds
# its first value until started): the hysteresis, friction and creep carry that history.
# 0: from rest under the first voltage, without memory.
prehistory: 10.0
# What a recording must have to be fitted
min_samples: 200                    # displacement samples
min_voltage_span: 1.0               # V, peak to peak of the voltage: below it the drive is constant
creep_min_hold: 1.0                 # s, a hold this long (a decade past 0.1 s) is needed for --creep
hold_tolerance: 1.0e-3              # V, the voltage of a hold stays within this of its first value
sampling_tolerance: 0.25            # fraction of the step by which a sample may miss the sample grid
# The fit (scipy.optimize.least_squares, trust-region reflective)
tolerance: 1.0e-8                   # its xtol, ftol and gtol
# The same for the search's polishes with the holds' levels free (with --friction): the polish
# with the levels given back, at `tolerance`, follows them and the intervals are taken there.
search_tolerance: 1.0e-6
max_evaluations: 60                 # function evaluations per pass
diff_step: 1.0e-6                   # relative step of the finite-difference Jacobian
interval_step: 1.0e-3               # relative step of the central differences the intervals take (across the friction's stick-slip switches)
# MB: the Jacobian (8 bytes x samples x stages x quantities fitted) is held within this; a
# recording whose Jacobian would be larger is fitted on the lowest frequencies of its residual
# that fit (docs/fit.md, section 4): 60 s at 1 kHz of three stages needs 19 MB.
jacobian_budget: 24.0
confidence: 0.95                    # of the reported intervals
determined_relative_ci: 0.1         # a parameter is determined when its interval's half-width is below this fraction of its value
# Starting values for effects that the base file has switched off (zero)
start_output_piston_mass: 1.0e-3    # kg
start_seal_viscous_friction: 0.1    # N*s/m
start_seal_coulomb_friction: 0.05   # N
start_creep_per_decade: 0.01        #
# The search (docs/fit.md, section 4): seeded starts screened, the configured start and the best
# of the others polished at once, one process each; the lower minimum wins.
starts: 12                          # starts screened, the configured one included
workers: 2                          # processes (1: all in this one)
seed: 0                             # the starts' seed: the same recording gives the same fit
# Whether to trust the fit (docs/fit.md, section 4)
noise_min_hold: 0.5                 # s, the sensor's noise is estimated on holds this long (else from the high-frequency part)
noise_ratio_limit: 1.5              # a residual more than this times the noise: not a trusted fit
correlation_limit: 3.0              # a residual correlated this many times longer than the noise: not a trusted fit
failed_percent: 10.0                # %, a residual above this part of the stroke: the fit failed (exit status 3)
mode_content: 1.0e-4                # the load mode is determined only with this fraction of the drive's variance about it, below Nyquist
