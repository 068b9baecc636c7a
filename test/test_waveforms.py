"""The waveform functions and the generator's state machine against values worked out by hand
(or by scipy's independent chirp), with no ROS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from pfh_ros.config import WAVEFORM_NODE, ConfigError, package_parameters
from pfh_ros.waveform.generator import SETTING_NAMES, Generator, GeneratorSettings
from pfh_ros.waveform.shapes import Waveform, load_drive

TWO_PI = 2.0 * math.pi


def base_values() -> dict:
    """The generator's settings from config/waveform.yaml (the node's own keys left out)."""
    values = package_parameters("waveform.yaml", WAVEFORM_NODE)
    return {k: v for k, v in values.items() if k in SETTING_NAMES}


def make(**changes) -> GeneratorSettings:
    return GeneratorSettings.from_mapping({**base_values(), **changes})


def wave(**changes) -> Waveform:
    return make(**changes).waveform


def csv_file(tmp_path, text: str, name: str = "wave.csv") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# --- the default: the paper's Fig. 1b --------------------------------------------------------


def test_default_drive_is_the_papers_generator_and_amplifier():
    generator, gain = load_drive()
    assert (generator.waveform, generator.amplitude_pp, generator.offset, generator.frequency) == (
        "sine",
        15.0,
        7.5,
        1.0,
    )
    assert gain == 10.0
    drive = generator.scaled(gain)
    # 0 ... 150 V at the stack: 75 V at the start, the peak a quarter period later.
    assert drive([0.0, 0.25, 0.5, 0.75]) == pytest.approx([75.0, 150.0, 75.0, 0.0], abs=1e-9)


def test_generator_default_command_spans_0_to_150_v():
    g = Generator(make())
    assert g.start(0.0)
    t = np.arange(0, 1000) / 1000.0
    commands = np.array([g.output(x).command for x in t])
    assert commands.max() == pytest.approx(150.0)
    assert commands.min() == pytest.approx(0.0)
    assert commands == pytest.approx(75.0 + 75.0 * np.sin(TWO_PI * t), abs=1e-9)


# --- every shape at given instants ------------------------------------------------------------

# (changes, [(t, expected generator volts)]), every expected value worked out by hand.
SHAPE_CASES = {
    "sine": (
        dict(waveform="sine", amplitude_pp=4.0, offset=1.0, frequency=2.0, phase_deg=90.0),
        [
            (0.0, 3.0),
            (0.125, 1.0),
            (0.25, -1.0),
            (0.375, 1.0),
            (0.5, 3.0),
            (1.0 / 24, 1.0 + 2.0 * math.cos(math.pi / 6)),
        ],
    ),
    "square": (
        dict(waveform="square", amplitude_pp=2.0, offset=5.0, frequency=1.0, duty_cycle=0.3),
        [(0.0, 6.0), (0.29, 6.0), (0.31, 4.0), (0.99, 4.0), (1.0, 6.0), (1.2, 6.0), (1.5, 4.0)],
    ),
    "triangle": (
        dict(waveform="triangle", amplitude_pp=2.0, offset=0.0, frequency=1.0),
        [
            (0.0, 0.0),
            (0.125, 0.5),
            (0.25, 1.0),
            (0.375, 0.5),
            (0.5, 0.0),
            (0.75, -1.0),
            (0.875, -0.5),
            (1.25, 1.0),
        ],
    ),
    "sawtooth": (
        dict(waveform="sawtooth", amplitude_pp=2.0, offset=0.0, frequency=0.5),
        [(0.0, 0.0), (0.5, 0.5), (0.98, 0.98), (1.0, -1.0), (1.5, -0.5), (2.0, 0.0)],
    ),
    "dc": (
        dict(waveform="dc", amplitude_pp=3.0, offset=2.5),
        [(0.0, 2.5), (0.3, 2.5), (7.0, 2.5)],
    ),
    "step": (
        dict(waveform="step", amplitude_pp=10.0, offset=5.0, step_time=0.5),
        [(0.0, 0.0), (0.499, 0.0), (0.5, 10.0), (3.0, 10.0)],
    ),
    "ramp": (
        dict(waveform="ramp", amplitude_pp=10.0, offset=5.0, step_time=1.0, ramp_time=2.0),
        [(0.0, 0.0), (1.0, 0.0), (1.5, 2.5), (2.0, 5.0), (3.0, 10.0), (9.0, 10.0)],
    ),
}


@pytest.mark.parametrize("kind", sorted(SHAPE_CASES))
def test_shape_values_at_instants(kind):
    changes, points = SHAPE_CASES[kind]
    w = wave(**changes)
    t, expected = np.array(points).T
    assert w(t) == pytest.approx(expected, abs=1e-9)
    # The generator plays the same values, counted from its start.
    g = Generator(make(**changes))
    g.start(10.0)
    assert [g.output(10.0 + x).generator for x in t] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("sweep", ["linear", "logarithmic"])
def test_chirp_follows_scipy_during_the_sweep_then_keeps_the_end_frequency(sweep):
    f0, f1, span = 2.0, 20.0, 1.5
    w = wave(
        waveform="chirp",
        amplitude_pp=2.0,
        offset=0.0,
        chirp_start_frequency=f0,
        chirp_end_frequency=f1,
        chirp_time=span,
        chirp_sweep=sweep,
    )
    t = np.linspace(0.0, span, 3001)
    # scipy's chirp is cos(2*pi*phase + phi): phi = -90 deg makes it the sine we start with.
    assert w(t) == pytest.approx(signal.chirp(t, f0, span, f1, method=sweep, phi=-90.0), abs=1e-6)
    # Afterwards the frequency is f1: zero crossings every 1/(2*f1).
    late = np.linspace(span, span + 1.0, 200001)
    v = w(late)
    crossings = late[1:][np.sign(v[1:]) != np.sign(v[:-1])]
    assert np.diff(crossings) == pytest.approx(1.0 / (2.0 * f1), abs=2e-5)


def test_chirp_without_change_of_frequency_is_a_sine():
    w = wave(
        waveform="chirp",
        amplitude_pp=2.0,
        offset=0.0,
        chirp_start_frequency=3.0,
        chirp_end_frequency=3.0,
        chirp_sweep="logarithmic",
    )
    t = np.linspace(0, 2, 101)
    assert w(t) == pytest.approx(np.sin(TWO_PI * 3.0 * t), abs=1e-9)


def test_file_is_interpolated_and_repeated(tmp_path):
    path = csv_file(
        tmp_path, "# a triangle, 2 s long\ntime_s, voltage_v\n0.0, 1.0\n0.5, 3.0\n\n2.0, 0.0\n"
    )
    w = wave(waveform="file", file_path=path)
    t = np.array([0.0, 0.25, 0.5, 1.0, 1.5, 1.999, 2.0, 2.25, 4.5, 7.0])
    expected = [1.0, 2.0, 3.0, 2.0, 1.0, 0.002, 1.0, 2.0, 3.0, 2.0]
    assert w(t) == pytest.approx(expected, abs=1e-9)
    # phase_deg shifts within the file's period: 90 deg is half a second of 2 s.
    shifted = wave(waveform="file", file_path=path, phase_deg=90.0)
    assert shifted(np.array([0.0, 0.5])) == pytest.approx([3.0, 2.0])


def test_file_cycles_count_the_files_periods(tmp_path):
    path = csv_file(tmp_path, "0.0, 0.0\n0.5, 1.0\n")
    g = Generator(make(waveform="file", file_path=path, cycles=3))
    g.start(0.0)
    assert g.state(1.49) == "running"
    assert g.state(1.5) == "finished"


# --- the generator over time ------------------------------------------------------------------


def test_start_delay_holds_the_first_value_then_plays_from_the_beginning():
    g = Generator(make(start_delay=0.5, phase_deg=90.0))
    assert g.output(0.0).generator == pytest.approx(15.0)  # idle: the value the run starts with
    g.start(2.0)
    assert g.output(2.4).state == "waiting"
    assert g.output(2.4).generator == pytest.approx(15.0)
    for t in (2.5, 2.6, 2.75, 3.1):
        assert g.output(t).generator == pytest.approx(
            7.5 + 7.5 * math.cos(TWO_PI * (t - 2.5)), abs=1e-9
        )


def test_frequency_change_keeps_the_phase_continuous():
    g = Generator(make(frequency=1.0))
    g.start(0.0)
    t_change = 0.3
    before = g.output(t_change - 1e-7).generator
    g.update(make(frequency=3.0), t_change)
    after = g.output(t_change + 1e-7).generator
    assert abs(after - before) < 1e-4  # no jump (slope ~ 140 V/s)
    for t in (0.31, 0.5, 0.77, 2.0):
        expected = 7.5 + 7.5 * math.sin(TWO_PI * (1.0 * t_change + 3.0 * (t - t_change)))
        assert g.output(t).generator == pytest.approx(expected, abs=1e-9)
    # A second change continues from the cycles reached then.
    g.update(make(frequency=0.5), 2.0)
    cycles_at_2 = 0.3 + 3.0 * 1.7
    assert g.output(2.4).generator == pytest.approx(
        7.5 + 7.5 * math.sin(TWO_PI * (cycles_at_2 + 0.5 * 0.4)), abs=1e-9
    )


def test_phase_change_shifts_the_phase():
    g = Generator(make())
    g.start(0.0)
    g.update(make(phase_deg=90.0), 0.1)
    assert g.output(0.1).generator == pytest.approx(7.5 + 7.5 * math.sin(TWO_PI * 0.35))


def test_chirp_settings_change_keeps_the_phase_continuous():
    chirp = dict(
        waveform="chirp",
        amplitude_pp=2.0,
        offset=0.0,
        chirp_start_frequency=1.0,
        chirp_end_frequency=5.0,
        chirp_time=2.0,
        chirp_sweep="linear",
    )
    g = Generator(make(**chirp))
    g.start(0.0)
    before = g.output(1.0).generator
    g.update(make(**{**chirp, "chirp_end_frequency": 9.0}), 1.0)
    assert g.output(1.0).generator == pytest.approx(before, abs=1e-12)
    # From t = 1: the new chirp's phase from 1 s to 1.5 s, added to the 2.0 cycles reached
    # (1*1 + 4*1/(2*2)) by then: f0*t + (f1 - f0)*t^2/(2T) at 1.5 minus at 1.0 for f1 = 9.
    new_advance = (1.0 * 1.5 + 8.0 * 1.5**2 / 4.0) - (1.0 * 1.0 + 8.0 * 1.0 / 4.0)
    assert g.output(1.5).generator == pytest.approx(
        math.sin(TWO_PI * (2.0 + new_advance)), abs=1e-9
    )


def test_amplitude_sweep_levels_and_hold_times():
    levels = [1.5, 6.0, 15.0]
    sweep = make(sweep_amplitudes_pp=levels, sweep_cycles=2, frequency=2.0)
    g = Generator(sweep)
    g.start(1.0)
    # Each level lasts 2 cycles at 2 Hz = 1 s; sample every ms over each second.
    for i, amplitude in enumerate(levels):
        t = 1.0 + i + np.arange(1000) / 1000.0
        out = [g.output(x) for x in t]
        assert all(o.state == "running" for o in out)
        commands = np.array([o.command for o in out])
        assert commands.max() - commands.min() == pytest.approx(10.0 * amplitude, rel=1e-6)
        assert commands.mean() == pytest.approx(75.0, abs=1e-9)
    # The level changes exactly at the boundary: a quarter period after it, the new peak.
    fresh = Generator(sweep)
    fresh.start(1.0)
    assert fresh.output(1.0 + 0.999).generator == pytest.approx(
        7.5 - 0.75 * math.sin(TWO_PI * 0.002), abs=1e-9
    )
    assert fresh.output(1.0 + 1.125).generator == pytest.approx(7.5 + 3.0)
    assert g.output(4.0).state == "finished"
    assert g.output(4.0).generator == pytest.approx(7.5)  # held: the last value, at phase 6 cycles


def test_sweep_boundaries_follow_the_cycles_across_a_frequency_change():
    g = Generator(make(sweep_amplitudes_pp=[2.0, 4.0], sweep_cycles=1, frequency=1.0))
    g.start(0.0)
    g.update(make(sweep_amplitudes_pp=[2.0, 4.0], sweep_cycles=1, frequency=4.0), 0.5)
    # 0.5 cycles by t = 0.5, then 4 Hz: cycle 1 ends at 0.625, the sweep at 0.875.
    assert g.output(0.6).generator == pytest.approx(7.5 + 1.0 * math.sin(TWO_PI * (0.5 + 4 * 0.1)))
    assert g.output(0.7).generator == pytest.approx(7.5 + 2.0 * math.sin(TWO_PI * (0.5 + 4 * 0.2)))
    assert g.output(0.874).state == "running"
    assert g.output(0.876).state == "finished"


@pytest.mark.parametrize("after, expected", [("hold", 15.0), ("offset", 7.5), ("zero", 0.0)])
def test_cycles_end_the_run_and_after_says_what_follows(after, expected):
    # 3 cycles at 2 Hz from phase 90 deg end at 1.5 s on the peak (15 V).
    g = Generator(make(cycles=3, frequency=2.0, phase_deg=90.0, after=after))
    g.start(0.0)
    assert g.output(1.499).state == "running"
    end = g.output(1.5)
    assert end.state == "finished"
    assert end.generator == pytest.approx(expected)
    assert g.output(100.0).generator == pytest.approx(expected)
    assert end.command == pytest.approx(10.0 * expected)


def test_duration_ends_the_run_holding_the_value_at_its_end():
    g = Generator(make(duration=0.3, start_delay=0.2))
    g.start(0.0)
    assert g.output(0.49).state == "running"
    end = g.output(0.6)
    assert end.state == "finished"
    assert end.generator == pytest.approx(7.5 + 7.5 * math.sin(TWO_PI * 0.3))


def test_duration_ends_a_step():
    g = Generator(
        make(
            waveform="step",
            amplitude_pp=10.0,
            offset=5.0,
            step_time=0.1,
            duration=0.2,
            after="zero",
        )
    )
    g.start(0.0)
    assert g.output(0.15).generator == 10.0
    assert g.output(0.2).generator == 0.0


def test_stop_holds_the_value_then_start_plays_again_from_the_beginning():
    g = Generator(make())
    assert not g.stop(0.0)  # not running
    g.start(0.0)
    assert not g.start(0.1)  # already running
    assert g.stop(0.125)
    held = 7.5 + 7.5 * math.sin(TWO_PI * 0.125)
    assert g.output(0.5).generator == pytest.approx(held)
    assert g.output(0.5).state == "finished"
    g.start(1.0)
    assert g.output(1.25).generator == pytest.approx(15.0)


def test_command_is_gain_times_output_clamped_to_the_range():
    g = Generator(make(amplitude_pp=20.0, out_min=-10.0, out_max=120.0))
    g.start(0.0)
    assert g.output(0.25).command == 120.0  # 175 V asked
    assert g.output(0.75).command == -10.0  # -25 V asked
    assert g.output(0.25).generator == pytest.approx(17.5)  # the generator itself is not clamped
    assert g.output(7.0 / 12).command == pytest.approx(75.0 - 100.0 * 0.5)


def test_update_while_waiting_takes_the_new_delay():
    g = Generator(make(start_delay=5.0))
    g.start(0.0)
    g.update(make(start_delay=1.0), 0.5)
    assert g.output(1.25).generator == pytest.approx(15.0)


# --- bad input: refused with the field and the allowed range ---------------------------------

BAD = [
    (dict(frequency=0.0), "frequency", "must be > 0.0 Hz"),
    (dict(frequency=-1.0), "frequency", "must be > 0.0 Hz"),
    (dict(frequency=1), "frequency", "write 1.0"),
    (dict(duty_cycle=0.0), "duty_cycle", "> 0.0 and < 1.0"),
    (dict(duty_cycle=1.0), "duty_cycle", "> 0.0 and < 1.0"),
    (dict(duty_cycle=1.5), "duty_cycle", "> 0.0 and < 1.0"),
    (dict(amplitude_pp=-1.0), "amplitude_pp", ">= 0.0 V"),
    (
        dict(waveform="cosine"),
        "waveform",
        "one of sine, square, triangle, sawtooth, dc, step, ramp, chirp, file",
    ),
    (dict(chirp_sweep="quadratic"), "chirp_sweep", "one of linear, logarithmic"),
    (dict(chirp_time=0.0), "chirp_time", "> 0.0 s"),
    (dict(ramp_time=-1.0), "ramp_time", "> 0.0 s"),
    (dict(step_time=-0.1), "step_time", ">= 0.0 s"),
    (dict(offset=float("nan")), "offset", "not a finite number"),
    (dict(waveform="file"), "file_path", "required with waveform 'file'"),
    (dict(out_min=150.0), "out_max", "out_min < out_max"),
    (dict(out_min=0.0, out_max=-5.0), "out_max", "out_min < out_max"),
    (dict(amplifier_gain=0.0), "amplifier_gain", "> 0.0 V/V"),
    (dict(start_delay=-1.0), "start_delay", ">= 0.0 s"),
    (dict(cycles=-1), "cycles", ">= 0"),
    (dict(cycles=2.0), "cycles", "expected a int"),
    (dict(duration=-2.0), "duration", ">= 0.0 s"),
    (dict(after="ground"), "after", "one of hold, offset, zero"),
    (dict(cycles=2, duration=1.0), "duration", "cannot be combined with cycles = 2"),
    (dict(duration=1.0, sweep_cycles=1), "sweep_cycles", "cannot be combined with duration = 1.0"),
    (dict(waveform="step", cycles=2), "cycles", "waveform 'step' has no cycles"),
    (dict(waveform="dc", sweep_cycles=2), "sweep_cycles", "not of waveform 'dc'"),
    (dict(sweep_amplitudes_pp=[1.0, -2.0]), "sweep_amplitudes_pp[1]", ">= 0.0 V"),
    (dict(sweep_amplitudes_pp=[1.0, 2]), "sweep_amplitudes_pp[1]", "write 2.0"),
    (dict(sweep_amplitudes_pp=[]), "sweep_amplitudes_pp", "at least one"),
    (dict(sweep_amplitudes_pp="1.0"), "sweep_amplitudes_pp", "not a list"),
    (dict(sweep_cycles=-1), "sweep_cycles", ">= 0"),
    (dict(colour="red"), "colour", "unknown parameter"),
]


@pytest.mark.parametrize(
    "changes, key, words", BAD, ids=[f"{k}={list(c.values())[-1]!r}" for c, k, _ in BAD]
)
def test_bad_settings_are_refused_naming_the_field_and_range(changes, key, words):
    with pytest.raises(ConfigError) as info:
        make(**changes)
    assert info.value.key == key
    assert words in str(info.value)


@pytest.mark.parametrize(
    "text, words",
    [
        ("time_s, voltage_v\n0.0, 1.0\nzero, 2.0\n", "line 3: expected two finite numbers"),
        ("0.0, 1.0\n1.0\n", "line 2: expected two finite numbers"),
        ("0.0, 1.0, 3.0\n1.0, 2.0\n", "line 1"),
        ("0.0, 1.0\n0.5, nan\n", "line 2"),
        ("0.0, 1.0\n0.5, 2.0\n0.5, 3.0\n", "line 3: time 0.5 s does not follow 0.5 s"),
        ("0.0, 1.0\n", "1 data row(s), at least 2 needed"),
        ("", "0 data row(s)"),
    ],
)
def test_malformed_csv_is_refused_naming_the_line(tmp_path, text, words):
    path = csv_file(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        make(waveform="file", file_path=path)
    assert info.value.key == "file_path"
    assert path in str(info.value) and words in str(info.value)


def test_missing_csv_is_refused(tmp_path):
    path = str(tmp_path / "absent.csv")
    with pytest.raises(ConfigError) as info:
        make(waveform="file", file_path=path)
    assert info.value.key == "file_path"
    assert f"{path}: cannot read: No such file or directory" in str(info.value)


def test_file_cannot_be_folded_into_an_amplifier_gain(tmp_path):
    w = wave(waveform="file", file_path=csv_file(tmp_path, "0, 1\n1, 2\n"))
    with pytest.raises(ConfigError, match="waveform: 'file' plays the CSV's voltages"):
        w.scaled(10.0)
