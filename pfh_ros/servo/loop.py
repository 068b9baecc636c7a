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
fast reference's feed-forward: integrating the error then only winds up). Anti-windup
``reach`` (the default) does that, stops the friction feed-forward's learning while the output
is limited, and keeps the reach the drive found (:class:`Reach`: where the stage stood while
the output sat at ``v_max`` short of the reference, or at ``v_min``): once a reference beyond
it turns back, the loop holds that position, integrator and learning stopped, until the
reference is within it again. Without it, on the realistic preset, the friction
feed-forward's reversal at the reference's turn takes the output off the limit while the
reference is still beyond the stage's reach, the integrator winds up against the reversal, and
the stage sticks at the top, then lags. With
``friction: coulomb`` the seal's Coulomb friction ``F_c`` is fed forward, ``c``
the stage's compliance to a force on the output piston, ``v_b`` the small-velocity band, ``l``
(``friction_error_gain``) the error's share that pushes a stage stuck at rest toward its
target, and the shift learnt from the error along the motion with ``friction_adaptation``
(:class:`~pfh_ros.compensation.CoulombFeedforward`); with ``mode_filter_damping`` > 0 the
feedback passes the mode filter N at the model's lowest mode
(:func:`~pfh_ros.compensation.mode_filter`). Switching on is bumpless: :meth:`Servo.start`
sets the integrator so that the first output is the voltage applied then.

:func:`simulate` runs it offline on a model, one step per sample as the device does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pfh_ros.compensation import Biquad, CoulombFeedforward, mode_filter
from pfh_ros.model.factory import make_model
from pfh_ros.model.names import STAGES
from pfh_ros.model.nonideal.inverse import Compensator, NoHysteresis, compensator
from pfh_ros.model.params import ActuatorParams
from pfh_ros.servo.settings import ServoSettings
from pfh_ros.trajectory import Reference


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
        self.reach = Reach() if settings.anti_windup == "reach" else None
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
        if self.reach is not None:
            self.reach = Reach()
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
        asked = reference
        held = None if self.reach is None else self.reach.hold(position, ahead, self.saturated)
        if held is not None:
            reference, ahead = held, Reference(held)
        error = reference - position
        dt = self.dt
        if s.kd > 0.0:
            self.derivative = (
                s.derivative_filter * self.derivative - s.kd * (position - self._previous)
            ) / (s.derivative_filter + dt)
        self._previous = position
        integral = self.integral + s.ki * dt * error
        feedforward = 0.0
        shift = self.friction.shift if self.friction is not None else 0.0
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
        if self.saturated and s.anti_windup != "none":
            deeper = (wanted > voltage) == (error > 0.0) and error != 0.0
            # the rest of the output (feed-forward, P, D) beyond the limit by itself: the
            # integrator must not wind up against it (through the static gain, V)
            rest = (feedforward + s.kp * error + self.derivative) / self.gain
            against = rest <= low if wanted < voltage else rest >= high
            if deeper or against:
                integral = self.integral
        if self.reach is not None and (self.saturated or held is not None):
            if held is not None:
                integral = self.integral
            if self.friction is not None:
                self.friction.shift = shift
            beyond = asked - position
            if voltage >= self.v_max and wanted > voltage and beyond > 0.0:
                self.reach.found(position, high=True)
            elif voltage <= self.v_min and wanted < voltage and beyond < 0.0:
                self.reach.found(position, high=False)
        self.integral = integral
        self.compensator.commit(voltage)
        self.voltage = voltage
        return voltage


class Reach:
    """Where the drive's limits left the stage, for ``anti_windup: reach``: :attr:`top` the
    highest position measured while the output sat at ``v_max`` with the reference above
    (``inf``: none), :attr:`bottom` the lowest at ``v_min`` with the reference below."""

    def __init__(self) -> None:
        self.top, self.bottom = math.inf, -math.inf

    def found(self, position: float, high: bool) -> None:
        """The output sat at a limit with the stage at ``position`` (m), short of the reference
        (``high``: at ``v_max``, below it)."""
        if high:
            self.top = position if self.top == math.inf else max(self.top, position)
        else:
            self.bottom = position if self.bottom == -math.inf else min(self.bottom, position)

    def hold(self, position: float, ahead: Reference, limited: bool) -> float | None:
        """The position (m) the loop holds instead of the reference, None for none: a reach
        once the reference ``ahead`` turns back toward it from beyond, until the reference is
        within it again. A reach is forgotten when the reference is within it, or when the
        stage, the output not ``limited``, has gone past it."""
        if ahead.position <= self.top or (not limited and position > self.top):
            self.top = math.inf
        if ahead.position >= self.bottom or (not limited and position < self.bottom):
            self.bottom = -math.inf
        if ahead.velocity < 0.0 and self.top < math.inf:
            return self.top
        if ahead.velocity > 0.0 and self.bottom > -math.inf:
            return self.bottom
        return None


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
