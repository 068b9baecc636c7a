"""The servo's gains from the model (pure, no rclpy): the linearised loop, its margins, the
design that ``pfh-tune`` writes.

**The plant** the PID sees is the servoed stage's position per metre asked (the servo's
output goes through the inverse static gain and the inverse hysteresis, so the linear part
starts at the effective voltage): the model's linear part from the effective voltage to the
stage (:func:`plant`, a python-control state space: the drive's RC, creep, the load mode, the
stack mode), divided by the inverse's static gain. Sampled with a zero-order hold at the
servo's rate, the voltage computed from sample k acts from k to k+1 and shows at k+1; the loop
adds ``delay_samples`` more samples of computation delay (:class:`TuneSettings`, default none).

**The controller** on the measurement is, in z^-1 with the step T::

    C(z) = N(z) * (k_p + k_i*T/(1 - z^-1) + k_d*(1 - z^-1)/(T_f + T - T_f*z^-1))

with N the mode filter of :mod:`pfh_ros.compensation` at the model's lowest mode (or 1 where
the model has no mode below the Nyquist frequency). :func:`design` picks k_p, k_i and k_d
that make the integral gain (what breaks the stiction and rejects the friction left over)
as large as the stated margins allow: a phase margin of ``phase_margin`` degrees and a gain
margin of ``gain_margin`` dB on the loop L = C*P, and the sensitivity's peak at most
``max_sensitivity``. The motion profile's limits come from the same model: the acceleration at
which the inverse dynamics asks ``profile_fraction`` of the stroke (a/w_n^2), the velocity at
which its damping term does (2*zeta*v/w_n).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import control
import numpy as np
from scipy import optimize

from pfh_ros.compensation import mode_filter_coefficients
from pfh_ros.model.factory import make_model
from pfh_ros.model.names import STAGES
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import ActuatorParams
from pfh_ros.servo import SERVO_SPECS, reachable_stroke, static_gain
from pfh_ros.settings import Settings, param, shared

#: The friction feed-forward's settings, passed from config/tune.yaml to the servo section.
FRICTION_KEYS = ("friction_velocity_band", "friction_adaptation", "friction_error_gain")
#: The optimiser aims this far inside the stated margins (its grid is coarser than the check's).
SLACK_DEG, SLACK_DB, SLACK_SENSITIVITY = 0.5, 0.2, 0.01
#: Starting gains (k_p, k_i, k_d) of the optimiser's runs: today's hand-tuned ones and a
#: stiffer set.
#: How far outside the unit circle a closed-loop pole may be found and the loop still be stable
#: (the rounding of the eigenvalue solver at z = 1).
POLE_TOLERANCE = 1e-9
STARTS = ((0.1, 20.0, 5e-4), (0.5, 300.0, 3e-3))
#: The optimiser's (low, high) of k_p, k_i and k_d: within the servo's ranges.
BOUNDS = ((1e-4, 100.0), (1e-2, 1e5), (1e-7, 1.0))


@dataclass(frozen=True)
class TuneSettings(Settings):
    """pfh-tune's settings (``config/tune.yaml``)."""

    FILE: ClassVar[str] = "tune.yaml"

    phase_margin: float = param("least phase margin of the loop", "deg", minimum=1.0, maximum=89.0)
    gain_margin: float = param("least gain margin of the loop", "dB", minimum=0.5, maximum=40.0)
    max_sensitivity: float = param(
        "largest peak of the sensitivity |1/(1 + L)|", minimum=1.05, maximum=10.0
    )
    delay_samples: int = param(
        "samples of computation delay added to the sampled plant's own one", minimum=0, maximum=10
    )
    mode_filter_damping: float = shared(SERVO_SPECS["mode_filter_damping"])
    derivative_filter_samples: float = param(
        "time constant of the derivative's filter, in samples", minimum=0.0, maximum=100.0
    )
    friction_velocity_band: float = shared(SERVO_SPECS["friction_velocity_band"])
    friction_adaptation: float = shared(SERVO_SPECS["friction_adaptation"])
    friction_error_gain: float = shared(SERVO_SPECS["friction_error_gain"])
    profile_fraction: float = param(
        "share of the stroke the inverse dynamics may ask at the profile's limits",
        minimum=0.0,
        maximum=1.0,
    )


#: The same by name (derived from :class:`TuneSettings`).
TUNE_SPECS = TuneSettings.specs()


def load_tune_settings(path: str | Path | None = None) -> TuneSettings:
    """``config/tune.yaml`` (or ``path``), checked."""
    return TuneSettings.load(path)


