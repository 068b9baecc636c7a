# recorder_node: what it records, where, and how the bag is written (rosbag2 MCAP, version 9).
# `--ros-args --params-file` overrides any of these; `pfh-experiment` passes its own folder.
/**:
  ros__parameters:
    # Topics to record (relative names resolve in the recorder's namespace); topics that appear
    # later are picked up. topics_regex, when not empty, adds every topic it fully matches.
    topics: ["voltage_cmd", "generator_output", "applied_voltage", "stage_displacements", "/diagnostics"]
    topics_regex: ""
    discovery_period: 0.2           # s, how often the ROS graph is searched for new topics
    autostart: true                 # start a bag when the node starts (else call ~/start)
    output_folder: "."              # where bags are created (~ is expanded)
    bag_name: ""                    # empty: pfh_YYYY_MM_DD-HH_MM_SS (local time), made unique
    queue_depth: 1000               # messages the middleware keeps per topic between takes
    poll_period: 0.0005             # s, the receive thread sleeps this long when all queues are empty;
    idle_poll_period: 0.01          # s, doubling up to this while nothing arrives (queue_depth must
                                    # hold this long of the fastest topic: 1000 is 0.1 s at 10 kHz)
    # Nodes whose parameters are stored in the bag at the start (MCAP metadata records and
    # metadata.yaml custom_data); a node that does not answer within parameters_timeout of the
    # bag's start is noted as unavailable. Started together (ros2 launch, pfh-experiment), a
    # node comes up seconds after the recorder's bag (actuator_node: 2-4 s on a loaded machine),
    # and the wait holds nothing else up.
    parameters_from: ["/actuator_node", "/waveform_node"]
    parameters_timeout: 30.0        # s
    diagnostics_period: 1.0         # s, between /diagnostics reports
    storage:
      compression: zstd             # chunk compression: zstd, lz4 or none
      chunk_size: 786432            # bytes (768 KiB, rosbag2's default)
      flush_period: 1.0             # s, at most this much is lost on SIGKILL or power cut
      fsync: true                   # sync to the disk at each flush, not only to the OS
      max_bag_size: 0               # bytes per file before a new file starts; 0: no split
      max_bag_duration: 0.0         # s per file before a new file starts; 0: no split
