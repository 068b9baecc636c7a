"""pfh-tune's design against independent references: the linearised plant against the model's
own frequency response, the designed loop's margins (python-control) against scipy's
frequency response of the same discretised loop with the controller written out by hand, the
stated margins met, and the command's file read back by actuator_node's loader."""

import json
import math

import numpy as np
import pytest
from scipy import signal

from pfh_ros.cli import tune as cli
from pfh_ros.compensation import mode_filter_coefficients
from pfh_ros.config import config_path
from pfh_ros.model.factory import make_model
from pfh_ros.model.params import load_params
from pfh_ros.servo import load_servo_settings, static_gain
from pfh_ros.tune import Gains, design, load_tune_settings, loop, lowest_mode, margins, plant

REALISTIC_FILE = config_path("actuator_realistic.yaml")
REALISTIC = load_params(REALISTIC_FILE)
DT = 1e-3
SETTINGS = load_tune_settings()


def abcd(system):
    return (np.asarray(m) for m in (system.A, system.B, system.C, system.D))


@pytest.fixture(scope="module")
def designed():
    return design(REALISTIC, "pha", DT, SETTINGS)


def test_the_plant_is_the_models_response_per_metre_asked():
    f = np.geomspace(0.1, 400.0, 50)
    model = make_model(REALISTIC)
    expected = (
        model.frequency_response(f)[:, 2]
        / model.small_signal_gain()
        / static_gain(REALISTIC, "pha")
    )
    a, b, c, d = abcd(plant(REALISTIC, "pha"))
    s = 2j * math.pi * f
    got = np.array([(c @ np.linalg.solve(si * np.eye(a.shape[0]) - a, b))[0, 0] for si in s])
    assert np.allclose(got + d[0, 0], expected, rtol=1e-9)


def scipy_margins(gains: Gains, delay: int) -> tuple[float, float]:
    """(phase margin deg, gain margin dB) of the loop: the plant discretised by scipy (its
    response C*(zI - A_d)^-1*B_d + D_d evaluated from scipy's matrices: a transfer function of
    this order is too badly conditioned for dfreqresp), the controller's z-transfer function
    as written in pfh_ros.tune's docstring."""
    a, b, c, d = abcd(plant(REALISTIC, "pha"))
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), DT, method="zoh")
    w = np.linspace(1e-4, math.pi * 0.999, 40_000)  # rad/sample
    z = np.exp(1j * w)
    resolvent = z[:, None, None] * np.eye(ad.shape[0]) - ad
    p = (cd @ np.linalg.solve(resolvent, np.broadcast_to(bd, (w.size, *bd.shape))))[:, 0, 0]
    p = p + dd[0, 0]
    tf = gains.derivative_filter
    pid = gains.kp + gains.ki * DT * z / (z - 1) + gains.kd * (z - 1) / ((tf + DT) * z - tf)
    if gains.mode_filter_damping:
        wn, zeta = lowest_mode(REALISTIC)
        bn, an = mode_filter_coefficients(wn, zeta, gains.mode_filter_damping, DT)
        pid = pid * np.polyval(bn, z) / np.polyval(an, z)  # b0 + b1/z + b2/z^2 = poly(z)/z^2
    response = np.squeeze(p) * pid * z ** (-delay)
    magnitude, phase = np.abs(response), np.unwrap(np.angle(response))
    cross = np.nonzero(np.diff(np.sign(magnitude - 1)))[0][0]
    pm = 180.0 + math.degrees(
        np.interp(0.0, -np.log(magnitude[cross : cross + 2]), phase[cross : cross + 2])
    )
    under = np.nonzero(np.diff(np.sign(phase + math.pi)))[0][0]
    gm = -20 * math.log10(
        np.interp(
            -math.pi, phase[under + 1 : under - 1 : -1], magnitude[under + 1 : under - 1 : -1]
        )
    )
    return pm, gm


def test_the_designed_loop_meets_the_margins_by_both_libraries(designed):
    m = designed.margins
    assert m.phase_margin >= SETTINGS.phase_margin
    assert m.gain_margin >= SETTINGS.gain_margin
    assert m.max_sensitivity <= SETTINGS.max_sensitivity
    pm, gm = scipy_margins(designed.gains, SETTINGS.delay_samples)
    assert pm == pytest.approx(m.phase_margin, abs=0.2)
    assert gm == pytest.approx(m.gain_margin, abs=0.1)
    # The integral gain the design reaches is far above the hand-tuned 20/s of the past.
    assert designed.gains.ki > 200.0


@pytest.mark.parametrize("filter_damping, delay", [(0.7, 0), (0.0, 1)])
def test_margins_of_other_loops_agree_with_scipy(filter_damping, delay):
    gains = Gains(0.2, 300.0, 3e-3, 1e-3, filter_damping)
    m = margins(loop(REALISTIC, "pha", gains, DT, delay))
    pm, gm = scipy_margins(gains, delay)
    assert pm == pytest.approx(m.phase_margin, abs=0.2)
    assert gm == pytest.approx(m.gain_margin, abs=0.1)


def test_pfh_tune_writes_the_servo_section_actuator_node_loads(tmp_path, capsys):
    out = tmp_path / "servo.yaml"
    assert cli.main([str(REALISTIC_FILE), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    loaded = load_servo_settings(out)
    for key in ("kp", "ki", "kd", "derivative_filter", "max_velocity", "max_acceleration"):
        assert getattr(loaded, key) == pytest.approx(printed["servo"][key], rel=1e-12)
    assert printed["margins"]["phase_margin_deg"] >= 45.0
    assert printed["margins"]["gain_margin_db"] >= 6.0


def test_pfh_tune_refuses_bad_input_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    model:\n      d33: -1.0\n")
    with pytest.raises(SystemExit) as exit_info:
        cli.main([str(bad)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "model.d33" in err and err.startswith("pfh-tune: error:")


def test_pfh_tune_designs_from_a_pfh_fit_output(tmp_path, capsys):
    # A parameter file as pfh-fit writes it (the whole model section, no servo section), of an
    # actuator with a heavier load: the design follows its lower mode and meets the margins.
    from pfh_ros.cli.fit import parameter_file

    fitted = REALISTIC.replace(output_piston_mass=4e-3, seal_coulomb_friction=0.3)
    path = tmp_path / "fitted.yaml"
    path.write_text(parameter_file(fitted, ["as pfh-fit writes it"]))
    out = tmp_path / "servo.yaml"
    assert cli.main([str(path), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["margins"]["phase_margin_deg"] >= 45.0
    assert printed["margins"]["gain_margin_db"] >= 6.0
    loaded = load_servo_settings(path, out)
    assert loaded.friction == "coulomb" and loaded.ki == printed["servo"]["ki"]
    wn, _ = lowest_mode(fitted)
    assert wn < lowest_mode(REALISTIC)[0]  # the heavier load's mode, lower
