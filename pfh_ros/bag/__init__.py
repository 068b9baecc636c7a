"""Logged experiments as rosbag2 bags in MCAP, without ROS: the pure bag core.

- :mod:`~pfh_ros.bag.msgdef`: schema text (as rosbag2 builds it) and type hashes of ROS types.
- :mod:`~pfh_ros.bag.writer`: :class:`BagWriter`, raw CDR bytes in, a rosbag2 bag folder out.
- :mod:`~pfh_ros.bag.reader`: :class:`BagReader` for a bag folder or a bare ``.mcap`` file.
- :mod:`~pfh_ros.bag.repair`: :func:`repair`, completing a bag left by a killed writer.
- :mod:`~pfh_ros.bag.cli`: the ``pfh-bag`` command.

Nothing here imports rclpy.
"""
from .errors import BagError
from .metadata import qos_profiles_yaml
from .msgdef import message_definition, type_hash
from .reader import BagMessage, BagReader
from .repair import repair
from .writer import BagWriter, WriterOptions

__all__ = ["BagError", "BagMessage", "BagReader", "BagWriter", "WriterOptions",
           "message_definition", "qos_profiles_yaml", "repair", "type_hash"]
