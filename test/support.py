"""What the tests share that is not a fixture: the checkout's paths, the environment of an
installed copy, running a console script, the writer options of test bags, and the schema text
rosbag2 writes for our types, assembled by hand from the installed ``.msg`` files."""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from pfh_ros.bag import WriterOptions

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
SHARE = Path(sys.prefix, "share")
DELIMITER = "=" * 80 + "\n"


def installed_env(install_base: Path) -> dict[str, str]:
    """The environment ``source install/setup.bash`` would give for running pfh_ros from it."""
    site = next((install_base / "pfh_ros" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(install_base / "pfh_ros"), env.get("AMENT_PREFIX_PATH", "")]
    ).rstrip(os.pathsep)
    return env


def run_tool(name: str, *args: Any) -> subprocess.CompletedProcess[str]:
    """Run the console script ``name`` in this process, as its process would run: the entry
    point's ``main(argv)`` with stdout and stderr captured, its return value or SystemExit
    code the exit status. In-process, a run costs no interpreter start and no imports; the
    installed scripts themselves are run by test_packaging.py. An exception that escapes
    ``main`` (a traceback the user would see) fails the test."""
    (entry,) = [
        e
        for e in importlib.metadata.entry_points(group="console_scripts", name=name)
        if e.dist is not None and e.dist.name == "pfh_ros"
    ]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = entry.load()([str(a) for a in args])
        except SystemExit as exit:
            status = exit.code
    if isinstance(status, str):
        err.write(status + "\n")
        status = 1
    return subprocess.CompletedProcess([name, *args], status or 0, out.getvalue(), err.getvalue())


@contextlib.contextmanager
def small_disk(path: Path, size: str = "2m"):
    """A tmpfs of ``size`` mounted at ``path`` (created) for the block: a disk that fills up.
    Skips the test where it cannot be mounted (not root, no CAP_SYS_ADMIN)."""
    import pytest

    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
        capture_output=True,
        text=True,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a {size} tmpfs here: {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=True)


def writer_options(**changes: Any) -> WriterOptions:
    """Bag writer options for tests: zstd, 16 KiB chunks, no fsync; ``changes`` override."""
    values = dict(compression="zstd", chunk_size=16 * 1024, flush_period=1.0, fsync=False)
    values.update(changes)
    return WriterOptions(**values)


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


def rosbag2_reference(type_name: str) -> str:
    """The schema text of ``type_name`` assembled from :data:`ROSBAG2_ORDER`."""
    text = ""
    for name, file in ROSBAG2_ORDER[type_name]:
        body = (SHARE / file).read_bytes().decode()
        text += body if name is None else "\n" + DELIMITER + f"MSG: {name}\n" + body
    return text
