"""pfh-fit says when it did not find the answer: the noise estimated from the recording, the
verdict, intervals that cover the truth with correlated noise, parameters determined only where
the drive has content, and one-line refusals of recordings it cannot fit."""

import json

import numpy as np
import pytest
from recordings import RATE, write_recording
from support import run_tool
from test_fit import identification_drive, simulate

from pfh_ros.analysis.fit import diagnosis
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import load_params


def ar1(n, phi, rng):
    """AR(1) noise of unit variance."""
    e = rng.normal(size=n) * np.sqrt(1.0 - phi**2)
    out = np.empty(n)
    out[0] = rng.normal()
    for k in range(1, n):
        out[k] = phi * out[k - 1] + e[k]
    return out


def test_the_correlation_factor_is_the_long_run_variance_ratio():
    """AR(1) with coefficient phi: (1 + phi) / (1 - phi), 1 for white noise."""
    rng = np.random.default_rng(3)
    assert diagnosis.correlation_factor(rng.normal(size=20000)) == pytest.approx(1.0, abs=0.1)
    for phi in (0.5, 0.9):
        expected = (1 + phi) / (1 - phi)
        factor = diagnosis.correlation_factor(ar1(50000, phi, rng))
        assert factor == pytest.approx(expected, rel=0.25), phi


def test_the_noise_is_estimated_from_the_holds_under_a_drifting_signal():
    """Holds of a drive whose response creeps (a logarithm of time, as the model's creep):
    the estimate is the noise added, white or coloured, and about its correlation factor."""
    rng = np.random.default_rng(4)
    voltage = np.concatenate([np.linspace(0, 100, 500), np.full(2000, 100.0),
                              np.linspace(100, 20, 500), np.full(1500, 20.0)])  # fmt: skip
    t = np.arange(voltage.size) / RATE
    signal = 1e-5 * voltage * (1 + 0.02 * np.log10(1 + t))
    for phi, sigma in ((0.0, 1e-8), (0.9, 3e-8)):
        noise = ar1(voltage.size, phi, rng) * sigma
        measured = (signal + noise)[:, None]
        found = diagnosis.estimate_noise(
            voltage, np.arange(voltage.size), measured, 1.0 / RATE, 1e-3, 0.5
        )
        assert found.method == "holds"
        assert found.sigma[0] == pytest.approx(sigma, rel=0.2), phi
        # a hold's second half with its drift removed is short: the correlation seen within
        # a factor of 2 of the long-run one
        expected = (1 + phi) / (1 - phi)
        assert expected / 2 <= found.correlation[0] <= 1.5 * expected, phi


def test_the_noise_correlation_is_seen_on_short_holds():
    """Two holds of 1.5 s at 500 Hz (second halves of 375 samples, the drift removed), as the
    matrix's recordings have, 40 seeded draws: the correlation factor of AR(1) noise within a
    factor of 2.2 of (1 + phi) / (1 - phi) in every draw (a false alarm needs the residual's
    factor 3 times the noise's), the median within 35 %; the noise's sigma within 30 %, its
    median within 5 %. The longest hold's own factor alone comes out about half the truth."""
    rate = 500.0
    voltage = np.concatenate([np.linspace(0, 100, 1000), np.full(750, 100.0),
                              np.linspace(100, 20, 1000), np.full(750, 20.0)])  # fmt: skip
    t = np.arange(voltage.size) / rate
    signal = 1e-5 * voltage * (1 + 0.02 * np.log10(1 + t))
    rng = np.random.default_rng(6)
    for phi in (0.0, 0.9):
        expected = (1 + phi) / (1 - phi)
        factors, sigmas = [], []
        for _ in range(40):
            measured = (signal + ar1(voltage.size, phi, rng) * 3e-8)[:, None]
            found = diagnosis.estimate_noise(
                voltage, np.arange(voltage.size), measured, 1.0 / rate, 1e-3, 0.5
            )
            factors.append(found.correlation[0] / expected)
            sigmas.append(found.sigma[0] / 3e-8)
        assert 1 / 2.2 <= min(factors) and max(factors) <= 2.2, phi
        assert 0.65 <= np.median(factors) <= 1.35, phi
        assert 0.7 <= min(sigmas) and max(sigmas) <= 1.3, phi
        assert np.median(sigmas) == pytest.approx(1.0, abs=0.05), phi


