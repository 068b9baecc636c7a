# pfh-experiment: the logged experiment of the README's first command. The nodes take their
# own settings from actuator.yaml, waveform.yaml and recorder.yaml (or the files given).
duration: 3.0                       # s, recorded time of the waveform (the paper's drive is 1 Hz)
output_folder: experiments          # where the bag folder is created (relative to the working folder)
startup_timeout: 30.0               # s, for the nodes to start and discover each other
stop_timeout: 15.0                  # s, for each node to exit after SIGINT
# pfh-experiment --servo: the closed-loop experiment, a position sine of the servoed stage
# (actuator_node's servo.stage) from waveform_node on position_cmd.
servo_position_pp: 8.0e-3           # m, peak to peak (8 mm of the output stage's 10.1 mm)
servo_position_offset: 5.05e-3      # m, mid-stroke
servo_frequency: 1.0                # Hz
