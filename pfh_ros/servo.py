"""Servo mode: the actuator as a closed-loop positioner (pure, no rclpy).

:class:`Servo` closes a loop on one stage's position (``servo.stage``): a PID with the
derivative on the measurement through a first-order filter and anti-windup, plus a
feed-forward of the reference through the inverse of the configured model, its static gain
and, where a hysteresis model is on, the hysteresis (:mod:`pfh_ros.model.nonideal.inverse`).
Everything is computed in metres of the servoed stage: the controller's output ``w`` is the
position it asks the plant for, turned into the drive voltage by the inverse model, so the
gains are the same for every stage. Per sample ``k`` (step
``dt``), with the measurement ``y``, the reference ``r`` and the reference of the next sample
``r+``::

    e = r - y
    D = (T_f*D - k_d*(y - y_prev)) / (T_f + dt)              derivative on the measurement
    I = I + k_i*dt*e                                         (not while saturated deeper)
    w = F + f + N(z)*(k_p*e + I + D),   F = r+ + (k_d + 2*zeta/w_n)*v+ + a+/w_n^2
    f = c*F_c*tanh((v+ + l*e)/v_b)                           (the seal's friction)
    V = slew(clamp(H^-1(w / K), v_min, v_max))               K: static gain (m/V)

The voltage applied over the step comes from the sample's measurement and shows at the next
sample, so the feed-forward takes the reference one sample ahead; the derivative acts on the
measurement (no kick when the target steps), and its share of the reference, ``k_d`` times the
reference's velocity ``v+``, is fed forward. With ``inverse_dynamics`` the feed-forward also
inverts the model's lowest mode (natural frequency ``w_n``, damping ratio ``zeta``): without
it, a drive of the realistic preset rings at its 50 Hz output mode. Anti-windup ``conditional``
stops the integrator while the output is limited and the error drives it further into the
limit, or while the rest of the output (feed-forward, P, D) is beyond the limit by itself (a
fast reference's feed-forward: integrating the error then only winds up). With
``friction: coulomb`` the seal's Coulomb friction ``F_c`` is fed forward, ``c``
the stage's compliance to a force on the output piston, ``v_b`` the small-velocity band, ``l``
(``friction_error_gain``) the error's share that pushes a stage stuck at rest toward its
target, and the shift learnt from the error along the motion with ``friction_adaptation``
(:class:`~pfh_ros.compensation.CoulombFeedforward`); with ``mode_filter_damping`` > 0 the
feedback passes the mode filter N at the model's lowest mode
(:func:`~pfh_ros.compensation.mode_filter`). Switching on is bumpless: :meth:`Servo.start`
sets the integrator so that the first output is the voltage applied then.

:class:`ServoController` adds what the device needs around it: the reference (a
:class:`~pfh_ros.trajectory.MotionProfile` toward a position target or a
:class:`~pfh_ros.trajectory.InterpolatedTrajectory`), targets clamped to the reachable
stroke, and counters.
The settings are :class:`ServoSettings` (ROS parameters ``servo.*``), their defaults in
``config/actuator.yaml`` (designed by ``pfh-tune`` on the paper's model) and
``config/actuator_realistic.yaml`` (by ``pfh-tune`` on the realistic preset).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfh_ros.compensation import FRICTIONS, Biquad, CoulombFeedforward, mode_filter
from pfh_ros.config import ACTUATOR_NODE, ConfigError, node_parameters
from pfh_ros.drive.outcome import Outcome
from pfh_ros.model.factory import make_model
from pfh_ros.model.names import STAGES
from pfh_ros.model.nonideal.inverse import Compensator, NoHysteresis, compensator
from pfh_ros.model.params import ActuatorParams
from pfh_ros.settings import Settings, param
from pfh_ros.trajectory import InterpolatedTrajectory, MotionProfile, Reference, TrajectoryPoint

SECTION = "servo"
PREFIX = SECTION + "."
FEEDFORWARDS: tuple[str, ...] = ("none", "static", "hysteresis")
ANTI_WINDUPS: tuple[str, ...] = ("conditional", "none")


@dataclass(frozen=True)
class ServoSettings(Settings):
    """The servo's settings (ROS parameters ``servo.*``), validated."""

    enabled: bool = param("servo mode at start: the target is a position, not a voltage")
    stage: str = param("the stage whose position is servoed", choices=STAGES)
    kp: float = param(
        "proportional gain: metres asked of the plant per metre of error",
        minimum=0.0,
        maximum=100.0,
    )
    ki: float = param(
        "integral gain: metres per second asked per metre of error",
        "1/s",
        minimum=0.0,
        maximum=100000.0,
    )
    kd: float = param(
        "derivative gain on the measurement: metres asked per metre/second",
        "s",
        minimum=0.0,
        maximum=1.0,
    )
    derivative_filter: float = param(
        "time constant of the derivative's first-order filter", "s", minimum=0.0, maximum=1.0
    )
    anti_windup: str = param(
        "conditional: the integrator stops while the output is limited and the error "
        "drives it further; none: a plain integrator",
        choices=ANTI_WINDUPS,
    )
    feedforward: str = param(
        "none: feedback only; static: the reference through the inverse static gain; "
        "hysteresis: and through the inverse hysteresis where a hysteresis model is on",
        choices=FEEDFORWARDS,
    )
    inverse_dynamics: bool = param(
        "the feed-forward also inverts the model's lowest mode (velocity and acceleration "
        "of the reference)"
    )
    max_velocity: float = param(
        "velocity limit of the motion profile toward a position target; 0 = none",
        "m/s",
        minimum=0.0,
        maximum=1000.0,
    )
    max_acceleration: float = param(
        "acceleration limit of the motion profile; 0 = none (both 0: a step)",
        "m/s^2",
        minimum=0.0,
        maximum=1.0e6,
    )
    friction: str = param(
        "none: no friction compensation; coulomb: the seal's Coulomb friction fed forward "
        "along the reference's velocity (where the model has it)",
        choices=FRICTIONS,
    )
    friction_velocity_band: float = param(
        "small-velocity band of the friction feed-forward's smooth sign",
        "m/s",
        minimum=1e-9,
        maximum=10.0,
    )
    friction_adaptation: float = param(
        "rate at which the friction feed-forward learns the friction from the error along the "
        "motion; 0 = as configured",
        "1/s",
        minimum=0.0,
        maximum=10000.0,
    )
    friction_error_gain: float = param(
        "the tracking error times this is added to the reference's velocity in the friction "
        "feed-forward's sign: at rest it pushes toward the target",
        "1/s",
        minimum=0.0,
        maximum=100000.0,
    )
    mode_filter_damping: float = param(
        "damping ratio of the mode filter's poles at the model's lowest mode, on the feedback; "
        "0 = no filter",
        minimum=0.0,
        maximum=2.0,
    )
    allow_nonzero_velocity_at_trajectory_end: bool = param(
        "joint_trajectory_controller's rule: take a trajectory whose last point moves "
        "(false: it is refused)"
    )
    interpolate_from_desired_state: bool = param(
        "joint_trajectory_controller's rule: a trajectory starts from the reference "
        "(false: from the measured position and velocity)"
    )
    max_trajectory_points: int = param(
        "the most points a joint_trajectory may have; a longer one is refused unread",
        minimum=1,
        maximum=1_000_000,
    )

    @property
    def stage_index(self) -> int:
        """Index of the servoed stage in :data:`~pfh_ros.model.names.STAGES`."""
        return STAGES.index(self.stage)


