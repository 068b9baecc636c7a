# pfh-sim, the offline simulation: what it runs when no option says otherwise.
# The drive itself comes from waveform.yaml, the model from actuator.yaml.
duration: 2.0                       # s
rate: 10000.0                       # Hz, the simulation step is 1/rate
discretisation: zoh                 # zoh or foh
# pfh-sim --servo: the position waveform of the servoed stage (its shape and frequency are the
# drive's); the servo runs at actuator_node's rate_hz with the servo.* of the parameter file.
servo_position_pp: 8.0e-3           # m, 8 mm of the output stage's 10.1 mm stroke
servo_position_offset: 5.05e-3      # m, mid-stroke of the output stage at 0 ... 150 V
