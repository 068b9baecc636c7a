"""The paper's experiment on a full ROS 2 install: the three nodes with their installed configs.

    ros2 launch pfh_ros experiment.launch.py [output_folder:=DIR] [autostart:=true]
        [joint_states_topic:=/joint_states] [fast:=true [real_time_factor:=N]]
        [managed:=false]

recorder_node records into ``output_folder``. waveform_node starts by itself unless
``autostart:=false`` (then ``ros2 service call /waveform_node/start std_srvs/srv/Trigger``),
and its first value waits until the recorder (voltage_cmd and generator_output) and
actuator_node (voltage_cmd) are matched (``start_subscribers: 3``), the recorder takes
``stage_displacements`` and waveform_node has heard a sample on it, actuator_node active and
publishing (``start_topics``); the run begins ``start_delay`` (0.5 s) later. So the bag holds
the experiment from its first sample and the stage before it; the recorder
waits up to its ``parameters_timeout`` for the parameters of the nodes that start after it.
``joint_states_topic:=/joint_states`` remaps ``stage_displacements`` in actuator_node, the
recorder and waveform_node, for a robot_state_publisher that reads ``/joint_states``.
``managed:=true`` starts actuator_node as a launch_ros LifecycleNode left unconfigured
(its ``autostart`` false): ``ros2 lifecycle set /actuator_node configure``, then ``activate``
(it refuses commands until then; with ``autostart:=false`` too, start the waveform after).
Afterwards: ``pfh-analyze DIR/<bag> --plot fig2.png``. Without a ROS install,
``pfh-experiment`` does the same and analyses the bag.

``fast:=true`` runs it on simulated time (docs/simtime.md): actuator_node is the clock, at
``real_time_factor`` (default 0: as fast as the machine allows), in lockstep with
waveform_node, and the recorder logs simulated times; the clock starts once the recorder and
waveform_node are matched (``clock.start_subscribers``) and runs until Ctrl-C
(``pfh-experiment --fast`` stops it at the experiment's end).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from launch import LaunchDescription

#: What waveform_node's first value waits for: the recorder on both of its topics and
#: actuator_node on voltage_cmd; the recorder on the stage's displacements, and a first sample
#: of them heard (actuator_node is active: it takes the first value, and publishes the stage).
START_SUBSCRIBERS = 3
START_TOPICS = ["stage_displacements"]
#: The graph shows a subscription before the middleware has matched it to its writer (a few ms,
#: up to ~0.1 s on a loaded machine), which no node can see: the run begins this long after the
#: first value, the drive held at the waveform's first value meanwhile. (The writer exists and
#: publishes by then: waveform_node has heard it.)
START_DELAY = 0.5
#: With fast:=true, what actuator_node's clock waits for: the recorder on stage_displacements
#: and applied_voltage and on /clock twice (its own reader and rclpy's), waveform_node on /clock
#: and on stage_displacements (start_topics, until the first sample).
CLOCK_START_SUBSCRIBERS = 6


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory("pfh_ros"), "config")
    output_folder = LaunchConfiguration("output_folder")
    autostart = LaunchConfiguration("autostart")
    joint_states = [("stage_displacements", LaunchConfiguration("joint_states_topic"))]
    fast = LaunchConfiguration("fast")
    managed = LaunchConfiguration("managed")
    actuator = {
        "package": "pfh_ros",
        "executable": "actuator_node",
        "name": "actuator_node",
        "output": "screen",
        "remappings": joint_states,
    }
    actuator_parameters = [
        os.path.join(config, "actuator.yaml"),
        {
            "clock.publish": fast,
            "clock.real_time_factor": LaunchConfiguration("real_time_factor"),
            "clock.start_subscribers": CLOCK_START_SUBSCRIBERS,
            "lockstep.enabled": fast,
            "lockstep.topics": ["voltage_cmd"],
            # the clock never runs far ahead of the recorder (only with fast:=true is it one)
            "clock.followers": ["/recorder_node/recorded_until"],
        },
    ]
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
                description="start the waveform by itself (false: wait for ~/start)",
            ),
            DeclareLaunchArgument(
                "managed",
                default_value="false",
                description="actuator_node as a lifecycle node, unconfigured until "
                "ros2 lifecycle set (false: it configures and activates itself)",
            ),
            DeclareLaunchArgument(
                "joint_states_topic",
                default_value="stage_displacements",
                description="the topic of the stage displacements (/joint_states for a "
                "robot_state_publisher)",
            ),
            DeclareLaunchArgument(
                "fast",
                default_value="false",
                description="simulated time: actuator_node the clock, in lockstep with "
                "waveform_node, at real_time_factor",
            ),
            DeclareLaunchArgument(
                "real_time_factor",
                default_value="0.0",
                description="with fast:=true, simulated seconds per wall second (0: as fast "
                "as the machine allows)",
            ),
            Node(
                package="pfh_ros",
                executable="recorder_node",
                name="recorder_node",
                output="screen",
                parameters=[
                    os.path.join(config, "recorder.yaml"),
                    {"output_folder": output_folder, "use_sim_time": fast},
                ],
                remappings=joint_states,
            ),
            Node(**actuator, parameters=actuator_parameters, condition=UnlessCondition(managed)),
            LifecycleNode(
                **actuator,
                namespace="",
                parameters=[*actuator_parameters, {"autostart": False}],
                condition=IfCondition(managed),
            ),
            Node(
                package="pfh_ros",
                executable="waveform_node",
                name="waveform_node",
                output="screen",
                parameters=[
                    os.path.join(config, "waveform.yaml"),
                    {
                        "autostart": autostart,
                        "use_sim_time": fast,
                        "start_subscribers": START_SUBSCRIBERS,
                        "start_topics": START_TOPICS,
                        "start_delay": START_DELAY,
                    },
                ],
                remappings=joint_states,  # start_topics names stage_displacements
            ),
        ]
    )
