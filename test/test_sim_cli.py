"""pfh-sim end to end, as a user runs it: Table 3 in both readings, its outputs, its errors."""

import csv
import json

import pytest
import yaml
from support import run_tool

from pfh_ros.config import config_path


def pfh_sim(*args):
    return run_tool("pfh-sim", *args)


def test_defaults_reproduce_table3_row1_as_json():
    result = pfh_sim("--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["voltage"]["pp_v"] == pytest.approx(150.0, rel=1e-6)
    assert summary["voltage"]["offset_v"] == pytest.approx(75.0, rel=1e-6)
    stages = summary["stages"]
    # docs/model.md's two readings, first row, to 0.5 %.
    assert stages["psa"]["pp_m"] == pytest.approx(20.01e-6, rel=5e-3)
    assert stages["apa"]["pp_m"] == pytest.approx(127.86e-6, rel=5e-3)
    assert stages["pha"]["pp_m"] == pytest.approx(10.10e-3, rel=5e-3)
    assert stages["pha"]["offset_m"] == pytest.approx(5.05e-3, rel=5e-3)
    assert stages["pha"]["sensitivity_m_per_v"] == pytest.approx(67.36e-6, rel=5e-3)
    assert set(stages["psa"]) >= {"pp_m", "offset_m", "sensitivity_m_per_v"}


def test_flexure_loading_reproduces_row2():
    summary = json.loads(pfh_sim("--json", "--flexure-loading").stdout)
    stages = summary["stages"]
    assert stages["psa"]["pp_m"] == pytest.approx(12.68e-6, rel=5e-3)
    assert stages["apa"]["pp_m"] == pytest.approx(81.03e-6, rel=5e-3)
    assert stages["pha"]["pp_m"] == pytest.approx(6.403e-3, rel=5e-3)


def test_table_names_every_stage_in_its_unit():
    result = pfh_sim()
    assert result.returncode == 0, result.stderr
    rows = {line.split()[0]: line for line in result.stdout.splitlines()}
    assert "20.0100 um pp" in rows["PSA"]
    assert "127.86" in rows["APA"]
    assert "10.10" in rows["PHA"] and "mm" in rows["PHA"]


def test_csv_and_plot(tmp_path):
    out_csv, out_png = tmp_path / "run.csv", tmp_path / "fig2.png"
    result = pfh_sim(
        "--duration", "0.5", "--rate", "2000", "--csv", str(out_csv), "--plot", str(out_png)
    )
    assert result.returncode == 0, result.stderr
    with out_csv.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1000
    assert float(rows[500]["t_s"]) == pytest.approx(0.25)
    # The quarter-period sample is the crest: 150 V, and the PSA at d33 * 150 V.
    assert float(rows[500]["voltage_v"]) == pytest.approx(150.0, rel=1e-6)
    assert float(rows[500]["psa_position_m"]) == pytest.approx(0.1334e-6 * 150.0, rel=1e-3)
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_options_override_the_config_drive():
    summary = json.loads(
        pfh_sim(
            "--json",
            "--waveform",
            "triangle",
            "--amplitude-pp",
            "30",
            "--offset",
            "15",
            "--frequency",
            "5",
            "--duration",
            "1",
        ).stdout
    )
    assert summary["voltage"]["pp_v"] == pytest.approx(30.0)
    assert summary["stages"]["psa"]["sensitivity_m_per_v"] == pytest.approx(0.1334e-6, rel=1e-3)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--waveform", "noise"], "invalid choice: 'noise'"),
        (["--frequency", "fast"], "invalid float value: 'fast'"),
        (["--frequency", "-1"], "frequency: -1.0 is out of range: must be > 0.0 Hz"),
        (["--rate", "0"], "rate: 0.0 is out of range"),
        (["--params", "/nonexistent/actuator.yaml"], "/nonexistent/actuator.yaml: cannot read"),
        (["--duration", "0.0001", "--rate", "1000"], "duration"),
    ],
)
def test_bad_arguments_exit_2_with_a_message(args, fragment):
    result = pfh_sim(*args)
    assert result.returncode == 2
    assert fragment in result.stderr
    assert "Traceback" not in result.stderr


