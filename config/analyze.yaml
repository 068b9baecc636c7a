# pfh-analyze: which topics of a recording hold the experiment, and how an amplitude sweep is
# recognised. Command-line options override the topics.
displacements_topic: /stage_displacements   # sensor_msgs/msg/JointState, names psa, apa, pha, position in m
servo_reference_topic: /servo_reference     # sensor_msgs/msg/JointState, the servo's reference; tracking reported when present
voltage_topics: [/applied_voltage, /voltage_cmd]   # std_msgs/msg/Float64 in V at the stack; the first present is used
# A sweep: the drive's peak-to-peak voltage, taken period by period, spans at least
# sweep_min_span (a fraction of its largest value) over at least sweep_min_levels levels that
# differ by more than sweep_level_tolerance (a fraction).
sweep_min_span: 0.2
sweep_min_levels: 3
sweep_level_tolerance: 0.02