#: The servo's settings by name (derived from :class:`ServoSettings`).
SERVO_SPECS = ServoSettings.specs()


def static_gain(params: ActuatorParams, stage: str) -> float:
    """The stage's displacement per effective stack volt at rest (m/V), the model's
    :meth:`~pfh_ros.model.protocol.Model.static_gains`: the inverse of the feed-forward."""
    return float(make_model(params).static_gains()[STAGES.index(stage)])


class Servo:
    """The PID with feed-forward of the module docstring, for one stage.

    ``dt`` is the sample time (s); the output is limited to ``[v_min, v_max]`` (V) and to
    ``slew_rate_limit`` (V/s, 0 = none), as a voltage command is; :attr:`saturated` says
    whether the last output was limited.
    """

    def __init__(
        self,
        settings: ServoSettings,
        params: ActuatorParams,
        dt: float,
        v_min: float,
        v_max: float,
        slew_rate_limit: float = 0.0,
    ):
        self.settings = settings
        self.dt = float(dt)
        self.v_min, self.v_max = float(v_min), float(v_max)
        self.slew = slew_rate_limit * self.dt if slew_rate_limit > 0.0 else math.inf
        model = make_model(params)
        self.gain = float(model.static_gains()[settings.stage_index])
        self.compensator: Compensator = (
            compensator(params) if settings.feedforward == "hysteresis" else NoHysteresis()
        )
        mode = model.lowest_mode() if settings.inverse_dynamics else None
        wn, zeta = (mode.angular_frequency, mode.damping_ratio) if mode else (math.inf, 0.0)
        self._damping, self._inertia = 2.0 * zeta / wn, 1.0 / wn**2
        self.friction: CoulombFeedforward | None = None
        if settings.friction == "coulomb" and params.seal_coulomb_friction > 0.0:
            self.friction = CoulombFeedforward.from_params(
                params,
                settings.stage,
                settings.friction_velocity_band,
                settings.friction_adaptation,
            )
        self.filter: Biquad | None = None
        lowest = model.lowest_mode()
        sampled = lowest is not None and lowest.angular_frequency * self.dt < 0.9 * math.pi
        if settings.mode_filter_damping > 0.0 and sampled:
            self.filter = mode_filter(
                lowest.angular_frequency,
                lowest.damping_ratio,
                settings.mode_filter_damping,
                self.dt,
            )
        self.saturated = False
        self.integral = 0.0
        self.derivative = 0.0
        self.voltage = 0.0
        self._previous = 0.0

    def start(
        self, position: float, voltage: float, reference: float | Reference | None = None
    ) -> None:
        """Switch on bumplessly at the measured ``position`` (m) with ``voltage`` (V) applied:
        the integrator takes the value that makes the output ``voltage`` for the reference
        ``reference`` (a position, or a moving :class:`Reference` whose velocity and
        acceleration are fed forward; default: ``position``)."""
        if not isinstance(reference, Reference):
            reference = Reference(position if reference is None else float(reference))
        s = self.settings
        self.voltage = float(voltage)
        self._previous = float(position)
        self.derivative = 0.0
        asked = self.gain * self.compensator.reset(self.voltage)
        feedforward = self._feedforward(reference) if s.feedforward != "none" else 0.0
        error = reference.position - position
        self.integral = asked - feedforward - s.kp * error
        if self.filter is not None:  # the feedback held
            self.filter.prime(s.kp * error + self.integral)

    def _feedforward(self, ahead: Reference) -> float:
        """The reference's feed-forward (m): position, velocity and acceleration terms."""
        p, v, a = ahead
        return p + (self.settings.kd + self._damping) * v + self._inertia * a

    @property
    def friction_on(self) -> bool:
        """Whether the friction feed-forward runs (``friction: coulomb`` and the model has
        Coulomb friction)."""
        return self.friction is not None

    def update(self, position: float, reference: float, ahead: Reference) -> float:
        """The voltage (V) to apply over the next step, from the measured ``position`` (m),
        the ``reference`` position of this sample (m) and the reference of the next sample,
        ``ahead`` (position, velocity, acceleration)."""
        s = self.settings
        error = reference - position
        dt = self.dt
        if s.kd > 0.0:
            self.derivative = (
                s.derivative_filter * self.derivative - s.kd * (position - self._previous)
            ) / (s.derivative_filter + dt)
        self._previous = position
        integral = self.integral + s.ki * dt * error
        feedforward = 0.0
        if s.feedforward != "none":
            v = ahead.velocity
            feedforward = self._feedforward(ahead)
            if self.friction is not None:
                self.friction.learn(error, v, dt)
                feedforward += self.friction(v + s.friction_error_gain * error)
        feedback = s.kp * error + integral + self.derivative
        if self.filter is not None:
            feedback = self.filter(feedback)
        wanted = self.compensator.voltage_for((feedforward + feedback) / self.gain)
        low = max(self.v_min, self.voltage - self.slew)
        high = min(self.v_max, self.voltage + self.slew)
        voltage = min(max(wanted, low), high)
        self.saturated = voltage != wanted
        if self.saturated and s.anti_windup == "conditional":
            deeper = (wanted > voltage) == (error > 0.0) and error != 0.0
            # the rest of the output (feed-forward, P, D) beyond the limit by itself: the
            # integrator must not wind up against it (through the static gain, V)
            rest = (feedforward + s.kp * error + self.derivative) / self.gain
            against = rest <= low if wanted < voltage else rest >= high
            if deeper or against:
                integral = self.integral
        self.integral = integral
        self.compensator.commit(voltage)
        self.voltage = voltage
        return voltage


