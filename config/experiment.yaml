# pfh-experiment: the logged experiment of the README's first command. The nodes take their
# own settings from actuator.yaml, waveform.yaml and recorder.yaml (or the files given).
duration: 3.0                       # s, recorded time of the waveform (the paper's drive is 1 Hz)
output_folder: experiments          # where the bag folder is created (relative to the working folder)
startup_timeout: 30.0               # s, for the nodes to start and discover each other
stop_timeout: 15.0                  # s, for each node to exit after SIGINT
