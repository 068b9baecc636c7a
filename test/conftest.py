"""Shared fixtures: a colcon build of the package (built once per test session); CDR bytes
made by an independent serializer (rosbags' typestore); and the schema text rosbag2 writes,
assembled by hand from the installed ``.msg`` files."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory):
    """``colcon build`` of this checkout into a temporary folder; returns the install base.

    Its ``pfh_ros/lib/pfh_ros/<executable>`` files are what ``ros2 run pfh_ros <executable>``
    starts. Skips when colcon is not installed (the test requirements install it).
    """
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which(
        "colcon"
    )
    if colcon is None:
        pytest.skip("colcon is not installed")
    base = tmp_path_factory.mktemp("colcon")
    result = subprocess.run(
        [
            colcon,
            "--log-base",
            str(base / "log"),
            "build",
            "--base-paths",
            str(REPO),
            "--build-base",
            str(base / "build"),
            "--install-base",
            str(base / "install"),
        ],
        cwd=base,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return base / "install"


def installed_env(install_base: Path) -> dict:
    """The environment ``source install/setup.bash`` would give for running pfh_ros from it."""
    site = next((install_base / "pfh_ros" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(install_base / "pfh_ros"), env.get("AMENT_PREFIX_PATH", "")]
    ).rstrip(os.pathsep)
    return env


VENV_BIN = Path(sys.executable).parent
SHARE = Path(sys.prefix, "share")
DELIMITER = "=" * 80 + "\n"

# What rosbag2 writes for these types, written out by hand from rosbag2_cpp's
# LocalMessageDefinitionSource (get_full_text): the top-level file, then each dependency once,
# depth first, the dependencies of one file in sorted order, each after "\n", 80 '=' and
# "MSG: <name as written in the .msg>". Each entry: (name in the delimiter, .msg file).
ROSBAG2_ORDER = {
    "std_msgs/msg/Float64": [(None, "std_msgs/msg/Float64.msg")],
    "sensor_msgs/msg/JointState": [
        (None, "sensor_msgs/msg/JointState.msg"),
        ("std_msgs/Header", "std_msgs/msg/Header.msg"),
        ("builtin_interfaces/Time", "builtin_interfaces/msg/Time.msg"),
    ],
    "diagnostic_msgs/msg/DiagnosticArray": [
        (None, "diagnostic_msgs/msg/DiagnosticArray.msg"),
        # "DiagnosticStatus[] status" is unqualified: it takes the package of DiagnosticArray.
        # "diagnostic_msgs/..." sorts before "std_msgs/...", and KeyValue (a dependency of
        # DiagnosticStatus) comes right after DiagnosticStatus, before Header.
        ("diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/msg/DiagnosticStatus.msg"),
        ("diagnostic_msgs/KeyValue", "diagnostic_msgs/msg/KeyValue.msg"),
        ("std_msgs/Header", "std_msgs/msg/Header.msg"),
        ("builtin_interfaces/Time", "builtin_interfaces/msg/Time.msg"),
    ],
}


def rosbag2_reference(type_name):
    """The schema text of ``type_name`` assembled from :data:`ROSBAG2_ORDER`."""
    text = ""
    for name, file in ROSBAG2_ORDER[type_name]:
        body = (SHARE / file).read_bytes().decode()
        text += body if name is None else "\n" + DELIMITER + f"MSG: {name}\n" + body
    return text


@pytest.fixture(scope="session")
def typestore():
    """rosbags' Jazzy typestore: an independent CDR serializer and deserializer."""
    return get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope="session")
def make_cdr(typestore):
    """``make_cdr(kind, i)``: the CDR bytes of message number ``i`` of a kind (``joint``,
    ``float``, ``diag``), and the type name."""
    types = typestore.types
    Header = types["std_msgs/msg/Header"]
    Time = types["builtin_interfaces/msg/Time"]

    def make(kind, i):
        header = Header(stamp=Time(sec=i // 1000, nanosec=(i % 1000) * 1_000_000), frame_id="")
        if kind == "joint":
            msg = types["sensor_msgs/msg/JointState"](
                header=header,
                name=["psa", "apa", "pha"],
                position=np.array([1e-6 * i, 6.39e-6 * i, 5e-4 * i]),
                velocity=np.array([], dtype=float),
                effort=np.array([], dtype=float),
            )
        elif kind == "float":
            msg = types["std_msgs/msg/Float64"](data=0.5 * i)
        else:
            status = types["diagnostic_msgs/msg/DiagnosticStatus"](
                level=b"\x00"[0],
                name="recorder",
                message=f"ok {i}",
                hardware_id="",
                values=[types["diagnostic_msgs/msg/KeyValue"](key="n", value=str(i))],
            )
            msg = types["diagnostic_msgs/msg/DiagnosticArray"](header=header, status=[status])
        return bytes(typestore.serialize_cdr(msg, msg.__msgtype__)), msg.__msgtype__

    return make


@pytest.fixture
def qos_yaml():
    """A reliable, volatile, keep-last-10 profile as rosbag2 v9 text."""
    from pfh_ros.bag import qos_profiles_yaml

    zero = {"sec": 0, "nsec": 0}
    return qos_profiles_yaml(
        [
            {
                "history": "keep_last",
                "depth": 10,
                "reliability": "reliable",
                "durability": "volatile",
                "deadline": zero,
                "lifespan": zero,
                "liveliness": "automatic",
                "liveliness_lease_duration": zero,
                "avoid_ros_namespace_conventions": False,
            }
        ]
    )
