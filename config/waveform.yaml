# The waveform generator and voltage amplifier of the paper's Fig. 1b: a 15 Vpp, 1 Hz sine
# with a 7.5 V offset, amplified 10 times, so that the stack sees 0 ... 150 V.
# pfh-sim takes its default drive from here (amplifier_gain x the generator's signal);
# waveform_node (`--ros-args --params-file`) declares every key below with these defaults.
# Voltages are at the generator's output unless said otherwise; voltage_cmd is
# amplifier_gain x the generator's output, clamped to [out_min, out_max].
/**:
  ros__parameters:
    # The generator's signal
    waveform: sine                  # sine, square, triangle, sawtooth, dc, step, ramp, chirp, file
    amplitude_pp: 15.0              # V, peak to peak (step, ramp: the rise; file: not used)
    offset: 7.5                     # V (file: not used)
    frequency: 1.0                  # Hz, > 0 (sine, square, triangle, sawtooth, dc)
    phase_deg: 0.0                  # deg, phase at the start
    duty_cycle: 0.5                 # square: fraction of the period spent high, in (0, 1)
    step_time: 0.0                  # s, step and ramp: when the rise begins, after the start
    ramp_time: 1.0                  # s, > 0, ramp: duration of the rise
    chirp_start_frequency: 1.0      # Hz, > 0
    chirp_end_frequency: 100.0      # Hz, > 0, kept once reached
    chirp_time: 10.0                # s, > 0, duration of the sweep
    chirp_sweep: linear             # linear or logarithmic
    file_path: ""                   # file: CSV of 'time_s, voltage_v' rows, one period, repeated
    # The amplifier
    amplifier_gain: 10.0            # V/V, > 0
    out_min: 0.0                    # V at the stack: voltage_cmd is clamped to [out_min, out_max]
    out_max: 150.0                  # V at the stack, > out_min
    # The run: it begins start_delay after the start (autostart or ~/start) and lasts
    # forever, or `cycles`, or `duration`, or the amplitude sweep: at most one of them non-zero.
    start_delay: 0.0                # s, >= 0
    cycles: 0                       # periods (chirp: its cycles; file: the CSV's), >= 0 (0: not limited by cycles)
    duration: 0.0                   # s, >= 0 (0: not limited by time)
    after: hold                     # after the run and while stopped: hold (the last value), offset, zero
    # Amplitude sweep for the paper's Fig. 3: each amplitude_pp (V) held for sweep_cycles periods,
    # about the same offset; 0 sweep_cycles: no sweep. x10 these are 15 ... 150 Vpp at the stack.
    sweep_amplitudes_pp: [1.5, 3.0, 4.5, 6.0, 7.5, 9.0, 10.5, 12.0, 13.5, 15.0]
    sweep_cycles: 0                 # periods per amplitude, >= 0
    # The node
    rate_hz: 1000.0                 # Hz, publishing rate of voltage_cmd and generator_output
    autostart: true                 # start on launch; false: wait for ~/start
    start_subscribers: 0            # the first message waits for this many matched subscriptions of its two topics in all; 0: at once
    start_topics: [""]              # and until each of these topics has another node's subscription and a message heard (e.g. stage_displacements); [""]: none
