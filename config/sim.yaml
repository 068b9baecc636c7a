# pfh-sim, the offline simulation: what it runs when no option says otherwise.
# The drive itself comes from waveform.yaml, the model from actuator.yaml.
duration: 2.0                       # s
rate: 10000.0                       # Hz, the simulation step is 1/rate
discretisation: zoh                 # zoh or foh
