# replay_node (and `pfh-bag play`): republishes a bag's messages, the same bytes on the same
# topics and types, with the recorded timing (log_time). Remap topics with ROS's own
# `--ros-args -r /from:=/to` (`pfh-bag play --remap /from:=/to`).
/**:
  ros__parameters:
    bag: ""                     # the bag folder or .mcap file to play (required)
    rate: 1.0                   # playback speed: 2.0 plays twice as fast
    loop: false                 # start again at the end
    start_offset: 0.0           # s after the bag's first message where playback starts
    topics_regex: ""            # play only the topics this fully matches (empty: all)
    clock_frequency: 0.0        # Hz at which /clock is published in bag time (0: no /clock)
    queue_depth: 100            # history depth of the publishers
    wait_for_subscribers: 0     # before playing, wait until every topic has this many subscribers
    start_paused: false         # wait for ~/resume before playing
