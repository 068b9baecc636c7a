"""The live view's pure core: link frames against scipy's rotations and the URDF's own
definition of a prismatic joint, the throttle against counted rates, loopback hosts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pfh_ros.config import config_path
from pfh_ros.liveview import (
    RateLimiter,
    UrdfError,
    frames,
    is_loopback,
    parse_joints,
    quaternion_from_rpy,
)
from pfh_ros.model.names import STAGES

URDF_TEMPLATE = """<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0.1 0.2 0.3" rpy="{rpy}"/><axis xyz="0 0 2"/></joint>
  <joint name="turn" type="revolute"><parent link="b"/><child link="c"/>
    <axis xyz="1 0 0"/></joint>
</robot>"""


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.3, -0.7, 1.9), (math.pi, 0.1, -2.5)])
def test_quaternion_is_urdfs_fixed_axis_rpy(rpy):
    expected = Rotation.from_euler("xyz", rpy).as_quat()  # x, y, z, w
    got = np.array(quaternion_from_rpy(*rpy))
    assert min(np.abs(got - expected).max(), np.abs(got + expected).max()) < 1e-12


def test_prismatic_moves_along_its_axis_in_the_origin_frame_and_scales():
    rpy = (0.3, -0.7, 1.9)
    joints = parse_joints(URDF_TEMPLATE.format(rpy=" ".join(map(str, rpy))))
    slide, turn = frames(joints, {"slide": 2e-5, "turn": 0.4}, {"slide": 500.0})
    axis = Rotation.from_euler("xyz", rpy).apply([0.0, 0.0, 1.0])  # normalised, then rotated
    np.testing.assert_allclose(
        slide.translation, np.array([0.1, 0.2, 0.3]) + 1e-2 * axis, atol=1e-15
    )
    assert (slide.parent, slide.child) == ("a", "b")
    expected = Rotation.from_rotvec([0.4, 0.0, 0.0]).as_quat()  # scale 1 when not given
    np.testing.assert_allclose(turn.rotation, expected, atol=1e-12)


def test_missing_positions_stay_at_the_origin():
    joints = parse_joints(URDF_TEMPLATE.format(rpy="0 0 0"))
    assert frames(joints, {}, {})[0].translation == (0.1, 0.2, 0.3)


def test_the_package_urdf_has_the_three_stages_on_prismatic_joints():
    """Whichever URDF is installed: its joints carry the names actuator_node publishes."""
    joints = {
        j.name: j for j in parse_joints(config_path("pfh_actuator.urdf", kind="urdf").read_text())
    }
    assert all(joints[s].kind == "prismatic" for s in STAGES)


def test_a_ros2_control_block_adds_no_joints():
    """ros2_control's <joint> elements name interfaces, not kinematics: only <robot>'s own
    joints are read."""
    text = URDF_TEMPLATE.format(rpy="0 0 0").replace(
        "</robot>",
        '<ros2_control name="s" type="system"><hardware><plugin>p</plugin></hardware>'
        '<joint name="slide"><command_interface name="position"/></joint>'
        '<joint name="ghost"><state_interface name="position"/></joint></ros2_control></robot>',
    )
    assert [j.name for j in parse_joints(text)] == ["slide", "turn"]


@pytest.mark.parametrize(
    "text, words",
    [
        ("<robot", "not XML"),
        ("<robt/>", "not <robot>"),
        ('<robot><link name="a"/><joint name="j" type="hinge"/></robot>', "type 'hinge'"),
        (
            '<robot><link name="a"/><joint name="j" type="fixed"><parent link="a"/>'
            '<child link="z"/></joint></robot>',
            "link 'z'",
        ),
        (
            '<robot><link name="a"/><link name="b"/><joint name="j" type="prismatic">'
            '<parent link="a"/><child link="b"/><axis xyz="0 0"/></joint></robot>',
            "three numbers",
        ),
    ],
)
def test_bad_urdf_is_named(text, words):
    with pytest.raises(UrdfError, match=words):
        parse_joints(text)


@pytest.mark.parametrize("limit, expected", [(0.0, 1000), (100.0, 100), (30.0, 30)])
def test_rate_limiter_passes_the_rate_it_is_given(limit, expected):
    limiter = RateLimiter(limit)
    stamps = range(0, 1_000_000_000, 1_000_000)  # one second at 1 kHz
    passed = sum(limiter.allow(t) for t in stamps)
    assert abs(passed - expected) <= 1


def test_loopback_hosts():
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.5.0.1", "::1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "192.168.1.2", "::", "example"))
