# pfh-tune: the servo's gains designed from the model (pfh_ros/tune.py, TUNE_SPECS).
# The loop: the linearised plant sampled at the actuator file's rate_hz with a zero-order hold
# (the voltage computed from sample k acts from k to k+1: one sample from measurement to
# effect), delay_samples more, and the PID (through the mode filter where one is asked).
phase_margin: 45.0                  # deg       least phase margin of the loop
gain_margin: 6.0                    # dB        least gain margin
max_sensitivity: 2.0                #           largest |1/(1 + L)| (6 dB)
delay_samples: 0                    #           computation delay beyond the hold's sample
mode_filter_damping: 0.0            #           0: no mode filter (the bench measured it: worse
                                    #           under a friction unlike the configured one)
derivative_filter_samples: 1.0      #           the derivative's filter time constant, in samples
# The friction feed-forward written with the gains (where the model has Coulomb friction)
friction_velocity_band: 1.0e-3      # m/s       smooth sign: tanh(v/band)
friction_adaptation: 30.0           # 1/s       learns a friction unlike the configured one
friction_error_gain: 10.0           # 1/s       the error's share of the sign's argument
# The motion profile toward position_cmd: the limits at which the inverse dynamics asks this
# share of the stroke (acceleration a/w_n^2, velocity 2*zeta*v/w_n at the lowest mode)
profile_fraction: 0.05
