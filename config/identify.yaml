# pfh-experiment --identify: the drive for identifying the model (pfh-fit), at the stack, in V.
# Within the device: 0 ... 150 V (actuator.yaml's v_min, v_max), and no faster than the
# realistic amplifier's current limit allows into the stack's 1.55 uF (64.5 V/ms): the fastest
# part, the chirp's 100 Hz at 60 Vpp, rises at pi*100*60 = 19 V/ms.
# 1. Raised-cosine cycles 0 ... A at each amplitude, up then down: the hysteresis loops and
#    their growth with the amplitude (Bouc-Wen, Prandtl-Ishlinskii), the friction's dead band.
sine_amplitudes_pp: [30.0, 60.0, 90.0, 120.0, 150.0, 120.0, 90.0, 60.0, 30.0]
sine_frequency: 1.0             # Hz
sine_cycles: 2                  # cycles per amplitude
# 2. A chirp about chirp_offset through the reflected-load mode (about 50 Hz for a 2 g piston).
chirp_offset: 75.0              # V
chirp_amplitude_pp: 60.0        # V
chirp_start_frequency: 1.0      # Hz
chirp_end_frequency: 100.0      # Hz
chirp_time: 15.0                # s, logarithmic sweep
# 3. Steps, each held: creep over two decades (0.1 s ... 10 s) and leakage.
step_levels: [75.0, 150.0, 0.0] # V, from where the chirp ends
step_hold: 9.0                  # s per level
rate: 1000.0                    # Hz, sample rate of the CSV played by waveform_node's file waveform