def test_block_intervals_cover_the_truth_when_the_noise_is_correlated():
    """A straight line fitted through AR(1) noise, 300 times: the classical interval
    (s^2 (J^T J)^-1) covers the true slope far less than 95 % of the time, the blocks' about
    95 %."""
    rng = np.random.default_rng(5)
    n = 2000
    x = np.linspace(-1, 1, n)
    jac = np.column_stack([np.ones(n), x])
    hits = {"classical": 0, "blocks": 0}
    from scipy import stats

    trials = 300
    for _ in range(trials):
        y = 0.3 * x + ar1(n, 0.95, rng)
        coef, *_ = np.linalg.lstsq(jac, y, rcond=None)
        residual = (y - jac @ coef)[:, None]
        classical = np.linalg.inv(jac.T @ jac) * (residual[:, 0] @ residual[:, 0]) / (n - 2)
        cov, dof = diagnosis.block_covariance(jac, residual, diagnosis.block_length(residual))
        for name, c, d in (("classical", classical, n - 2), ("blocks", cov, dof)):
            half = stats.t.ppf(0.975, d) * np.sqrt(c[1, 1])
            hits[name] += abs(coef[1] - 0.3) <= half
    assert hits["classical"] / trials < 0.6
    assert 0.9 <= hits["blocks"] / trials <= 0.99


def test_the_covariance_keeps_small_sensitivities_and_marks_what_the_data_do_not_show():
    """White noise, a constant and a slope whose columns differ by 1e12 in scale: the variances
    are the analytic sigma^2 / sum(c^2) (an unscaled pseudo-inverse dropped the small one as if
    known exactly); a column of zeros, or one that repeats another, has a NaN variance."""
    rng = np.random.default_rng(8)
    n = 2000
    x = np.linspace(-1, 1, n)
    residual = rng.normal(size=(n, 1))
    sigma2 = residual[:, 0] @ residual[:, 0] / (n - 2)
    jac = np.column_stack([np.full(n, 1e6), 1e-6 * x])
    cov, _ = diagnosis.block_covariance(jac, residual, 1)
    expected = sigma2 / np.array([n * 1e12, (x @ x) * 1e-12])
    np.testing.assert_allclose(np.diag(cov), expected, rtol=0.2)
    for extra in (np.zeros(n), 2.0 * x):
        cov, _ = diagnosis.block_covariance(np.column_stack([np.ones(n), x, extra]), residual, 5)
        variance = np.diag(cov)
        assert np.isfinite(variance[0]) and np.isnan(variance[2])


def test_reversals_and_band_content_are_read_from_the_drive():
    t = np.arange(7000) / RATE
    sine = 75 + 75 * np.sin(2 * np.pi * t)
    assert diagnosis.reversals(sine, 15.0) == 14  # 7 crests, 7 troughs
    assert diagnosis.reversals(np.linspace(0, 150, 1000), 15.0) == 0
    assert diagnosis.band_fraction(sine, 1 / RATE, 17.0, 150.0) < 1e-6
    tone = 75 + 10 * np.sin(2 * np.pi * 50 * t)
    assert diagnosis.band_fraction(tone, 1 / RATE, 40.0, 60.0) > 0.99


def pfh_fit(*args):
    return run_tool("pfh-fit", *map(str, args))


def test_a_sensor_wired_with_the_wrong_sign_is_a_failed_fit(tmp_path, typestore):
    true = load_params().replace(hysteresis_model="bouc_wen")
    voltage = identification_drive()
    positions = simulate(true, voltage)
    positions[:, 2] *= -1.0
    write_recording(tmp_path / "rec", typestore, voltage, positions)
    out = pfh_fit(tmp_path / "rec", "--out", tmp_path / "never.yaml")
    assert out.returncode == 3, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert "the fit failed: the residual is" in out.stderr and "% of the stroke" in out.stderr
    assert not (tmp_path / "never.yaml").exists()


