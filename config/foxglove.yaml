# foxglove_node: the live view. A Foxglove WebSocket server bridging the project's topics (their
# CDR bytes untouched), the actuator's URDF and the stages' frames. `--ros-args --params-file`
# or `-p name:=value` overrides any of these.
/**:
  ros__parameters:
    host: "127.0.0.1"               # address to listen on; anything but loopback is logged at WARN
    port: 8765                      # the Foxglove app's default; 0: any free port (logged)
    # Topics bridged (relative names resolve in the node's namespace) as channels with message
    # encoding cdr and schema encoding ros2msg; the servo's topics are bridged once they exist.
    topics: ["stage_displacements", "applied_voltage", "voltage_cmd", "drive_current",
             "generator_output", "/diagnostics", "servo_reference", "position_cmd",
             "joint_commands", "joint_trajectory"]
    discovery_period: 0.5           # s, how often the ROS graph is searched for those topics
    max_rate_hz: 0.0                # Hz, at most this many messages per second per channel; 0: all
    queue_depth: 100                # messages the middleware keeps per topic between takes
    poll_period: 0.001              # s, the receive thread sleeps this long when all queues are empty,
    idle_poll_period: 0.05          # s, doubling up to this while nothing arrives
    # The 3D view: the URDF served as /robot_description and the frames of its links on /tf,
    # computed from the joint positions of joint_states_topic.
    robot_description_file: ""      # empty: the package's urdf/pfh_actuator.urdf
    joint_states_topic: "stage_displacements"
    frame_rate_hz: 30.0             # Hz, /tf while a client watches it
    visual_scale:                   # the motion shown in 3D is this many times the real one
      psa: 500.0                    # 20 um of stroke shown as 10 mm
      apa: 80.0                     # 128 um shown as 10 mm
      pha: 1.0                      # 10 mm as it is
    # Client publishing (Foxglove's Publish panel): off unless asked for, and only to these topics.
    client_publish: false
    client_publish_topics: ["voltage_cmd", "position_cmd"]
