"""pfh-sim with the non-ideal model: the loop width it reports, the loop and Bode figures."""

import json

import pytest
from support import run_tool

from pfh_ros.config import config_path


def pfh_sim(*args):
    return run_tool("pfh-sim", *args)


def test_hysteresis_loop_width_reported_and_plotted(tmp_path):
    loop = tmp_path / "loop.png"
    result = pfh_sim(
        "--hysteresis",
        "bouc_wen",
        "--duration",
        "3",
        "--rate",
        "2000",
        "--json",
        "--loop",
        str(loop),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["effects"] == ["hysteresis"]
    assert 0.10 <= summary["loop_width"]["pha"] <= 0.15  # PI's published 10-15 % at full drive
    assert loop.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_realistic_preset_table_and_bode(tmp_path):
    bode = tmp_path / "bode.png"
    result = pfh_sim(
        "--params",
        str(config_path("actuator_realistic.yaml")),
        "--duration",
        "2",
        "--rate",
        "1000",
        "--bode",
        str(bode),
    )
    assert result.returncode == 0, result.stderr
    assert (
        "non-ideal effects: hysteresis, creep, output_mass, fluid, friction, leakage, drive"
        in result.stdout
    )
    assert "loop width" in result.stdout
    assert bode.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_paper_model_has_no_loop_and_a_short_run_refuses_a_loop_plot(tmp_path):
    summary = json.loads(pfh_sim("--json").stdout)
    assert summary["effects"] == []
    assert summary["loop_width"]["pha"] == pytest.approx(0.0, abs=2e-3)  # ZOH lag only
    result = pfh_sim("--duration", "0.5", "--loop", str(tmp_path / "x.png"))
    assert result.returncode == 2
    assert "--loop: needs a periodic drive" in result.stderr