def test_a_model_that_misses_the_hysteresis_is_not_trusted_and_strict_exits_3(tmp_path, typestore):
    """The linear model on a hysteretic recording with noise: the residual is many times the
    noise the holds show; the verdict says so, the intervals are marked, --strict exits 3."""
    true = load_params().replace(
        hysteresis_model="bouc_wen", bouc_wen_alpha=0.25, bouc_wen_beta=0.012,
        bouc_wen_gamma=0.006, output_piston_mass=1.5e-3, seal_viscous_friction=0.3,
    )  # fmt: skip
    voltage = identification_drive()
    positions = simulate(true, voltage)
    sigma = np.array([20e-9, 100e-9, 10e-6])
    positions += np.random.default_rng(1).normal(size=positions.shape) * sigma
    write_recording(tmp_path / "rec", typestore, voltage, positions)
    out = pfh_fit(tmp_path / "rec", "--model", "linear", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["verdict"] == "unreliable" and not report["intervals_reliable"]
    assert "times the sensor's noise" in report["reason"]
    assert report["noise_method"] == "holds"
    for stage, s in zip(("psa", "apa", "pha"), sigma, strict=True):
        assert report["noise_m"][stage] == pytest.approx(s, rel=0.2), stage
    assert max(report["residual_to_noise"].values()) > 5
    assert all(not p["determined"] for p in report["parameters"])
    strict = pfh_fit(tmp_path / "rec", "--model", "linear", "--strict", "--out",
                     tmp_path / "never.yaml")  # fmt: skip
    assert strict.returncode == 3
    assert "verdict: unreliable" in strict.stdout
    assert strict.stderr.count("\n") == 1 and "--strict" in strict.stderr
    assert not (tmp_path / "never.yaml").exists()
    good = pfh_fit(tmp_path / "rec", "--strict", "--json")
    assert good.returncode == 0, good.stderr
    good = json.loads(good.stdout)
    assert good["verdict"] == "ok", good["reason"]
    assert max(good["residual_to_noise"].values()) < 1.2


def test_the_paper_model_under_a_1_hz_sine_does_not_determine_the_load_mode(tmp_path, typestore):
    """No output mass at all, a drive without content near any load mode: the mass and the
    viscous friction are left as configured, however tight the Jacobian's intervals."""
    t = np.arange(5000) / RATE
    voltage = 75 - 75 * np.cos(2 * np.pi * t)
    write_recording(tmp_path / "rec", typestore, voltage, simulate(load_params(), voltage))
    out = pfh_fit(tmp_path / "rec", "--model", "linear", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    found = {p["name"]: p for p in report["parameters"]}
    for name in ("output_piston_mass", "seal_viscous_friction"):
        assert not found[name]["determined"], name
        assert "left as configured" in found[name]["note"], found[name]
    assert found["output_piston_mass"]["value"] == 0.0
    assert found["d33"]["determined"]
    assert found["d33"]["value"] == pytest.approx(load_params().d33, rel=1e-6)


def test_a_load_mode_above_the_nyquist_frequency_is_not_determined(tmp_path, typestore):
    """A light output piston puts the load mode at 610 Hz, above the 500 Hz Nyquist
    frequency of a 1 kHz recording."""
    base = load_params()
    big_g2 = (base.flexure_gain * base.hydraulic_gain) ** 2
    mass = (base.psa_stiffness / (2 * np.pi * 610.0) ** 2 - base.psa_mass) / big_g2
    true = base.replace(output_piston_mass=float(mass), seal_viscous_friction=0.05)
    mode = NonidealModel(true).lowest_mode()
    assert mode.frequency == pytest.approx(610.0, rel=0.01)
    voltage = identification_drive()
    write_recording(tmp_path / "rec", typestore, voltage, simulate(true, voltage))
    out = pfh_fit(tmp_path / "rec", "--model", "linear", "--json")
    assert out.returncode == 0, out.stderr
    found = {p["name"]: p for p in json.loads(out.stdout)["parameters"]}
    assert not found["output_piston_mass"]["determined"]
    assert "Nyquist" in found["output_piston_mass"]["note"], found["output_piston_mass"]


@pytest.mark.parametrize(
    "case, words",
    [
        ("nan position", "displacement samples are not finite numbers (the first, nan, at 0.5 s)"),
        ("inf voltage", "voltage samples are not finite numbers (the first, inf, at 0.7 s)"),
        ("zero positions", "the displacement of psa, apa, pha does not change (constant at 0 m)"),
        ("stamps back", "sample 1000 is stamped -0.5 ms after the one before it (-0.5 steps"),
    ],
)
def test_a_recording_that_cannot_be_fitted_is_one_line(tmp_path, typestore, case, words):
    voltage = identification_drive(hold=False)
    positions = simulate(load_params(), voltage)
    stamps = None
    if case == "nan position":
        positions[500, 1] = np.nan
    elif case == "inf voltage":
        voltage = voltage.copy()
        voltage[700] = np.inf
    elif case == "zero positions":
        positions[:] = 0.0
    else:
        stamps = np.arange(voltage.size) / RATE
        stamps[1000] = stamps[999] - 0.5e-3
    write_recording(tmp_path / "rec", typestore, voltage, positions, stamps=stamps)
    out = pfh_fit(tmp_path / "rec", "--out", tmp_path / "never.yaml")
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert words in out.stderr, out.stderr
    assert not (tmp_path / "never.yaml").exists()


def test_a_topic_recorded_with_two_types_is_one_line(tmp_path, typestore):
    """A bare .mcap whose /stage_displacements has a JointState channel and a Float64 one."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    voltage = identification_drive(hold=False)[:1000]
    write_recording(tmp_path / "rec", typestore, voltage, simulate(load_params(), voltage))
    source = next((tmp_path / "rec").glob("*.mcap"))
    target = tmp_path / "mixed.mcap"
    with source.open("rb") as f_in, target.open("wb") as f_out:
        reader = make_reader(f_in)
        summary = reader.get_summary()
        writer = Writer(f_out)
        writer.start(profile="ros2", library="test")
        schemas = {s.id: writer.register_schema(s.name, s.encoding, s.data)
                   for s in summary.schemas.values()}  # fmt: skip
        channels = {c.id: writer.register_channel(c.topic, c.message_encoding,
                                                  schemas[c.schema_id], c.metadata)
                    for c in summary.channels.values()}  # fmt: skip
        float64 = next(schemas[s.id] for s in summary.schemas.values() if "Float64" in s.name)
        extra = writer.register_channel("/stage_displacements", "cdr", float64)
        for _, channel, message in reader.iter_messages():
            writer.add_message(channels[channel.id], message.log_time, message.data,
                               message.publish_time)  # fmt: skip
            if channel.topic == "/applied_voltage":
                writer.add_message(extra, message.log_time, message.data, message.publish_time)
        writer.finish()
    out = pfh_fit(target)
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert "'/stage_displacements' is recorded with 2 types" in out.stderr, out.stderr


def test_a_skew_between_voltage_and_displacement_is_not_trusted():
    """Each sample of skew moved the fitted mass with tight, non-overlapping intervals; now
    the residual shows the skew against the noise of the holds: not trusted, the mass not
    determined. Without skew the mass's interval holds the truth."""
    from test_fit import truth

    from pfh_ros.analysis import fit as fitting

    true = truth(hysteresis_model="none")
    voltage = identification_drive()
    sigma = np.array([20e-9, 100e-9, 10e-6])
    rng = np.random.default_rng(1)
    positions = simulate(true, voltage) + rng.normal(size=(voltage.size, 3)) * sigma
    settings = fitting.FitSettings.load().replace(starts=1, workers=1)
    for skew in (0, 1, 2):
        late = np.concatenate([np.full(skew, voltage[0]), voltage[: voltage.size - skew]])
        samples = fitting.Samples(late, np.arange(voltage.size), positions,
                                  ("psa", "apa", "pha"), 1.0 / RATE, f"skew {skew}")  # fmt: skip
        result = fitting.fit(samples, load_params(), "linear", settings)
        mass = {e.name: e for e in result.estimates}["output_piston_mass"]
        if skew == 0:
            assert result.check["verdict"] == "ok", result.check["reason"]
            assert mass.determined and mass.low <= true.output_piston_mass <= mass.high
        else:
            assert result.check["verdict"] == "unreliable", skew
            assert "times the sensor's noise" in result.check["reason"]
            assert not mass.determined and "not reliable" in mass.note


def test_an_output_mass_lighter_than_the_recording_shows_is_reported_as_simulated():
    """With the seal's friction the output mass simulated has a floor: its load mode, undamped,
    at the Nyquist frequency. Configured and true at a mode of 1.5 kHz, the mass is not
    determined, and what is reported is what the fit's prediction simulated: the floor, said
    in the note (before, the configured mass was reported and the floor simulated)."""
    from pfh_ros.analysis import fit as fitting
    from pfh_ros.analysis.fit.problem import predict
    from pfh_ros.config import config_path

    preset = load_params(config_path("actuator_realistic.yaml")).replace(hysteresis_model="none")
    light = NonidealModel(preset).output_mass_at(1500.0) - preset.load_mass
    true = preset.replace(output_piston_mass=light)
    voltage = identification_drive()
    rng = np.random.default_rng(2)
    positions = simulate(true, voltage) + rng.normal(size=(voltage.size, 3)) * 1e-9
    samples = fitting.Samples(voltage, np.arange(voltage.size), positions,
                              ("psa", "apa", "pha"), 1.0 / RATE, "light")  # fmt: skip
    settings = fitting.FitSettings.load().replace(starts=1, workers=1)
    result = fitting.fit(samples, true, "linear", settings, friction=True)
    mass = {e.name: e for e in result.estimates}["output_piston_mass"]
    assert not mass.determined, mass
    assert mass.value == result.params.output_piston_mass > 5 * light
    assert "simulated at the lightest the recording shows" in mass.note, mass.note
    offsets = np.array([result.offsets[s] for s in samples.stages])
    simulated = predict(result.params, samples, settings.hold, settings.prehistory) + offsets
    np.testing.assert_allclose(simulated, result.prediction, rtol=0, atol=1e-15)
