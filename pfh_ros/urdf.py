"""The actuator as a URDF robot description, generated from the model so that the joint limits
are the model's (pure, no rclpy). ``urdf/pfh_actuator.urdf`` is this module's output for the
defaults of ``config/actuator.yaml`` (a test keeps the two equal); regenerate it with
``python -m pfh_ros.urdf > urdf/pfh_actuator.urdf``.

Three prismatic joints named as actuator_node publishes them (joint_prefix + psa, apa, pha),
each with the stage's stroke between v_min and v_max through the static gain as its position
limits, the fastest the model can move it as its velocity limit and its blocked force as its
effort limit (ros2_control's ``joint_limits_urdf.hpp`` takes both as limits, 0 as a limit of
0), visuals from the model's dimensions, and a ``<ros2_control>`` block for
topic_based_ros2_control/TopicBasedSystem: the servoed joint takes position commands on
``joint_commands``, every joint gives position and velocity states from
``stage_displacements``, and ``trigger_joint_command_threshold`` is
:data:`TRIGGER_FRACTION` of the smallest stroke (its default, 10 um, would hold back every
move of the stack and most of the flexure's).
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.names import STAGES
from pfh_ros.model.params import ActuatorParams
from pfh_ros.servo import ServoSettings, reachable_stroke

NAME = "pfh_actuator"
#: The part of the smallest stroke that makes topic_based_ros2_control publish a command
#: (``trigger_joint_command_threshold``, compared with the sum over the joints of
#: |state - command| in metres; its default 1e-5 is 10 um, half the stack's stroke).
TRIGGER_FRACTION = 1e-4
#: The stack's visual: PZT's density (kg/m^3, 7500-7800 for PZT-5A/5H) and a square section of
#: 5 mm (the commercial stack whose 50 N/um and 1.5 uF the paper's k_p and C match); its
#: length is then the model's mass over both.
PZT_DENSITY = 7800.0
STACK_SECTION = 5e-3
MATERIALS = {
    "stack": "0.85 0.65 0.2 1",
    "chamber": "0.6 0.7 0.8 0.35",
    "piston": "0.75 0.75 0.78 1",
}


def peak_velocity(params: ActuatorParams, stage: str, v_min: float, v_max: float) -> float:
    """The fastest the model moves ``stage`` (m/s) under any drive between v_min and v_max:
    (v_max - v_min) / 2 times the integral of |h_v|, h_v the stage velocity's impulse
    response (the bound a bang-bang drive reaches; a full step gives less, a drive at the
    resonance more)."""
    model = ActuatorModel(params)
    eigen = np.linalg.eigvals(model.A)
    slowest, fastest = np.min(np.abs(eigen.real)), np.max(np.abs(eigen))
    t = np.linspace(0.0, 40.0 / slowest, int(min(2e6, 400 * fastest / slowest)) + 1)
    values, vectors = np.linalg.eig(model.A)
    weights = np.linalg.solve(vectors, model.B[:, 0])
    row = model.C[1] @ vectors  # the stack's velocity
    h = np.real((row * weights) @ np.exp(np.outer(values, t)))
    area = float(np.sum(np.abs(h[1:]) + np.abs(h[:-1])) * (t[1] - t[0]) / 2)
    gain = params.stage_gains[STAGES.index(stage)]
    return (v_max - v_min) / 2 * area * gain


def blocked_force(params: ActuatorParams, stage: str, v_min: float, v_max: float) -> float:
    """The stage's largest force (N), the effort actuator_node publishes: k_p * d33 times the
    largest |voltage|, through the stage's gain."""
    gain = params.stage_gains[STAGES.index(stage)]
    return params.transformer_ratio * max(abs(v_min), abs(v_max)) / gain


def _cylinder(radius: float, length: float, z: float, material: str) -> list[str]:
    """A ``<visual>`` cylinder along z, centred at height ``z`` in its link."""
    return [
        "    <visual>",
        f'      <origin xyz="0 0 {z!r}"/>',
        f'      <geometry><cylinder radius="{radius!r}" length="{length!r}"/></geometry>',
        f'      <material name="{material}"/>',
        "    </visual>",
    ]


