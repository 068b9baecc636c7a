"""urdf/pfh_actuator.urdf read by a second library (yourdfpy): joints as published, limits
the model's stroke, velocity and force (scipy's simulation of the paper's equation), visuals
the model's dimensions, the ros2_control block with a threshold topic_based_ros2_control lets
moves through; the Foxglove layout's frames; and the shipped file equal to the generated one."""

import json
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import yourdfpy
from scipy import signal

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


LAYOUT = URDF.parent.parent / "config" / "foxglove" / "pfh_layout.json"
V_MIN, V_MAX = 0.0, 150.0  # config/actuator.yaml


def _robot():
    return yourdfpy.URDF.load(str(URDF), load_meshes=False, build_scene_graph=False).robot


def _stage_velocity(stage_gain):
    """The stage velocity's response to voltage: the paper's equation of motion
    m x'' + c x' + k x = k d33 V (model.md), through the stage's gain, as a scipy system."""
    p = PARAMS
    k = p.psa_stiffness + (p.flexure_stiffness if p.flexure_loading else 0.0)
    num = [p.psa_stiffness * p.d33 * stage_gain, 0.0]
    return signal.lti(num, [p.psa_mass, p.psa_damping, k])


def test_velocity_limits_are_the_fastest_the_model_moves_and_never_zero():
    """ros2_control reads the URDF's velocity as a limit, 0 as a limit of 0
    (joint_limits/joint_limits_urdf.hpp, getJointLimits: has_velocity_limits = true,
    max_velocity = limits->velocity). The limit is what a bang-bang drive between v_min and
    v_max reaches: the time-reversed sign of the velocity's impulse response (scipy), a bound
    no other drive in that range passes (seeded random bang-bang and square waves)."""
    rng = np.random.default_rng(20)
    for joint, gain in zip(_robot().joints, PARAMS.stage_gains, strict=True):
        limit = joint.limit.velocity
        assert limit > 0
        system = _stage_velocity(gain)
        t = np.arange(0, 1e-3, 4e-8)  # 20 decay times of the stack's mode (51 us)
        _, h = signal.impulse(system, T=t)
        worst = np.where(h[::-1] > 0, V_MAX, V_MIN)
        _, v, _ = signal.lsim(system, worst - V_MIN, t)
        assert np.max(np.abs(v)) == pytest.approx(limit, rel=0.01)
        for _ in range(3):
            drive = np.repeat(rng.choice([V_MIN, V_MAX], size=t.size // 200), 200)[: t.size]
            _, v, _ = signal.lsim(system, drive - drive[0], t)
            assert np.max(np.abs(v)) <= limit * 1.001
        step = np.max(np.abs(signal.lsim(system, np.full(t.size, V_MAX - V_MIN), t)[1]))
        assert step < limit


def test_effort_limits_are_the_blocked_force():
    """k_p d33 V at v_max through each gain: the paper's 1 kN on the stack at 150 V."""
    joints = _robot().joints
    assert joints[0].limit.effort == pytest.approx(1000.5, rel=1e-5)
    for joint, gain in zip(joints, PARAMS.stage_gains, strict=True):
        assert joint.limit.effort == pytest.approx(
            PARAMS.psa_stiffness * PARAMS.d33 * V_MAX / gain, rel=1e-5
        )


def test_trigger_threshold_lets_through_a_move_of_nanometres():
    """TopicBasedSystem::write (src/topic_based_system.cpp 270-277) publishes only when the
    sum over the joints of |state - command| of the position interfaces exceeds
    trigger_joint_command_threshold (default 1e-5, lines 143-146 read the URDF's). From rest,
    a 10 nm move of the servoed stage goes out with the URDF's threshold; the default would
    have held back a 5 um one."""
    root = ElementTree.parse(URDF).getroot()
    params = {p.get("name"): p.text for p in root.iter("param")}
    threshold = float(params["trigger_joint_command_threshold"])

    def published(state, command, limit):
        return sum(abs(s - c) for s, c in zip(state, command, strict=True)) > limit

    rest = [0.0, 0.0, 0.0]
    assert published(rest, [0.0, 0.0, 10e-9], threshold)
    assert not published(rest, [0.0, 0.0, 1e-12], threshold)
    assert not published(rest, [0.0, 0.0, 5e-6], 1e-5)


def test_visuals_are_the_models_dimensions():
    robot = _robot()
    links = {link.name: link for link in robot.links}
    (stack, chamber) = links["base"].visuals
    section = stack.geometry.box.size
    assert section[0] == section[1] == 5e-3
    assert section[2] * section[0] * section[1] * 7800.0 == pytest.approx(PARAMS.psa_mass)
    assert chamber.geometry.cylinder.radius == PARAMS.chamber_diameter / 2 == 20.5e-3
    assert chamber.geometry.cylinder.length == PARAMS.chamber_depth == 4e-3
    (input_piston,) = links["apa_link"].visuals
    assert input_piston.geometry.cylinder.radius == PARAMS.input_piston_diameter / 2 == 20e-3
    (output_piston,) = links["pha_link"].visuals
    assert output_piston.geometry.cylinder.radius == PARAMS.output_piston_diameter / 2
    # The stack sits under the chamber, the input piston in it, the output piston comes out.
    joints = {j.name: j for j in robot.joints}
    assert joints["psa"].origin[2, 3] == pytest.approx(section[2])
    assert chamber.origin[2, 3] == pytest.approx(section[2] + PARAMS.chamber_depth / 2)
    top = output_piston.origin[2, 3] + output_piston.geometry.cylinder.length / 2
    assert top == pytest.approx(joints["pha"].limit.upper + PARAMS.chamber_depth / 2)


def _layout_frames(value, found):
    """Every frame name the layout refers to: followTf, frameId values, transforms' keys."""
    if isinstance(value, dict):
        for key, item in value.items():
            if key in ("followTf", "frameId", "frame_id") and isinstance(item, str):
                found.add(item)
            if key == "transforms" and isinstance(item, dict):
                found.update(k.removeprefix("frame:") for k in item)
            _layout_frames(item, found)
    elif isinstance(value, list):
        for item in value:
            _layout_frames(item, found)
    return found


def test_every_frame_the_foxglove_layout_names_is_a_link_of_the_urdf():
    frames = _layout_frames(json.loads(LAYOUT.read_text()), set())
    assert "base" in frames
    assert frames <= {link.name for link in _robot().links}
