"""pfh-fit on synthetic recordings written as real bags from known parameters: recovery to
1e-6 without noise, the true values inside the reported intervals with noise, the linear model's
larger error on hysteretic data, the written file loaded by pfh-sim and actuator_node, and
one-line refusals."""

import json

import numpy as np
import pytest
import rosutil
from recordings import RATE, write_recording
from support import REPO, run_tool

from pfh_ros.analysis import fit as fitting
from pfh_ros.cli.fit import parameter_file
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import load_params
from pfh_ros.waveform.identification import IdentifySettings

STAGES = ("psa", "apa", "pha")


def identification_drive(hold: bool = True) -> np.ndarray:
    """Raised-cosine cycles at 30, 90 and 150 Vpp, a chirp from 2 to 82 Hz through the load
    mode, and (``hold``) a step held 1.5 s and another: 0 ... 150 V, 7 s at 1 kHz."""
    parts = []
    t = np.arange(1000) / RATE
    for amplitude in (30.0, 90.0, 150.0):
        parts.append(0.5 * amplitude * (1.0 - np.cos(2 * np.pi * 2.0 * t)))
    t = np.arange(2000) / RATE
    parts.append(75.0 - 75.0 * np.cos(2 * np.pi * (2.0 + 20.0 * t) * t))
    if hold:
        parts += [np.full(1500, 100.0), np.full(500, 20.0)]
    return np.concatenate(parts)


def simulate(params, voltage):
    """The stages' positions (N, 3) of the non-ideal model from rest under voltage[0]."""
    model = NonidealModel(params)
    trajectory = model.discretise(1.0 / RATE).simulate(voltage, model.rest_state(voltage[0]))
    return trajectory.stages.position


def truth(**changes):
    """A parameter set unlike the configured one: other chain, hysteresis, load."""
    values = dict(
        d33=0.14e-6,
        flexure_gain=6.1,
        output_piston_diameter=4.6e-3,
        output_piston_mass=1.5e-3,
        seal_viscous_friction=0.3,
    )
    values.update(changes)
    return load_params().replace(**values)


def pfh(tool, *args):
    return run_tool(tool, *map(str, args))


def by_name(report):
    return {e["name"]: e for e in report["parameters"] + report["derived"]}


CASES = {
    "linear": dict(hysteresis_model="none"),
    "bouc_wen": dict(
        hysteresis_model="bouc_wen",
        bouc_wen_alpha=0.25,
        bouc_wen_beta=0.012,
        bouc_wen_gamma=0.006,
        creep_per_decade=0.012,
    ),
    "prandtl_ishlinskii": dict(hysteresis_model="prandtl_ishlinskii", pi_hysteretic_fraction=0.3),
}
FITTED = {
    "linear": ("d33", "flexure_gain", "hydraulic_gain", "output_piston_mass"),
    "bouc_wen": ("bouc_wen_alpha", "bouc_wen_beta", "bouc_wen_gamma", "creep_per_decade"),
    "prandtl_ishlinskii": ("pi_hysteretic_fraction",),
}


@pytest.mark.parametrize("model", list(CASES))
def test_noise_free_the_fit_recovers_the_parameters_to_1e_6(tmp_path, typestore, model):
    true = truth(**CASES[model])
    voltage = identification_drive()
    write_recording(tmp_path / "rec", typestore, voltage, simulate(true, voltage))
    creep = ["--creep"] if true.creep_per_decade else []
    out = pfh("pfh-fit", tmp_path / "rec", "--model", model, *creep, "--json", "--out",
              tmp_path / "fitted.yaml", "--plot", tmp_path / "fit.png")  # fmt: skip
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    estimates = by_name(report)
    names = ("d33", "flexure_gain", "hydraulic_gain", "output_piston_mass")
    names += ("seal_viscous_friction",) + FITTED[model]
    fitted = load_params(tmp_path / "fitted.yaml")
    for name in set(names):
        expected = getattr(true, name)
        assert estimates[name]["determined"], name
        assert estimates[name]["value"] == pytest.approx(expected, rel=1e-6), name
        assert getattr(fitted, name) == pytest.approx(expected, rel=1e-6), name
    assert fitted.hysteresis_model == true.hysteresis_model
    gains = true.stage_gains
    assert estimates["sensitivity_pha"]["value"] == pytest.approx(true.d33 * gains[2], rel=1e-6)
    assert estimates["gain_apa_per_psa"]["value"] == pytest.approx(true.flexure_gain, rel=1e-6)
    assert estimates["gain_pha_per_apa"]["value"] == pytest.approx(true.hydraulic_gain, rel=1e-6)
    stack = estimates["stack_mode_frequency"]
    assert not stack["determined"] and "not identifiable" in stack["note"]
    assert stack["value"] == pytest.approx(18256.0, rel=1e-3)  # model.md §5, left as configured
    # the load mode of the one-body model: sqrt(k_p / (m_p + m_o G^2)) / (2 pi)
    big_g2 = (true.flexure_gain * true.hydraulic_gain) ** 2
    mass = true.psa_mass + true.output_piston_mass * big_g2
    expected_hz = np.sqrt(true.psa_stiffness / mass) / (2 * np.pi)
    assert estimates["load_mode_frequency"]["value"] == pytest.approx(expected_hz, rel=1e-6)
    for stage in STAGES:
        assert report["rms"]["fit"][stage]["percent_of_stroke"] < 1e-4
    assert (tmp_path / "fit.png").read_bytes()[:4] == b"\x89PNG"


