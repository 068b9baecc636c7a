"""Shared fixtures: a colcon build of the package (built once per test session)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory):
    """``colcon build`` of this checkout into a temporary folder; returns the install base.

    Its ``pfh_ros/lib/pfh_ros/<executable>`` files are what ``ros2 run pfh_ros <executable>``
    starts. Skips when colcon is not installed (the test requirements install it).
    """
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")
    if colcon is None:
        pytest.skip("colcon is not installed")
    base = tmp_path_factory.mktemp("colcon")
    result = subprocess.run(
        [colcon, "--log-base", str(base / "log"), "build", "--base-paths", str(REPO),
         "--build-base", str(base / "build"), "--install-base", str(base / "install")],
        cwd=base, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return base / "install"


def installed_env(install_base: Path) -> dict:
    """The environment ``source install/setup.bash`` would give for running pfh_ros from it."""
    site = next((install_base / "pfh_ros" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(install_base / "pfh_ros"), env.get("AMENT_PREFIX_PATH", "")]).rstrip(os.pathsep)
    return env