def plant(params: ActuatorParams, stage: str) -> control.StateSpace:
    """The continuous linearised plant: the stage's position (m) per metre asked (see the
    module docstring)."""
    index = STAGES.index(stage)
    model = make_model(params)
    gains = params.stage_gains
    if isinstance(model, NonidealModel):
        a, b = model.A, model.B[:, :1]
        row = model.C[2] * gains[2] if index == 2 else model.C[0] * gains[index]
    else:
        a, b, row = model.A, model.B, model.C[0] * gains[index]
    tau = params.drive_resistance * params.psa_capacitance
    if tau > 0.0:  # the stack voltage lags the command through the drive's RC
        n = a.shape[0]
        a = np.block([[a, b], [np.zeros((1, n)), -np.ones((1, 1)) / tau]])
        b = np.vstack([np.zeros((n, 1)), [[1.0 / tau]]])
        row = np.concatenate([row, [0.0]])
    return control.ss(a, b, row[None, :] / static_gain(params, stage), 0.0)


def lowest_mode(params: ActuatorParams) -> tuple[float, float]:
    """The model's lowest oscillating mode (:meth:`~pfh_ros.model.protocol.Model.lowest_mode`)
    as (rad/s, damping ratio); (inf, 0) without one."""
    mode = make_model(params).lowest_mode()
    return (mode.angular_frequency, mode.damping_ratio) if mode else (math.inf, 0.0)


@dataclass(frozen=True)
class Gains:
    """The feedback's gains (``servo.kp``, ``ki``, ``kd``, ``derivative_filter``) and the mode
    filter it runs through (``mode_filter_damping``; 0: none)."""

    kp: float
    ki: float
    kd: float
    derivative_filter: float
    mode_filter_damping: float


def controller(gains: Gains, mode: tuple[float, float], dt: float) -> control.TransferFunction:
    """C(z) of the module docstring (input: the error, output: metres asked)."""
    z = control.tf([1.0, 0.0], [1.0], dt)
    tf = gains.derivative_filter
    c = gains.kp + gains.ki * dt * z / (z - 1.0) + gains.kd * (z - 1.0) / ((tf + dt) * z - tf)
    frequency, damping = mode
    if gains.mode_filter_damping > 0.0 and frequency * dt < math.pi * 0.9:
        b, a = mode_filter_coefficients(frequency, damping, gains.mode_filter_damping, dt)
        c = c * control.tf(b, a, dt)
    return control.minreal(control.tf(c), verbose=False)


def loop(
    params: ActuatorParams, stage: str, gains: Gains, dt: float, delay_samples: int
) -> control.StateSpace:
    """The discrete loop L(z) = C(z)*P(z)*z^-delay (state space, step ``dt``)."""
    sampled = control.c2d(plant(params, stage), dt, "zoh")
    c = control.ss(controller(gains, lowest_mode(params), dt))
    out = control.series(sampled, c)
    if delay_samples:
        out = control.series(control.ss(control.tf([1.0], [1.0] + [0.0] * delay_samples, dt)), out)
    return out


def frequency_grid(dt: float, points: int = 4000) -> np.ndarray:
    """Angular frequencies (rad/s) from 0.01 Hz to just below the Nyquist frequency."""
    return np.geomspace(2 * math.pi * 0.01, 0.999 * math.pi / dt, points)


@dataclass(frozen=True)
class Margins:
    """The loop's gain margin (dB, inf: none), phase margin (deg), their frequencies (Hz) and
    the sensitivity's peak."""

    gain_margin: float
    phase_margin: float
    phase_crossover: float
    gain_crossover: float
    max_sensitivity: float


def margins(loop_: control.LTI, omega: np.ndarray | None = None) -> Margins:
    """python-control's margins of the loop ``loop_`` from its frequency response on ``omega``
    (default :func:`frequency_grid`), and the sensitivity's peak."""
    omega = frequency_grid(loop_.dt) if omega is None else omega
    data = control.frd(loop_, omega)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(data)
    response = data.frdata[0, 0]
    return Margins(
        gain_margin=20 * math.log10(gm) if np.isfinite(gm) else math.inf,
        phase_margin=float(pm),
        phase_crossover=float(wpc) / (2 * math.pi),
        gain_crossover=float(wgc) / (2 * math.pi),
        max_sensitivity=float(np.max(1.0 / np.abs(1.0 + response))),
    )


def closed_loop_stable(loop_: control.LTI) -> bool:
    """Whether the unity-feedback loop around ``loop_`` is stable: no pole outside the unit
    circle. One may sit on it at z = 1: the compliant fluid's model carries the pistons'
    positions and the oil's compression, one more state than its order, and that constant
    offset is a mode no input moves (:data:`POLE_TOLERANCE`)."""
    return bool(np.all(np.abs(control.feedback(loop_, 1).poles()) < 1.0 + POLE_TOLERANCE))


