"""The test session's set-up and shared fixtures.

The ROS domain is isolated once, before any test module is imported (``pytest_configure``):
a ``ROS_DOMAIN_ID`` that no other test run on this machine holds, and localhost-only discovery
(test/rosutil.py). Fixtures: a colcon build of the package (built once per session); CDR bytes
made by an independent serializer (rosbags' typestore); a rosbag2 QoS profile; and writing a
test bag. Plain helpers (paths, the installed environment, rosbag2's schema text) are in
test/support.py.
"""

import shutil
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest
import rosutil
from rosbags.typesys import Stores, get_typestore
from support import REPO, writer_options

from pfh_ros.bag import BagWriter


def pytest_configure(config: pytest.Config) -> None:
    """Claim this run's ROS domain before the test modules (and rclpy) are imported."""
    rosutil.isolate_ros_domain()


@pytest.fixture(scope="session")
def source_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of this checkout without its venv, git data and build products, for the tests
    that build or install the package: setuptools writes ``pfh_ros.egg-info`` into the tree it
    builds, and a stale one in the checkout would hide entry points added later."""
    copy = tmp_path_factory.mktemp("source") / "pfh_ros"
    ignored = (".venv", ".git", "out", "build", "install", "log", "*.egg-info", "__pycache__")
    shutil.copytree(REPO, copy, ignore=shutil.ignore_patterns(*ignored, ".pytest_cache"))
    return copy


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory, source_tree):
    """``colcon build`` of a copy of this checkout into a temporary folder; returns the
    install base.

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
            str(source_tree),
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


@pytest.fixture(scope="session")
def typestore():
    """The Jazzy typestore of rosbags: an independent CDR serializer and deserializer."""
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


@pytest.fixture
def write_bag():
    """``write_bag(path, messages, qos="", metadata=None, **options)``: a bag at ``path``
    written with :func:`support.writer_options` (``options`` override them). ``messages`` are
    (topic, type name, CDR bytes, log_time, publish_time) in write order; each topic is added
    before the first message, with the offered QoS profile text ``qos``, then the ``metadata``
    records ({name: {key: value}}). Returns {topic: [CDR bytes in write order]}."""

    def write(
        path: Path,
        messages: Iterable[tuple[str, str, bytes, int, int]],
        qos: str = "",
        metadata: dict | None = None,
        **options,
    ) -> dict[str, list[bytes]]:
        messages = list(messages)
        sent: dict[str, list[bytes]] = {}
        with BagWriter(path, writer_options(**options)) as writer:
            for topic, type_name, *_ in messages:
                if topic not in sent:
                    writer.add_topic(topic, type_name, qos)
                    sent[topic] = []
            for name, record in (metadata or {}).items():
                writer.add_metadata(name, record)
            for topic, _, data, log_time, publish_time in messages:
                writer.write(topic, data, log_time, publish_time)
                sent[topic].append(data)
        return sent

    return write