def generate(
    params: ActuatorParams,
    v_min: float,
    v_max: float,
    joint_prefix: str,
    servo: ServoSettings,
    commands_topic: str = "/joint_commands",
    states_topic: str = "/stage_displacements",
) -> str:
    """The URDF text, its ros2_control block on ``commands_topic`` and ``states_topic`` (the
    names actuator_node subscribes and publishes, remappings and namespace applied).

    The links carry visuals from the model's dimensions along z: on ``base`` the stack
    (:data:`STACK_SECTION` square, length from its mass and :data:`PZT_DENSITY`) and over it
    the chamber (D_c across, h_c deep, translucent); the input piston (d_1, half the chamber
    deep) moves with the APA stage, the output piston (d_2, from the input piston through the
    chamber's top and out by the stage's stroke) with the PHA stage.
    """
    strokes = {s: reachable_stroke(params, s, v_min, v_max) for s in STAGES}
    stack = params.psa_mass / (PZT_DENSITY * STACK_SECTION**2)
    depth = params.chamber_depth
    pha_high = strokes["pha"][1]
    origins = {"psa": stack, "apa": 0.0, "pha": depth / 2}
    visuals = {
        "psa": [],
        "apa": _cylinder(params.input_piston_diameter / 2, depth / 2, depth / 4, "piston"),
        "pha": _cylinder(
            params.output_piston_diameter / 2,
            pha_high + depth / 2,
            (pha_high + depth / 2) / 2,
            "piston",
        ),
    }
    threshold = TRIGGER_FRACTION * min(high - low for low, high in strokes.values())
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by pfh_ros.urdf from the actuator model: do not edit by hand. -->",
        f"<robot name={quoteattr(NAME)}>",
    ]
    lines += [
        f'  <material name="{n}"><color rgba="{c}"/></material>' for n, c in MATERIALS.items()
    ]
    lines += [
        '  <link name="base">',
        "    <visual>",
        f'      <origin xyz="0 0 {stack / 2!r}"/>',
        f'      <geometry><box size="{STACK_SECTION!r} {STACK_SECTION!r} {stack!r}"/></geometry>',
        '      <material name="stack"/>',
        "    </visual>",
        *_cylinder(params.chamber_diameter / 2, depth, stack + depth / 2, "chamber"),
        "  </link>",
    ]
    parent = "base"
    for stage in STAGES:
        low, high = strokes[stage]
        joint = joint_prefix + stage
        velocity = peak_velocity(params, stage, v_min, v_max)
        effort = blocked_force(params, stage, v_min, v_max)
        link = [f"  <link name={quoteattr(joint + '_link')}/>"]
        if visuals[stage]:
            link = [f"  <link name={quoteattr(joint + '_link')}>", *visuals[stage], "  </link>"]
        lines += [
            *link,
            f'  <joint name={quoteattr(joint)} type="prismatic">',
            f"    <parent link={quoteattr(parent)}/>",
            f"    <child link={quoteattr(joint + '_link')}/>",
            f'    <origin xyz="0 0 {origins[stage]!r}"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{low!r}" upper="{high!r}" effort="{effort:.6g}" '
            f'velocity="{velocity:.6g}"/>',
            "  </joint>",
        ]
        parent = joint + "_link"
    lines += [
        f'  <ros2_control name={quoteattr(NAME)} type="system">',
        "    <hardware>",
        "      <plugin>topic_based_ros2_control/TopicBasedSystem</plugin>",
        f'      <param name="joint_commands_topic">{commands_topic}</param>',
        f'      <param name="joint_states_topic">{states_topic}</param>',
        f'      <param name="trigger_joint_command_threshold">{threshold:.6g}</param>',
        "    </hardware>",
    ]
    for stage in STAGES:
        joint = joint_prefix + stage
        lines.append(f"    <joint name={quoteattr(joint)}>")
        if stage == servo.stage:
            lines.append('      <command_interface name="position"/>')
        lines += [
            '      <state_interface name="position"/>',
            '      <state_interface name="velocity"/>',
            "    </joint>",
        ]
    lines += ["  </ros2_control>", "</robot>", ""]
    return "\n".join(lines)


def default_urdf() -> str:
    """The URDF of the defaults in ``config/actuator.yaml``."""
    from pfh_ros.device_settings import load_actuator_file
    from pfh_ros.servo import load_servo_settings

    params, device = load_actuator_file()
    return generate(params, device.v_min, device.v_max, device.joint_prefix, load_servo_settings())


if __name__ == "__main__":
    print(default_urdf(), end="")
