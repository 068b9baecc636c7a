"""pfh_ros: the hybrid piezo-flexural-hydraulic actuator of Kelkar et al. (2023) as a ROS 2 device.

The pure core (no rclpy): :mod:`pfh_ros.config` (the parameter schema), :mod:`pfh_ros.model`
(the physics), :mod:`pfh_ros.waveform` (the generator), :mod:`pfh_ros.device` (the device
around the model), :mod:`pfh_ros.bag` (the bag format) and :mod:`pfh_ros.analysis`. The nodes
in :mod:`pfh_ros.nodes` adapt it to ROS; the tools in :mod:`pfh_ros.cli` drive it offline.
"""
