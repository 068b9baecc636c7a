"""Logged experiments as rosbag2 bags in MCAP, without ROS: the pure bag core.

- :mod:`~pfh_ros.bag.msgdef`: schema text (as rosbag2 builds it) and type hashes of ROS types.
- :mod:`~pfh_ros.bag.writer`: :class:`BagWriter`, raw CDR bytes in, a rosbag2 bag folder out.
- :mod:`~pfh_ros.bag.reader`: :class:`BagReader` for a bag folder or a bare ``.mcap`` file.
- :mod:`~pfh_ros.bag.repair`: :func:`repair`, completing a bag left by a killed writer.
- :mod:`~pfh_ros.bag.info`: :func:`format_bag_info`, the summary ``pfh-bag info`` prints.
- :mod:`~pfh_ros.cli.bag`: the ``pfh-bag`` command.

Nothing here imports rclpy.
"""

from pfh_ros.bag.errors import BagError
from pfh_ros.bag.metadata import qos_profiles_yaml
from pfh_ros.bag.msgdef import message_definition, type_hash
from pfh_ros.bag.reader import BagMessage, BagReader
from pfh_ros.bag.repair import repair
from pfh_ros.bag.writer import BagWriter, WriterOptions

__all__ = [
    "BagError",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "WriterOptions",
    "message_definition",
    "qos_profiles_yaml",
    "repair",
    "type_hash",
]