@dataclass
class PreparedTrajectory:
    """A trajectory interpolated ahead of its installation (:meth:`ServoController.prepare`):
    whether a point was clamped, the start it was timed from (s), whether that start is the
    instant of installation (``now``) and the servo's time base it was prepared on."""

    trajectory: InterpolatedTrajectory
    clamped: bool
    start_time: float
    now: bool
    origin_ns: int = 0


class ServoController:
    """The servo with its reference, as the device runs it: one :meth:`step` per sample.

    The reference is a :class:`~pfh_ros.trajectory.MotionProfile` toward the last position
    target (:meth:`set_target`) or the last :class:`~pfh_ros.trajectory.InterpolatedTrajectory`
    (:meth:`set_trajectory`), each replacing the other from the present reference. Targets
    outside the stroke the stage reaches between v_min and v_max (through the static gain)
    are clamped; non-finite ones refused (the device counts both).
    """

    def __init__(
        self,
        settings: ServoSettings,
        params: ActuatorParams,
        dt: float,
        v_min: float,
        v_max: float,
        slew_rate_limit: float = 0.0,
    ):
        self.settings = settings
        self.servo = Servo(settings, params, dt, v_min, v_max, slew_rate_limit)
        self.stroke = reachable_stroke(params, settings.stage, v_min, v_max)
        self.dt = float(dt)
        self.profile = MotionProfile(dt, settings.max_velocity, settings.max_acceleration)
        self.trajectory: InterpolatedTrajectory | None = None
        self.reference = Reference(0.0)
        self.time = 0.0
        self.error = 0.0

    def clamp(self, position: float) -> tuple[float, bool]:
        """``position`` limited to the reachable stroke, and whether it was outside."""
        low, high = self.stroke
        clamped = min(max(position, low), high)
        return clamped, clamped != position

    def start(
        self,
        position: float,
        voltage: float,
        time: float,
        resume: ServoController | None = None,
    ) -> None:
        """Switch on at the measured ``position`` (m) with ``voltage`` applied at ``time`` (s):
        the reference holds the position; or, given the controller of the old settings
        (``resume``), the motion goes on from where it is (:meth:`resume`), without a step."""
        self.time = float(time)
        self.reference = Reference(float(position))
        self.profile = MotionProfile(
            self.dt, self.settings.max_velocity, self.settings.max_acceleration, position
        )
        self.trajectory = None
        self.error = 0.0
        if resume is not None:
            self.resume(resume)
        self.servo.start(position, voltage, self.reference)

    def resume(self, other: ServoController) -> None:
        """Take over the motion of ``other`` (a controller of the old settings) where it is:
        its reference, target or trajectory and time, the limits of these settings applied
        from here on."""
        self.time = other.time
        self.reference = other.reference
        self.trajectory = other.trajectory
        self.profile = MotionProfile(
            self.dt,
            self.settings.max_velocity,
            self.settings.max_acceleration,
            other.profile.state.position,
            other.profile.state.velocity,
        )
        self.profile.set_target(self.clamp(other.profile.target)[0])
        if self.trajectory is not None:
            self.trajectory.stroke = self.stroke

    def set_target(self, position: float) -> Outcome:
        """A new position target (m): accepted, clamped (to the stroke) or refused (not
        finite)."""
        if not math.isfinite(position):
            return Outcome.REFUSED
        target, clamped = self.clamp(float(position))
        self.profile = MotionProfile(
            self.dt,
            self.settings.max_velocity,
            self.settings.max_acceleration,
            self.reference.position,
            self.reference.velocity,
        )
        self.profile.set_target(target)
        self.trajectory = None
        return Outcome.CLAMPED if clamped else Outcome.ACCEPTED

    def set_trajectory(
        self,
        start_time: float | None,
        points: Sequence[TrajectoryPoint],
        measured: Reference | None = None,
    ) -> Outcome:
        """A new trajectory; ``start_time`` (s on the controller's clock) None = now. It starts
        from the ``measured`` state of the stage (joint_trajectory_controller's default), or
        from the present reference with ``interpolate_from_desired_state`` (or no
        measurement): accepted, or clamped (a point beyond the stroke); a trajectory that
        cannot be followed (its interpolation not finite or swinging far beyond the stroke)
        raises TrajectoryError. Every reference it gives lies in the stroke. The same as
        :meth:`prepare` then :meth:`install`."""
        start = self.time if start_time is None else start_time
        return self.install(self.prepare(start, points, start_time is None), measured)

    def prepare(
        self, start_time: float, points: Sequence[TrajectoryPoint], now: bool = False
    ) -> PreparedTrajectory:
        """The work of a trajectory that does not depend on the present state, for another
        thread to do: the points clamped into the stroke and interpolated, timed from
        ``start_time`` (s on the controller's clock; ``now``: the instant it is installed
        instead). Changes nothing here; TrajectoryError as :meth:`set_trajectory`."""
        clamped_any = False
        kept = []
        for p in points:
            position, clamped = self.clamp(p.position)
            if clamped and math.isfinite(p.position):  # NaN goes on to be refused
                clamped_any = True
                p = dataclasses.replace(p, position=position)
            kept.append(p)
        placeholder = Reference(kept[0].position if kept else 0.0)
        trajectory = InterpolatedTrajectory(placeholder, start_time, start_time, kept, self.stroke)
        return PreparedTrajectory(trajectory, clamped_any, start_time, now)

    def install(self, prepared: PreparedTrajectory, measured: Reference | None = None) -> Outcome:
        """Follow a :meth:`prepare` d trajectory from now (a few microseconds: only its first
        segment is worked out, from the measured state or the reference as
        :meth:`set_trajectory` says)."""
        origin = self.reference
        if measured is not None and not self.settings.interpolate_from_desired_state:
            origin = Reference(self.clamp(measured.position)[0], measured.velocity)
        trajectory = prepared.trajectory
        trajectory.stroke = self.stroke
        shift = self.time - prepared.start_time if prepared.now else 0.0
        trajectory.rebase(origin, self.time, shift)
        self.trajectory = trajectory
        return Outcome.CLAMPED if prepared.clamped else Outcome.ACCEPTED

    def _next_reference(self, time: float) -> Reference:
        if self.trajectory is not None:
            return self.trajectory.sample(time)
        return self.profile.step()

    def step(self, position: float, ahead_time: float | None = None) -> float:
        """One sample: from the measured ``position`` (m) now, the voltage (V) for the next
        step; the reference moves on to the next sample (:attr:`reference`), at
        ``ahead_time`` (s; default one step on)."""
        ahead_time = self.time + self.dt if ahead_time is None else ahead_time
        ahead = self._next_reference(ahead_time)
        self.error = self.reference.position - position
        voltage = self.servo.update(position, self.reference.position, ahead)
        self.reference = ahead
        self.time = ahead_time
        return voltage