def test_a_float64_output_with_friction_recovers_the_seal(tmp_path, typestore):
    """A rig that measures the output only, as a Float64; the Coulomb friction fitted from a
    start within 20 % (the base file)."""
    true = load_params().replace(
        hysteresis_model="bouc_wen",
        output_piston_mass=1.5e-3,
        seal_viscous_friction=0.3,
        seal_coulomb_friction=0.15,
        d33=0.14e-6,
    )
    start = true.replace(
        d33=0.13e-6, output_piston_mass=1.3e-3, seal_viscous_friction=0.35,
        seal_coulomb_friction=0.12,
    )  # fmt: skip
    (tmp_path / "start.yaml").write_text(parameter_file(start, ["start"]))
    voltage = identification_drive(hold=False)[:4000]
    write_recording(
        tmp_path / "rec",
        typestore,
        voltage,
        simulate(true, voltage)[:, 2],
        joint_names=None,
        displacements_topic="/output_position",
    )
    out = pfh("pfh-fit", tmp_path / "rec", "--displacements-topic", "/output_position",
              "--friction", "--params", tmp_path / "start.yaml", "--json")  # fmt: skip
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["stages"] == ["pha"]
    estimates = by_name(report)
    assert "flexure_gain" not in estimates and "hydraulic_gain" not in estimates
    for name in ("d33", "seal_coulomb_friction", "seal_viscous_friction", "output_piston_mass"):
        assert estimates[name]["value"] == pytest.approx(getattr(true, name), rel=1e-5), name


def noisy_bag(path, typestore, true, voltage, sigma, seed=7):
    positions = simulate(true, voltage)
    noise = np.random.default_rng(seed).normal(size=positions.shape)
    write_recording(path, typestore, voltage, positions + noise * np.array(sigma))
    return positions


def test_with_position_noise_the_true_values_lie_within_the_intervals(tmp_path, typestore):
    true = truth(**{**CASES["bouc_wen"], "creep_per_decade": 0.0})
    voltage = identification_drive()
    sigma = (20e-9, 100e-9, 10e-6)  # about 0.1 % of each stage's stroke
    noisy_bag(tmp_path / "rec", typestore, true, voltage, sigma)
    settings = fitting.FitSettings.load()
    samples = fitting.load_samples(
        tmp_path / "rec", "/stage_displacements", ["/applied_voltage"], None, settings
    )
    result = fitting.fit(samples, load_params(), "bouc_wen", settings)
    checked = 0
    for e in result.estimates:
        if e.determined:
            assert e.low <= getattr(true, e.name) <= e.high, (e.name, e.low, e.high)
            assert e.high - e.low < 0.2 * abs(e.value), e.name  # a real interval, not a wide one
            checked += 1
    assert checked >= 8
    for stage, s in zip(STAGES, sigma, strict=True):
        assert result.rms["fit"][stage]["m"] == pytest.approx(s, rel=0.05)


def test_a_linear_fit_to_hysteretic_data_reports_a_larger_error(tmp_path, typestore):
    true = truth(**{**CASES["bouc_wen"], "creep_per_decade": 0.0})
    voltage = identification_drive()
    sigma = (20e-9, 100e-9, 10e-6)
    noisy_bag(tmp_path / "rec", typestore, true, voltage, sigma)
    held_out = np.concatenate([np.zeros(10), identification_drive()[::-1]])  # from rest at 0 V
    noisy_bag(tmp_path / "other", typestore, true, held_out, sigma, seed=8)
    errors = {}
    for model in ("linear", "bouc_wen"):
        out = pfh("pfh-fit", tmp_path / "rec", "--model", model, "--holdout", tmp_path / "other",
                  "--json")  # fmt: skip
        assert out.returncode == 0, out.stderr
        errors[model] = json.loads(out.stdout)["rms"]
    for which in ("fit", "holdout"):
        hysteresis = errors["bouc_wen"][which]["pha"]["m"]
        linear = errors["linear"][which]["pha"]["m"]
        assert hysteresis == pytest.approx(sigma[2], rel=0.1), which  # down to the noise
        assert linear > 5 * hysteresis, which  # the loop it cannot follow


