"""Packaging for pfh_ros: an ament_python package that also installs with pip.

The version is read from package.xml and the runtime dependencies from requirements.txt, their
one home each. ``scripts/setup`` installs the requirements itself and this package with
``--no-deps``; a plain ``pip install .`` resolves them from install_requires.
"""

import glob
import re
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "pfh_ros"
HERE = Path(__file__).resolve().parent
VERSION = re.search(r"<version>([^<]+)</version>", (HERE / "package.xml").read_text()).group(1)


def requirements(name: str) -> list[str]:
    """The requirement lines of ``name``: comments, blank lines and ``-r`` includes left out."""
    lines = (line.split("#")[0].strip() for line in (HERE / name).read_text().splitlines())
    return [line for line in lines if line and not line.startswith("-")]


setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob.glob("config/*.yaml"))),
        (f"share/{PACKAGE}/config/foxglove", sorted(glob.glob("config/foxglove/*.json"))),
        (f"share/{PACKAGE}/launch", sorted(glob.glob("launch/*.launch.py"))),
        (f"share/{PACKAGE}/urdf", sorted(glob.glob("urdf/*.urdf"))),
    ],
    install_requires=requirements("requirements.txt"),
    zip_safe=True,
    maintainer="pfh_ros maintainers",
    maintainer_email="maintainers@pfh-ros.dev",
    description="Simulated hybrid piezo-flexural-hydraulic actuator for ROS 2",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "pfh-sim = pfh_ros.cli.sim:main",
            "waveform_node = pfh_ros.nodes.waveform_node:main",
            "pfh-bag = pfh_ros.cli.bag:main",
            "recorder_node = pfh_ros.nodes.recorder_node:main",
            "pfh-analyze = pfh_ros.cli.analyze:main",
            "pfh-fit = pfh_ros.cli.fit:main",
            "pfh-tune = pfh_ros.cli.tune:main",
            "replay_node = pfh_ros.nodes.replay_node:main",
            "pfh-experiment = pfh_ros.cli.experiment:main",
            "actuator_node = pfh_ros.nodes.actuator_node:main",
            "foxglove_node = pfh_ros.nodes.foxglove_node:main",
        ],
    },
)