def test_bad_parameter_file_exits_2_naming_the_key(tmp_path):
    document = yaml.safe_load(config_path("actuator.yaml").read_text())
    document["/**"]["ros__parameters"]["model"]["psa_stiffness"] = -50.0e6
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(document))
    result = pfh_sim("--params", str(path))
    assert result.returncode == 2
    assert (
        f"{path}: model.psa_stiffness: -50000000.0 is out of range: must be >= 1000.0 N/m"
        in result.stderr
    )


def test_a_constant_drive_gives_the_static_stroke_and_no_ratios():
    result = pfh_sim("--json", "--waveform", "dc", "--offset", "100", "--duration", "0.1")
    assert result.returncode == 0, result.stderr
    stages = json.loads(result.stdout)["stages"]
    assert stages["psa"]["offset_m"] == pytest.approx(0.1334e-6 * 100.0, rel=1e-9)
    assert stages["psa"]["sensitivity_m_per_v"] is None
    assert stages["apa"]["amplification"] is None
    assert "n/a" in pfh_sim("--waveform", "dc", "--duration", "0.1").stdout


def test_params_files_are_laid_over_each_other_in_order(tmp_path):
    loading, paper = tmp_path / "loading.yaml", tmp_path / "paper.yaml"
    loading.write_text("/**:\n  ros__parameters:\n    model:\n      flexure_loading: true\n")
    paper.write_text("/**:\n  ros__parameters:\n    model:\n      flexure_loading: false\n")
    one = json.loads(pfh_sim("--json", "--params", loading).stdout)
    assert one["stages"]["psa"]["pp_m"] == pytest.approx(12.68e-6, rel=5e-3)  # second reading
    both = json.loads(pfh_sim("--json", "--params", loading, "--params", paper).stdout)
    assert both["stages"]["psa"]["pp_m"] == pytest.approx(20.01e-6, rel=5e-3)  # first reading


def test_servo_tracks_a_position_sine_on_the_paper_model(tmp_path):
    out = tmp_path / "servo.csv"
    result = pfh_sim("--servo", "--json", "--duration", "2", "--csv", str(out))
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["range_m"] == pytest.approx(8e-3, rel=1e-3)
    assert report["rms_error_percent"] < 0.1
    with open(out) as f:
        rows = [list(map(float, r.values())) for r in csv.DictReader(f)]
    t, reference, position, voltage = (list(c) for c in zip(*rows, strict=True))
    # the reference is the drive's 1 Hz sine, 8 mm pp about 5.05 mm (sim.yaml); the stage is
    # quasi-static at 1 Hz: 67.36 um/V (model.md section 4) times the voltage before it
    mid = len(t) // 2
    assert max(reference) == pytest.approx(5.05e-3 + 4e-3, rel=1e-4)
    assert position[mid] == pytest.approx(67.36e-6 * voltage[mid - 1], rel=2e-3)


def test_servo_refuses_a_bad_servo_setting(tmp_path):
    params = tmp_path / "bad.yaml"
    document = yaml.safe_load(config_path("actuator.yaml").read_text())
    document["/**"]["ros__parameters"]["servo"]["kp"] = -1.0
    params.write_text(yaml.safe_dump(document))
    result = pfh_sim("--servo", "--params", str(params))
    assert result.returncode == 2
    assert "servo.kp" in result.stderr and "Traceback" not in result.stderr


def test_servo_takes_the_model_and_the_gains_from_actuator_nodes_section(tmp_path, monkeypatch):
    """Issue 16: with another node's section in the file, pfh-sim --servo read kp from it."""
    from pfh_ros.cli import sim as sim_cli

    params = tmp_path / "two_nodes.yaml"
    params.write_text(
        "actuator_node:\n  ros__parameters:\n    rate_hz: 2000.0\n"
        "    model: {d33: 3.0e-10}\n    servo: {kp: 0.2}\n"
        "other_node:\n  ros__parameters:\n    rate_hz: 500.0\n"
        "    model: {d33: 9.0e-10}\n    servo: {kp: 0.9}\n"
    )
    seen = {}

    def capture(model, servo, shape, duration, rate, device, hold):
        seen.update(d33=model.d33, kp=servo.kp, rate=rate, rate_hz=device.rate_hz)
        raise SystemExit(0)

    monkeypatch.setattr(sim_cli, "simulate_servo", capture)
    with pytest.raises(SystemExit):
        sim_cli.main(["--servo", "--params", str(params)])
    assert seen == {"d33": 3.0e-10, "kp": 0.2, "rate": 2000.0, "rate_hz": 2000.0}
