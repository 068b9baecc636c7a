"""The ROS 2 nodes: thin adapters of the pure core to topics, services and parameters.

In a process started to run a node (see :func:`~pfh_ros.nodes.stopping.started_as_node`),
importing this package takes SIGINT, SIGTERM and SIGHUP over before the node's module imports
rclpy: a signal during those seconds of imports ends the process at once with status 0 instead
of a KeyboardInterrupt traceback or a death by the signal.
:func:`pfh_ros.nodes.common.run` takes over from there (:mod:`pfh_ros.nodes.stopping`).
"""

from pfh_ros.nodes import stopping

if stopping.started_as_node():
    stopping.catch(deferred=False)
