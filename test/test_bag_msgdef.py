"""Schema text and type hashes against references independent of pfh_ros.bag.msgdef."""

import pytest
from support import rosbag2_reference

from pfh_ros.bag import BagError, message_definition, msgdef, type_hash

DELIMITER = "=" * 80 + "\n"


@pytest.fixture
def fixture_prefix(tmp_path, monkeypatch):
    """An ament prefix holding rosbag2's own test package ``rosbag2_test_msgdefs`` (the files
    its test_local_message_definition_source.cpp reads), first in AMENT_PREFIX_PATH."""
    share = tmp_path / "share"
    (share / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (share / "ament_index" / "resource_index" / "packages" / "rosbag2_test_msgdefs").touch()
    msg = share / "rosbag2_test_msgdefs" / "msg"
    msg.mkdir(parents=True)
    (msg / "BasicMsg.msg").write_text("float32 c\n")
    (msg / "ComplexMsg.msg").write_text("rosbag2_test_msgdefs/BasicMsg b\n")
    (msg / "BasicIdl.idl").write_text(
        "module rosbag2_test_msgdefs {\n  module msg {\n    struct BasicIdl {\n"
        "        float x;\n    };\n  };\n};\n"
    )
    (msg / "ComplexIdl.idl").write_text(
        '#include "rosbag2_test_msgdefs/msg/BasicIdl.idl"\n\nmodule rosbag2_test_msgdefs {\n'
        "  module msg {\n    struct ComplexIdl {\n      rosbag2_test_msgdefs::msg::BasicIdl a;\n"
        "    };\n  };\n};\n"
    )
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    for cached in (msgdef._definition_file, msgdef.message_definition):
        cached.cache_clear()
    yield
    for cached in (msgdef._definition_file, msgdef.message_definition):
        cached.cache_clear()


def test_msg_definition_equals_rosbag2_test_expectation(fixture_prefix):
    # rosbag2_cpp test_local_message_definition_source.cpp, can_find_msg_deps
    assert message_definition("rosbag2_test_msgdefs/ComplexMsg") == (
        "ros2msg",
        "rosbag2_test_msgdefs/BasicMsg b\n"
        "\n"
        "================================================================================\n"
        "MSG: rosbag2_test_msgdefs/BasicMsg\n"
        "float32 c\n",
    )


def test_idl_fallback_equals_rosbag2_test_expectation(fixture_prefix):
    # rosbag2_cpp test_local_message_definition_source.cpp, can_find_idl_deps
    assert message_definition("rosbag2_test_msgdefs/msg/ComplexIdl") == (
        "ros2idl",
        "================================================================================\n"
        "IDL: rosbag2_test_msgdefs/msg/ComplexIdl\n"
        '#include "rosbag2_test_msgdefs/msg/BasicIdl.idl"\n'
        "\n"
        "module rosbag2_test_msgdefs {\n"
        "  module msg {\n"
        "    struct ComplexIdl {\n"
        "      rosbag2_test_msgdefs::msg::BasicIdl a;\n"
        "    };\n"
        "  };\n"
        "};\n"
        "\n"
        "================================================================================\n"
        "IDL: rosbag2_test_msgdefs/msg/BasicIdl\n"
        "module rosbag2_test_msgdefs {\n"
        "  module msg {\n"
        "    struct BasicIdl {\n"
        "        float x;\n"
        "    };\n"
        "  };\n"
        "};\n",
    )


@pytest.mark.parametrize(
    "type_name",
    ["std_msgs/msg/Float64", "sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticArray"],
)
def test_installed_types_match_hand_assembled_rosbag2_text(type_name):
    encoding, text = message_definition(type_name)
    assert encoding == "ros2msg"
    assert text == rosbag2_reference(type_name)


@pytest.mark.parametrize(
    "type_name",
    [
        "std_msgs/msg/Float64",
        "sensor_msgs/msg/JointState",
        "diagnostic_msgs/msg/DiagnosticArray",
        "rosgraph_msgs/msg/Clock",
    ],
)
def test_type_hash_matches_rosbags_rihs01(type_name, typestore):
    assert type_hash(type_name) == typestore.hash_rihs01(type_name)


@pytest.mark.parametrize("bad", ["JointState", "sensor_msgs/msg/", "1pkg/msg/X", "a/b/c/d"])
def test_invalid_type_name_is_refused(bad):
    with pytest.raises(BagError, match="invalid ROS type name"):
        message_definition(bad)


def test_missing_type_is_a_clear_error():
    with pytest.raises(BagError, match="no message definition for 'std_msgs/msg/NoSuchType'"):
        message_definition("std_msgs/msg/NoSuchType")
    with pytest.raises(BagError, match="not installed"):
        type_hash("no_such_pkg/msg/X")
