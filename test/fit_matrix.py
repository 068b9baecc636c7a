"""A seeded matrix of synthetic recordings for pfh-fit: truths drawn inside the ranges of
MODEL_SPECS about the realistic preset, four kinds of excitation, white and coloured noise,
the seal's friction on and off. The recordings are made by the core simulator (no DDS), short
enough that the whole matrix fits in minutes on two shared cores; test_fit_matrix.py and
bench/bench_fit.py count its misses."""

import math
from dataclasses import dataclass

import numpy as np

from pfh_ros.analysis import fit as fitting
from pfh_ros.config import config_path
from pfh_ros.model.names import STAGES
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import MODEL_SPECS, ActuatorParams, load_params

#: The recordings' rate (Hz): 500 Hz halves the matrix's cost, and the load modes drawn
#: (about 40 to 70 Hz) stay well below its Nyquist frequency.
RATE = 500.0
EXCITATIONS = ("identification", "stepped_sines", "triangle_sweep", "multisine")
#: The noise of each stage as a fraction of its stroke.
NOISE_FRACTION = 2e-4
#: What each truth draws, uniform between the bounds (each inside its MODEL_SPECS range).
DRAWN = {
    "d33": (0.10e-6, 0.17e-6),
    "flexure_gain": (5.0, 8.0),
    "hydraulic_gain": (60.0, 100.0),
    "bouc_wen_alpha": (0.1, 0.5),
    "bouc_wen_beta": (0.005, 0.03),
    "creep_per_decade": (0.005, 0.03),
    "output_piston_mass": (1.0e-3, 3.0e-3),
    "seal_viscous_friction": (0.2, 0.6),
    "seal_coulomb_friction": (0.05, 0.3),
}
#: Within these of the truth (relative) a fitted parameter is a hit.
TOLERANCE = {"seal_coulomb_friction": 0.15}
DEFAULT_TOLERANCE = 0.02


def _raised(amplitude: float, frequency: float, seconds: float) -> np.ndarray:
    return 0.5 * amplitude * (1.0 - np.cos(2 * np.pi * frequency * _time(seconds)))


def _time(seconds: float) -> np.ndarray:
    return np.arange(int(round(seconds * RATE))) / RATE


def _held(volts: float, seconds: float) -> np.ndarray:
    return np.full(int(round(seconds * RATE)), volts)


def excitation(kind: str, seed: int) -> np.ndarray:
    """About 8 s at :data:`RATE` of one of :data:`EXCITATIONS` (V at the stack, 0 ... 150 V,
    from rest, with a hold)."""
    rng = np.random.default_rng(seed)
    if kind == "identification":
        t = _time(2.0)
        parts = [_raised(a, 2.0, 1.0) for a in (30.0, 90.0, 150.0)]
        parts.append(75.0 - 75.0 * np.cos(2 * np.pi * (2.0 + 20.0 * t) * t))
        parts += [_held(100.0, 1.5), _held(20.0, 1.5)]
    elif kind == "stepped_sines":
        parts = []
        for a in (50.0, 100.0, 150.0):
            parts += [_raised(a, 0.7, 1.0 / 0.7), _held(0.0, 1.0)]
        parts.append(_held(60.0, 1.2))
    elif kind == "triangle_sweep":
        t = _time(6.0)
        shape = 1.0 - np.abs(2.0 * (t % 1.0) - 1.0)
        parts = [150.0 * (t / t[-1]) * shape, _held(40.0, 1.5)]
    else:
        t = _time(6.0)
        frequencies = np.geomspace(0.5, 80.0, 16)
        phases = rng.uniform(0, 2 * np.pi, frequencies.size)
        x = np.sum(np.sin(2 * np.pi * frequencies[:, None] * t + phases[:, None]), axis=0)
        x *= np.sin(np.pi * t / t[-1]) ** 2
        # From rest: a half cosine up to the centre first (the fit takes a recording that
        # starts at another voltage as held there before it, not as a step at its start).
        rise = 37.5 * (1.0 - np.cos(np.pi * _time(0.5) / 0.5))
        parts = [rise, 75.0 + 70.0 * x / np.max(np.abs(x)), _held(75.0, 1.5)]
    return np.clip(np.concatenate(parts), 0.0, 150.0)


@dataclass
class Case:
    """One recording of the matrix and what it should give."""

    seed: int
    excitation: str
    coloured: bool
    friction: bool
    truth: ActuatorParams
    samples: fitting.Samples
    base: ActuatorParams

    def identifiable(self) -> list[str]:
        """The parameters the case's data show."""
        names = ["d33", "flexure_gain", "hydraulic_gain", "bouc_wen_alpha", "bouc_wen_beta"]
        names.append("creep_per_decade")
        if self.excitation in ("identification", "multisine"):
            names += ["output_piston_mass", "seal_viscous_friction"]
        if self.friction:
            names.append("seal_coulomb_friction")
        return names