@pytest.mark.ros
def test_the_written_file_starts_pfh_sim_and_actuator_node(tmp_path, typestore):
    true = truth(**CASES["bouc_wen"])
    voltage = identification_drive()
    write_recording(tmp_path / "rec", typestore, voltage, simulate(true, voltage))
    out = pfh("pfh-fit", tmp_path / "rec", "--creep", "--out", tmp_path / "fitted.yaml")
    assert out.returncode == 0, out.stderr
    assert "RMS error (fit) pha" in out.stdout and "determined" in out.stdout
    sim = pfh("pfh-sim", "--params", tmp_path / "fitted.yaml", "--duration", "1.0", "--json")
    assert sim.returncode == 0, sim.stderr
    # pfh-sim's Fig. 2 drive (0 ... 150 V, 1 Hz) through the true model: the same PHA stroke
    t = np.arange(1000) / RATE
    expected = np.ptp(simulate(true, 75.0 + 75.0 * np.sin(2 * np.pi * t))[:, 2])
    assert json.loads(sim.stdout)["stages"]["pha"]["pp_m"] == pytest.approx(expected, rel=0.02)
    node = rosutil.start(
        [rosutil.executable("actuator_node"), "--ros-args", "--params-file",
         str(tmp_path / "fitted.yaml")]
    )  # fmt: skip
    from rcl_interfaces.srv import GetParameters

    fitted = load_params(tmp_path / "fitted.yaml")
    with rosutil.spinning_node("fit_probe") as probe:
        client = probe.create_client(GetParameters, "/actuator_node/get_parameters")
        assert client.wait_for_service(timeout_sec=60.0), "actuator_node did not start"
        future = client.call_async(
            GetParameters.Request(names=["model.hysteresis_model", "model.d33"])
        )
        rosutil.wait_for(future.done, 30.0, what="actuator_node's parameters")
    status, _, err = rosutil.stop(node)
    assert status == 0 and "Traceback" not in err, err
    hysteresis, d33 = future.result().values
    assert hysteresis.string_value == "bouc_wen"
    assert d33.double_value == fitted.d33


@pytest.mark.parametrize(
    "case, words",
    [
        ("constant", "the voltage spans 0 V"),
        ("short", "50 displacement samples; at least 200"),
        ("no displacement", "no topic '/stage_displacements'"),
        ("no hold", "--creep needs the voltage held for at least 1 s"),
        ("stage", "--stages: 'psa,xyz': expected some of psa,apa,pha"),
    ],
)
def test_a_recording_that_cannot_determine_the_model_is_refused(tmp_path, typestore, case, words):
    voltage = identification_drive(hold=False)
    args = []
    if case == "constant":
        voltage = np.full(1000, 75.0)
    elif case == "short":
        voltage = voltage[:50]
    elif case == "no hold":
        args = ["--creep"]
    elif case == "stage":
        args = ["--stages", "psa,xyz"]
    topic = "/other" if case == "no displacement" else "/stage_displacements"
    positions = simulate(load_params(), voltage)
    write_recording(tmp_path / "rec", typestore, voltage, positions, displacements_topic=topic)
    out = pfh("pfh-fit", tmp_path / "rec", *args, "--out", tmp_path / "never.yaml")
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert words in out.stderr, out.stderr
    assert not (tmp_path / "never.yaml").exists()


def test_the_identification_preset_stays_within_the_device(tmp_path):
    """The waveform_node preset of pfh-experiment --identify: its CSV, played at the amplifier
    gain, spans 0 ... 150 V, rises no faster than the realistic amplifier's 100 mA can charge
    the stack's 1.55 uF (64.5 V/ms, model.md §6) except at its steps (which the drive then
    limits), sweeps through the load mode and holds long enough for --creep."""
    import yaml

    from pfh_ros.waveform.identification import write_identify_preset
    from pfh_ros.waveform.shapes import load_drive, read_waveform_csv

    preset, length = write_identify_preset(tmp_path)
    parameters = yaml.safe_load(preset.read_text())["/**"]["ros__parameters"]
    assert parameters["waveform"] == "file" and parameters["cycles"] == 1
    assert parameters["after"] == "zero"
    table = read_waveform_csv(parameters["file_path"])
    _, gain = load_drive()
    volts, dt = table.voltages * gain, np.diff(table.times)
    assert volts.min() == pytest.approx(0.0, abs=1e-9) and volts.max() == pytest.approx(150.0)
    assert length == pytest.approx(table.period) and 55.0 <= length <= 65.0
    slope = np.abs(np.diff(volts)) / dt
    steps = np.count_nonzero(slope > 64.5e3)
    assert steps <= 4  # the chirp's end and the held steps, nothing else
    settings = fitting.FitSettings.load()
    samples = fitting.Samples(volts, np.arange(volts.size), np.zeros((volts.size, 1)),
                              ("pha",), float(dt[0]), "preset")  # fmt: skip
    assert fitting.longest_hold(samples, settings.hold_tolerance) >= 8.0
    # the realistic preset's load mode, sqrt(k/M) of its reflected piston, lies in the chirp
    identify = IdentifySettings.load()
    realistic = load_params(REPO / "config" / "actuator_realistic.yaml")
    big_g2 = (realistic.flexure_gain * realistic.hydraulic_gain) ** 2
    mass = realistic.psa_mass + realistic.output_piston_mass * big_g2
    load_mode_hz = np.sqrt(realistic.psa_stiffness / mass) / (2 * np.pi)
    assert 45.0 < load_mode_hz < 55.0
    assert identify.chirp_start_frequency < load_mode_hz / 10
    assert identify.chirp_end_frequency > 1.5 * load_mode_hz
    samples_per_cycle = identify.rate / identify.chirp_end_frequency
    assert samples_per_cycle >= 10