def reachable_stroke(
    params: ActuatorParams, stage: str, v_min: float, v_max: float
) -> tuple[float, float]:
    """The stage's positions at v_min and v_max through the static gain (m), low first."""
    gain = static_gain(params, stage)
    ends = sorted((gain * v_min, gain * v_max))
    return ends[0], ends[1]


@dataclass(frozen=True)
class ServoRun:
    """The result of :func:`simulate`: per sample k (t = k*dt) the reference, the servoed
    stage's position (m) and the voltage applied from k on (V)."""

    dt: float
    reference: np.ndarray
    position: np.ndarray
    voltage: np.ndarray

    @property
    def time(self) -> np.ndarray:
        """Sample instants (s) from 0."""
        return np.arange(self.reference.size) * self.dt

    @property
    def error(self) -> np.ndarray:
        """Reference minus position (m)."""
        return self.reference - self.position


def simulate(
    params: ActuatorParams,
    settings: ServoSettings,
    reference: np.ndarray,
    dt: float,
    v_min: float,
    v_max: float,
    slew_rate_limit: float = 0.0,
    hold: str = "zoh",
    plant: ActuatorParams | None = None,
    servo: Servo | None = None,
) -> ServoRun:
    """The servo configured with ``params`` on the model of ``plant`` (default: the same
    parameters), offline: from rest at ``reference[0]``'s voltage through the inverse static
    gain, following ``reference[k]`` (m at t = k*dt), one step per sample as the device runs
    it. ``servo`` runs instead of the :class:`Servo` of ``settings`` (a variant to compare)."""
    r = np.asarray(reference, dtype=float)
    if r.ndim != 1 or r.size < 2 or not np.all(np.isfinite(r)):
        raise ValueError("reference: expected a finite 1-D array of at least two samples")
    servo = servo or Servo(settings, params, dt, v_min, v_max, slew_rate_limit)
    model = make_model(plant or params)
    v0 = min(max(r[0] / servo.gain, v_min), v_max)
    stepper = model.discretise(dt, hold).stepper(voltage=v0)
    index = settings.stage_index
    position = np.empty_like(r)
    voltage = np.empty_like(r)
    velocity = np.gradient(r, dt)
    acceleration = np.gradient(velocity, dt)
    position[0] = stepper.stage_values()[0][index]
    servo.start(position[0], v0, r[0])
    for k in range(r.size):
        j = min(k + 1, r.size - 1)
        ahead = Reference(r[j], velocity[j], acceleration[j])
        voltage[k] = servo.update(position[k], r[k], ahead)
        if k + 1 < r.size:
            stepper.step(voltage[k])
            position[k + 1] = stepper.stage_values()[0][index]
    return ServoRun(dt, r, position, voltage)


def load_servo_settings(*paths: str | Path, node: str = ACTUATOR_NODE) -> ServoSettings:
    """The ``servo.*`` settings that actuator parameter files give ``node``, read as rcl reads
    them (:func:`~pfh_ros.config.read_parameter_files`) over the defaults of
    ``config/actuator.yaml`` (a file without them, as ``actuator_realistic.yaml``, leaves the
    defaults), validated; an error names the file that gave the key."""
    given = node_parameters("actuator.yaml", paths, node)
    try:
        return ServoSettings.from_mapping(given.under(PREFIX), PREFIX)
    except ConfigError as exc:
        raise given.located(exc) from None
