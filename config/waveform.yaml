# The waveform generator and voltage amplifier of the paper's Fig. 1b: a 15 Vpp, 1 Hz sine
# with a 7.5 V offset, amplified 10 times, so that the stack sees 0 ... 150 V.
# pfh-sim takes its default drive from here (amplifier_gain x the generator's signal).
/**:
  ros__parameters:
    waveform: sine                  # sine, square, triangle, sawtooth, dc, step
    amplitude_pp: 15.0              # V, generator side, peak to peak
    offset: 7.5                     # V, generator side
    frequency: 1.0                  # Hz
    phase_deg: 0.0                  # deg
    duty_cycle: 0.5                 # square: fraction of the period spent high, in (0, 1)
    step_time: 0.0                  # s, step: when the step from low to high happens
    amplifier_gain: 10.0            # V/V
