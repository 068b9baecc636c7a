"""The paper's experiment on a full ROS 2 install: the three nodes with their installed configs.

    ros2 launch pfh_ros experiment.launch.py [output_folder:=DIR] [autostart:=true]

recorder_node records into ``output_folder``; waveform_node starts at once unless
``autostart:=false`` (then ``ros2 service call /waveform_node/start std_srvs/srv/Trigger``
once the recorder is subscribed). Afterwards: ``pfh-analyze DIR/<bag> --plot fig2.png``.
Without a ROS install, ``pfh-experiment`` does the same and analyses the bag.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory("pfh_ros"), "config")
    output_folder = LaunchConfiguration("output_folder")
    autostart = LaunchConfiguration("autostart")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "output_folder",
                default_value="experiments",
                description="where recorder_node creates the bag",
            ),
            DeclareLaunchArgument(
                "autostart",
                default_value="true",
                description="start the waveform at once (false: wait for ~/start)",
            ),
            Node(
                package="pfh_ros",
                executable="recorder_node",
                name="recorder_node",
                output="screen",
                parameters=[
                    os.path.join(config, "recorder.yaml"),
                    {"output_folder": output_folder},
                ],
            ),
            Node(
                package="pfh_ros",
                executable="actuator_node",
                name="actuator_node",
                output="screen",
                parameters=[os.path.join(config, "actuator.yaml")],
            ),
            Node(
                package="pfh_ros",
                executable="waveform_node",
                name="waveform_node",
                output="screen",
                parameters=[os.path.join(config, "waveform.yaml"), {"autostart": autostart}],
            ),
        ]
    )