def truth(seed: int, friction: bool) -> ActuatorParams:
    """A truth about the realistic preset (its fluid, leakage and drive), drawn in DRAWN."""
    rng = np.random.default_rng(1000 + seed)
    values = {k: float(rng.uniform(*bounds)) for k, bounds in DRAWN.items()}
    for name, value in values.items():
        MODEL_SPECS[name].check(value, name)
    values["bouc_wen_gamma"] = float(values["bouc_wen_beta"] * rng.uniform(-0.5, 1.0))
    if not friction:
        values["seal_coulomb_friction"] = 0.0
    preset = load_params(config_path("actuator_realistic.yaml"))
    values["output_piston_diameter"] = preset.input_piston_diameter / math.sqrt(
        values["hydraulic_gain"]
    )
    return preset.replace(**values)


def default_base(true: ActuatorParams) -> ActuatorParams:
    """The truth's structure with every fitted value at config/actuator.yaml's (and the starts
    of config/fit.yaml for the effects it has off): the fit's default start."""
    default = load_params()
    keep = ("d33", "flexure_gain", "hydraulic_gain", "output_piston_diameter")
    keep += ("bouc_wen_alpha", "bouc_wen_beta", "bouc_wen_gamma")
    settings = fitting.FitSettings.load()
    return true.replace(
        **{k: getattr(default, k) for k in keep},
        output_piston_mass=settings.start_output_piston_mass,
        seal_viscous_friction=0.0,
        seal_coulomb_friction=0.0,
        creep_per_decade=0.0,
    )


def noise(rows: int, coloured: bool, rng: np.random.Generator) -> np.ndarray:
    """Unit-variance noise ``(rows, 3)``: white, or AR(1) with a correlation of 0.9."""
    e = rng.normal(size=(rows, len(STAGES)))
    if not coloured:
        return e
    out = np.empty_like(e)
    out[0] = e[0]
    for k in range(1, rows):
        out[k] = 0.9 * out[k - 1] + e[k]
    return out * math.sqrt(1.0 - 0.81)


def case_has_friction(seed: int) -> bool:
    """Whether case ``seed`` has the seal's Coulomb friction (on and off by eights)."""
    return (seed // (2 * len(EXCITATIONS))) % 2 == 0


def case(seed: int) -> Case:
    """Case ``seed``: the excitation by seed, then noise colour and friction alternating."""
    kind = EXCITATIONS[seed % len(EXCITATIONS)]
    coloured = (seed // len(EXCITATIONS)) % 2 == 1
    friction = case_has_friction(seed)
    true = truth(seed, friction)
    voltage = excitation(kind, seed)
    model = NonidealModel(true)
    positions = (
        model.discretise(1.0 / RATE).simulate(voltage, model.rest_state(0.0)).stages.position
    )
    rng = np.random.default_rng(seed)
    sigma = NOISE_FRACTION * np.ptp(positions, axis=0)
    measured = positions + noise(voltage.size, coloured, rng) * sigma
    samples = fitting.Samples(
        voltage, np.arange(voltage.size), measured, STAGES, 1.0 / RATE, f"case {seed} ({kind})"
    )
    return Case(seed, kind, coloured, friction, true, samples, default_base(true))


def run(c: Case, settings: dict) -> dict:
    """Fit case ``c`` from the default start; the misses, the verdict and the coverage."""
    result = fitting.fit(c.samples, c.base, "bouc_wen", settings, creep=True, friction=c.friction)
    estimates = {e.name: e for e in result.estimates}
    misses, covered = [], []
    for name in c.identifiable():
        expected = getattr(c.truth, name)
        e = estimates[name]
        limit = TOLERANCE.get(name, DEFAULT_TOLERANCE)
        if not abs(e.value - expected) <= limit * abs(expected):
            misses.append(name)
        if math.isfinite(e.low):
            half = 0.5 * (e.high - e.low)
            covered.append((name, bool(e.low <= expected <= e.high), (e.value - expected) / half))
    gamma = estimates["bouc_wen_gamma"].value
    if not abs(gamma - c.truth.bouc_wen_gamma) <= DEFAULT_TOLERANCE * c.truth.bouc_wen_beta:
        misses.append("bouc_wen_gamma")
    return {
        "case": c.seed,
        "excitation": c.excitation,
        "coloured": c.coloured,
        "friction": c.friction,
        "misses": misses,
        "verdict": result.check["verdict"],
        "covered": covered,
        "seconds": result.seconds,
        "evaluations": result.evaluations,
        "search": result.check["search"],
    }
