"""The package installs both ways users install it, and runs from each install: colcon, pip
into a prefix without dependencies (as scripts/setup does), and pip into a fresh venv, which must
bring the runtime dependencies itself."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO, installed_env


def console_scripts():
    text = (REPO / "setup.py").read_text()
    block = re.search(r'"console_scripts":\s*\[(.*?)\]', text, re.S).group(1)
    return re.findall(r'"([\w.-]+)\s*=', block)


def test_package_xml_declares_an_ament_python_package():
    text = (REPO / "package.xml").read_text()
    assert '<package format="3">' in text
    assert "<build_type>ament_python</build_type>" in text
    assert re.search(r'<maintainer email="[^@"\s]+@[^@"\s]+\.[a-z]+">', text)
    for dep in (
        "rclpy",
        "std_msgs",
        "sensor_msgs",
        "diagnostic_msgs",
        "std_srvs",
        "python3-numpy",
        "python3-scipy",
    ):
        assert f"<exec_depend>{dep}</exec_depend>" in text


@pytest.mark.ros
@pytest.mark.packaging
@pytest.mark.slow
def test_colcon_install_has_every_executable_and_runs_them(colcon_install):
    lib = colcon_install / "pfh_ros" / "lib" / "pfh_ros"
    scripts = console_scripts()
    assert "pfh-sim" in scripts
    for name in scripts:
        assert (lib / name).is_file(), name
    env = installed_env(colcon_install)
    where = subprocess.run(
        [sys.executable, "-c", "import pfh_ros; print(pfh_ros.__file__)"],
        env=env,
        cwd=colcon_install,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert str(colcon_install) in where
    share = colcon_install / "pfh_ros" / "share" / "pfh_ros"
    assert (share / "config" / "actuator.yaml").is_file()
    assert (share / "urdf" / "pfh_actuator.urdf").is_file()
    # pfh-experiment --live names the installed layout
    assert (share / "config" / "foxglove" / "pfh_layout.json").is_file()
    assert (
        colcon_install
        / "pfh_ros"
        / "share"
        / "ament_index"
        / "resource_index"
        / "packages"
        / "pfh_ros"
    ).is_file()
    result = subprocess.run(
        [str(lib / "pfh-sim"), "--json", "--duration", "1"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["stages"]["psa"]["pp_m"] == pytest.approx(20.01e-6, rel=5e-3)


@pytest.mark.ros
@pytest.mark.packaging
@pytest.mark.slow
def test_pip_install_runs_with_its_installed_config(tmp_path, source_tree):
    prefix = tmp_path / "prefix"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--ignore-installed",
            "--prefix",
            str(prefix),
            str(source_tree),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    site = next(prefix.glob("lib/python3*/site-packages"))
    assert (prefix / "share" / "pfh_ros" / "config" / "actuator.yaml").is_file()
    env = dict(os.environ, PYTHONPATH=str(site))
    code = (
        "import json, pfh_ros, pfh_ros.config as c; "
        "print(json.dumps([pfh_ros.__file__, str(c.config_path('actuator.yaml'))]))"
    )
    module, config = json.loads(
        subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    assert Path(module).is_relative_to(prefix)
    assert Path(config).is_relative_to(prefix)


@pytest.mark.ros
@pytest.mark.packaging
@pytest.mark.slow
def test_pip_install_into_a_fresh_venv_brings_the_runtime_dependencies(tmp_path, source_tree):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    install = subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(source_tree)],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert install.returncode == 0, install.stdout + install.stderr
    result = subprocess.run(
        [str(venv / "bin" / "pfh-sim"), "--json", "--duration", "1"],
        cwd=tmp_path,
        env={k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["stages"]["psa"]["pp_m"] == pytest.approx(20.01e-6, rel=5e-3)


def test_the_core_imports_no_rclpy():
    core = [
        "pfh_ros.model.params",
        "pfh_ros.model.linear",
        "pfh_ros.model.nonideal",
        "pfh_ros.device",
        "pfh_ros.device_settings",
        "pfh_ros.cdr",
        "pfh_ros.bag.recorder",
        "pfh_ros.waveform.shapes",
        "pfh_ros.waveform.generator",
        "pfh_ros.analysis.summary",
        "pfh_ros.cli.analyze",
        "pfh_ros.analysis.recording",
        "pfh_ros.config",
        "pfh_ros.cli.sim",
        "pfh_ros.analysis.plots",
        "pfh_ros.bag",
        "pfh_ros.cli.bag",
        "pfh_ros.cli.experiment",
        "pfh_ros.servo",
        "pfh_ros.trajectory",
        "pfh_ros.urdf",
        "pfh_ros.analysis.tracking",
        "pfh_ros.liveview",
    ]
    code = (
        f"import importlib, sys; [importlib.import_module(m) for m in {core!r}]; "
        "loaded = [m for m in sys.modules if m.split('.')[0] == 'rclpy']; "
        "sys.exit(f'rclpy modules loaded: {loaded[:3]}' if loaded else 0)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
