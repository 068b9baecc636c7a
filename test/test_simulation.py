"""The offline run of analysis/simulation.py, without the command line: Table 3 of the
paper's drive, the loop width where hysteresis is on, and the refusal of a run too short."""

import dataclasses

import numpy as np
import pytest
from paper import assert_table3_row1

from pfh_ros.analysis.simulation import simulate, small_signal_responses
from pfh_ros.config import ConfigError
from pfh_ros.model.params import load_params
from pfh_ros.waveform.shapes import load_drive

PAPER = load_params()
GENERATOR, GAIN = load_drive()
DRIVE = GENERATOR.scaled(GAIN)  # the paper's Fig. 2 drive at the stack: 150 Vpp, 75 V, 1 Hz


def test_the_paper_drive_gives_table3_row1_and_a_closed_loop():
    run = simulate(PAPER, DRIVE, 2.0, 10_000.0, "foh")
    assert_table3_row1(run.summary)
    assert run.summary["effects"] == []
    assert run.time.size == run.voltage.size == run.stages.position.shape[0] == 20_000
    # The paper's model has no hysteresis: a loop of zero width, to the phase lag of the mode.
    assert max(run.summary["loop_width"].values()) < 1e-3
    assert run.last_cycle.sum() == pytest.approx(10_000, abs=1)


def test_bouc_wen_hysteresis_opens_the_loop_against_the_stack_voltage():
    run = simulate(PAPER.replace(hysteresis_model="bouc_wen"), DRIVE, 2.0, 10_000.0)
    assert run.summary["effects"] == ["hysteresis"]
    # The Bouc-Wen parameters are set for a loop of about a tenth of the stroke (11 %).
    assert 0.05 < run.summary["loop_width"]["pha"] < 0.2


def test_a_constant_drive_has_no_loop_and_a_too_short_run_is_refused():
    constant = simulate(
        PAPER, dataclasses.replace(DRIVE, waveform="dc", offset=100.0), 0.1, 1000.0
    )
    assert "loop_width" not in constant.summary and constant.last_cycle is None
    with pytest.raises(ConfigError, match="duration"):
        simulate(PAPER, DRIVE, 0.0001, 1000.0)


def test_small_signal_responses_add_the_configured_model_beside_the_paper():
    f = np.array([1.0, 100.0])
    assert list(small_signal_responses(PAPER, f)) == ["paper's model"]
    both = small_signal_responses(PAPER.replace(creep_per_decade=0.01), f)
    assert list(both) == ["paper's model", "configured (creep)"]
    np.testing.assert_allclose(both["paper's model"][:, 0].real, PAPER.d33, rtol=1e-3)
