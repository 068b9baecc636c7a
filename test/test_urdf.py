"""urdf/pfh_actuator.urdf read by a second library (yourdfpy): joints as published, limits
the model's stroke, the ros2_control block; and the shipped file equal to the generated one."""

from pathlib import Path

import pytest
import yourdfpy

from pfh_ros.model.params import load_params
from pfh_ros.urdf import default_urdf

URDF = Path(__file__).resolve().parent.parent / "urdf" / "pfh_actuator.urdf"
PARAMS = load_params()


def test_the_shipped_urdf_is_the_generated_one():
    assert URDF.read_text() == default_urdf()


def test_joints_and_limits_are_the_models():
    robot = yourdfpy.URDF.load(str(URDF), load_meshes=False, build_scene_graph=False)
    joints = robot.robot.joints
    assert [j.name for j in joints] == ["psa", "apa", "pha"]
    free_stroke = PARAMS.d33 * 150.0  # the paper's 20.01 um at 0 ... 150 V
    for joint, gain in zip(joints, PARAMS.stage_gains, strict=True):
        assert joint.type == "prismatic"
        assert joint.limit.lower == 0.0
        assert joint.limit.upper == pytest.approx(free_stroke * gain, rel=1e-12)
    assert joints[2].limit.upper == pytest.approx(10.104e-3, rel=1e-3)  # model.md's 10.104 mm


def test_the_ros2_control_block_points_at_the_nodes_topics():
    text = URDF.read_text()
    assert "<plugin>topic_based_ros2_control/TopicBasedSystem</plugin>" in text
    assert '<param name="joint_commands_topic">/joint_commands</param>' in text
    assert '<param name="joint_states_topic">/stage_displacements</param>' in text
    assert text.count('<command_interface name="position"/>') == 1
