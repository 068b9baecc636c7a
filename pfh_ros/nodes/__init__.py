"""The ROS 2 nodes: thin adapters of the pure core to topics, services and parameters."""
