"""pfh_ros: the hybrid piezo-flexural-hydraulic actuator of Kelkar et al. (2023) as a ROS 2 device.

The pure core (no rclpy): :mod:`pfh_ros.params`, :mod:`pfh_ros.model`, :mod:`pfh_ros.waveforms`,
:mod:`pfh_ros.analysis`, :mod:`pfh_ros.config`. The nodes in :mod:`pfh_ros.nodes` adapt it to ROS.
"""
