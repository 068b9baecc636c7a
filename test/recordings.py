"""Synthetic recordings written as real bags: what recorder_node (or ``ros2 bag record``)
writes, the CDR bytes made by rosbags' independent serializer."""

import numpy as np

from pfh_ros.bag import BagWriter, WriterOptions

RATE = 1000.0
T0 = 1_700_000_000_000_000_000


def write_recording(
    path,
    typestore,
    voltage,
    positions,
    voltage_topic="/applied_voltage",
    joint_names=("psa", "apa", "pha"),
    displacements_topic="/stage_displacements",
    rate=RATE,
    stamps=None,
):
    """A bag as recorder_node writes one: JointState and Float64 per step, the sender's time as
    publish_time and a little later as log_time. ``joint_names`` None: the displacement is a
    Float64 (``positions`` one column). ``stamps``: each JointState's header
    stamp (s), else ``i / rate`` as its publish time."""
    JointState = typestore.types["sensor_msgs/msg/JointState"]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    Float64 = typestore.types["std_msgs/msg/Float64"]
    positions = np.asarray(positions, dtype=float).reshape(len(voltage), -1)
    joint_type = "sensor_msgs/msg/JointState" if joint_names else "std_msgs/msg/Float64"
    with BagWriter(
        path, WriterOptions(compression="zstd", chunk_size=65536, flush_period=1.0, fsync=False)
    ) as writer:
        writer.add_topic(displacements_topic, joint_type)
        writer.add_topic(voltage_topic, "std_msgs/msg/Float64")
        for i, (v, x) in enumerate(zip(voltage, positions, strict=True)):
            stamp = T0 + int(i * 1e9 / rate)
            header = stamp if stamps is None else T0 + int(round(stamps[i] * 1e9))
            volts = typestore.serialize_cdr(Float64(data=float(v)), "std_msgs/msg/Float64")
            writer.write(voltage_topic, bytes(volts), stamp + 40_000, stamp)
            if joint_names:
                message = JointState(
                    header=Header(
                        stamp=Time(sec=header // 10**9, nanosec=header % 10**9), frame_id=""
                    ),
                    name=list(joint_names),
                    position=np.asarray(x, dtype=float),
                    velocity=np.zeros(0),
                    effort=np.zeros(0),
                )
            else:
                message = Float64(data=float(x[0]))
            writer.write(
                displacements_topic,
                bytes(typestore.serialize_cdr(message, joint_type)),
                stamp + 60_000,
                stamp + 10_000,
            )
