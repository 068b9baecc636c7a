"""End to end: pfh-experiment --identify records the realistic preset (with position noise)
through the nodes, pfh-fit calibrates the model from that bag, and the fitted file reproduces a
different recorded drive (the paper's Fig. 2 experiment) within 1 % of the stroke: through
pfh-fit --holdout (the recorded voltage), and pfh-sim on the same drive (its steady stroke)."""

import json
import subprocess

import numpy as np
import pytest
import yaml
from rosutil import isolate_ros_domain
from support import REPO, VENV_BIN

from pfh_ros.analysis.recording import read_recording
from pfh_ros.model.params import load_params

REALISTIC = REPO / "config" / "actuator_realistic.yaml"
NOISE = {"noise_psa": 2.0e-9, "noise_apa": 1.0e-8, "noise_pha": 1.0e-6, "noise_seed": 3}


def run(tool, *args, timeout=900):
    out = subprocess.run(
        [str(VENV_BIN / tool), *map(str, args)], capture_output=True, text=True, timeout=timeout
    )
    assert out.returncode == 0, out.stderr
    return out


def experiment(folder, params, *args):
    isolate_ros_domain()
    out = run("pfh-experiment", "--actuator-params", params, "--output", folder, *args)
    bags = [p for p in folder.iterdir() if p.is_dir()]
    assert len(bags) == 1, out.stdout
    return bags[0]


@pytest.mark.slow
@pytest.mark.ros
def test_identify_fit_and_reproduce_another_drive(tmp_path):
    document = yaml.safe_load(REALISTIC.read_text())
    document["/**"]["ros__parameters"].update(NOISE)
    params = tmp_path / "realistic_noisy.yaml"
    params.write_text(yaml.safe_dump(document))
    # Both on simulated time, in lockstep: the same recordings whatever the load (on wall time
    # a stall put a sample of the identification off the grid that pfh-fit requires, and a
    # stall of waveform_node in Fig. 2's last cycle changes the stroke pfh-sim is held to).
    identification = experiment(tmp_path / "identify", params, "--identify", "--fast")
    fig2 = experiment(tmp_path / "fig2", params, "--duration", "4.0", "--fast")
    fitted = tmp_path / "fitted.yaml"
    out = run("pfh-fit", identification, "--params", REALISTIC, "--creep", "--friction",
              "--holdout", fig2, "--out", fitted, "--json")  # fmt: skip
    report = json.loads(out.stdout)
    true, model = load_params(REALISTIC), load_params(fitted)
    for e in report["parameters"]:
        if e["determined"]:
            assert e["value"] == pytest.approx(getattr(true, e["name"]), rel=0.02), e["name"]
            assert getattr(model, e["name"]) == pytest.approx(e["value"], rel=1e-9)
    for stage in ("psa", "apa", "pha"):
        assert report["rms"]["fit"][stage]["percent_of_stroke"] <= 1.0
        assert report["rms"]["holdout"][stage]["percent_of_stroke"] <= 1.0
    # pfh-sim with the fitted file on the paper's drive: the stroke of the recorded Fig. 2
    # experiment's last cycle (its steady loop) within 1 %
    recording = read_recording(fig2, "/stage_displacements", ["/applied_voltage"])
    last = recording.time >= recording.time[-1] - 1.0
    recorded_pp = np.ptp(recording.positions[last], axis=0)
    csv = tmp_path / "sim.csv"
    run("pfh-sim", "--params", fitted, "--duration", "3.0", "--csv", csv)
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    simulated_pp = np.ptp(table[table[:, 0] >= table[-1, 0] - 1.0][:, 2:5], axis=0)
    for k, stage in enumerate(("psa", "apa", "pha")):
        assert simulated_pp[k] == pytest.approx(recorded_pp[k], rel=0.01), stage