@dataclass(frozen=True)
class Design:
    """What :func:`design` found: the gains, the loop's margins, the motion profile's limits
    (m/s, m/s^2) and the friction feed-forward's settings."""

    gains: Gains
    margins: Margins
    max_velocity: float
    max_acceleration: float
    friction: dict[str, Any]

    def servo_section(self) -> dict[str, Any]:
        """The ``servo`` keys the design sets (the others keep their defaults)."""
        g = self.gains
        return {
            "kp": g.kp,
            "ki": g.ki,
            "kd": g.kd,
            "derivative_filter": g.derivative_filter,
            "mode_filter_damping": g.mode_filter_damping,
            "max_velocity": self.max_velocity,
            "max_acceleration": self.max_acceleration,
            **self.friction,
        }


def design(
    params: ActuatorParams,
    stage: str,
    dt: float,
    settings: TuneSettings,
    v_min: float = 0.0,
    v_max: float = 150.0,
) -> Design:
    """The gains with the largest integral gain that meet the margins of ``settings``
    on the loop at step ``dt``; a ValueError when none does."""
    mode = lowest_mode(params)
    sampled = control.c2d(plant(params, stage), dt, "zoh")
    omega = frequency_grid(dt, 1500)
    delay = np.exp(-1j * omega * dt * settings.delay_samples)
    p = control.frd(sampled, omega).frdata[0, 0] * delay
    filtering = settings.mode_filter_damping if mode[0] * dt < 0.9 * math.pi else 0.0
    tf_ = settings.derivative_filter_samples * dt

    def gains_of(x: np.ndarray) -> Gains:
        kp, ki, kd = np.exp(x)
        return Gains(float(kp), float(ki), float(kd), tf_, filtering)

    def response(g: Gains) -> np.ndarray:
        return control.frd(controller(g, mode, dt), omega).frdata[0, 0] * p

    def violation(g: Gains) -> float:
        lw = response(g)
        m = _frd_margins(lw, omega)
        bad = max(0.0, settings.phase_margin + SLACK_DEG - m[1]) / 10.0
        bad += max(0.0, settings.gain_margin + SLACK_DB - m[0]) / 2.0
        bad += max(0.0, math.log(abs(lw[-1])) + 1.0)  # the loop must roll off by Nyquist
        peak = float(np.max(1 / np.abs(1 + lw)))
        return bad + max(0.0, peak - settings.max_sensitivity * (1.0 - SLACK_SENSITIVITY))

    def cost(x: np.ndarray) -> float:
        g = gains_of(x)
        return -math.log(g.ki) + 100.0 * violation(g)

    best = None
    for start in STARTS:
        found = optimize.minimize(
            cost,
            np.log(start),
            method="Nelder-Mead",
            bounds=np.log(BOUNDS),
            options={"xatol": 1e-4, "maxiter": 800},
        )
        if best is None or found.fun < best.fun:
            best = found
    kp, ki, kd = (float(f"{k:.4g}") for k in np.exp(best.x))
    g = Gains(kp, ki, kd, tf_, filtering)
    loop_ = loop(params, stage, g, dt, settings.delay_samples)
    m = margins(loop_)
    if (
        m.phase_margin < settings.phase_margin
        or m.gain_margin < settings.gain_margin
        or m.max_sensitivity > settings.max_sensitivity
        or not closed_loop_stable(loop_)
    ):
        raise ValueError(
            f"no gains meet the margins: best phase margin {m.phase_margin:.1f} deg, gain "
            f"margin {m.gain_margin:.1f} dB, sensitivity peak {m.max_sensitivity:.2f}"
            + ("" if closed_loop_stable(loop_) else ", closed loop unstable")
        )
    wn, zeta = mode
    stroke = float(np.diff(reachable_stroke(params, stage, v_min, v_max))[0])
    share = settings.profile_fraction * stroke
    sampled_mode = wn * dt < 0.9 * math.pi  # a mode beyond the Nyquist frequency: no profile
    accel = share * wn**2 if sampled_mode else 0.0
    velocity = share * wn / (2 * zeta) if sampled_mode and zeta > 0 else 0.0
    friction = {
        "friction": "coulomb" if params.seal_coulomb_friction > 0.0 else "none",
        **{k: getattr(settings, k) for k in FRICTION_KEYS},
    }
    return Design(g, m, float(f"{velocity:.3g}"), float(f"{accel:.3g}"), friction)


def _frd_margins(response: np.ndarray, omega: np.ndarray) -> tuple[float, float]:
    """(gain margin dB, phase margin deg) of a loop's response on a grid, by interpolation at
    the crossings (the optimiser's fast path; :func:`margins` checks the result)."""
    magnitude = np.abs(response)
    phase = np.unwrap(np.angle(response))
    gm = math.inf
    k = np.nonzero(np.diff(np.sign(np.sin(phase))) != 0)[0]
    for i in k:
        if math.cos(phase[i]) < 0:
            gm = min(gm, -20 * math.log10(max(magnitude[i], 1e-300)))
    pm = math.inf
    for i in np.nonzero(np.diff(np.sign(magnitude - 1.0)) != 0)[0]:
        pm = min(pm, (math.degrees(phase[i]) + 180.0 + 180.0) % 360.0 - 180.0)
    return gm, pm
