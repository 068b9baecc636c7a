"""The servo with the compensations of :mod:`pfh_ros.compensation` (pure, no rclpy).

:class:`CompensatedServo` is :class:`~pfh_ros.servo.Servo` with the seal's Coulomb friction
fed forward (adaptive where told) and the feedback through the mode filter at the model's
lowest mode, per :class:`~pfh_ros.compensation.Compensation`::

    w = F + f(v+ + l*e) + N(z)*(k_p*e + I + D)     f: CoulombFeedforward, N: the mode filter

The friction's smooth sign takes the reference's velocity plus ``l`` (``friction_error_gain``)
times the error: at rest, or where the reference has stopped and the stage stuck short of
it, the friction is fed forward toward the target (without it, the integrator has to swing
the drive through the whole friction band before the stage breaks away).

:func:`simulate` runs it offline as :func:`pfh_ros.servo.simulate` runs the servo.
"""

from __future__ import annotations

import math

import numpy as np

from pfh_ros.compensation import Biquad, Compensation, CoulombFeedforward, mode_filter
from pfh_ros.model.factory import make_model
from pfh_ros.model.params import ActuatorParams
from pfh_ros.servo import Servo, ServoRun, ServoSettings
from pfh_ros.trajectory import Reference


class CompensatedServo(Servo):
    """:class:`~pfh_ros.servo.Servo` with ``compensation`` (see the module docstring).
    :attr:`friction_on` says whether a friction feed-forward runs (Coulomb friction
    configured and ``friction: coulomb``)."""

    def __init__(
        self,
        settings: ServoSettings,
        compensation: Compensation,
        params: ActuatorParams,
        dt: float,
        v_min: float,
        v_max: float,
        slew_rate_limit: float = 0.0,
    ):
        super().__init__(settings, params, dt, v_min, v_max, slew_rate_limit)
        self.compensation = c = compensation
        self.friction: CoulombFeedforward | None = None
        if c.friction == "coulomb" and params.seal_coulomb_friction > 0.0:
            self.friction = CoulombFeedforward.from_params(
                params, settings.stage, c.friction_velocity_band, c.friction_adaptation
            )
        self.filter: Biquad | None = None
        mode = make_model(params).lowest_mode()
        if c.mode_filter_damping > 0.0 and mode and mode.angular_frequency * dt < 0.9 * math.pi:
            self.filter = mode_filter(
                mode.angular_frequency, mode.damping_ratio, c.mode_filter_damping, dt
            )

    @property
    def friction_on(self) -> bool:
        return self.friction is not None

    def start(self, position: float, voltage: float, reference: float | None = None) -> None:
        super().start(position, voltage, reference)
        if self.filter is not None:  # the feedback held: kp*e + I (e = reference - position)
            e = (position if reference is None else reference) - position
            self.filter.prime(self.settings.kp * e + self.integral)

    def update(self, position: float, reference: float, ahead: Reference) -> float:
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
            p, v, a = ahead
            feedforward = p + (s.kd + self._damping) * v + self._inertia * a
            c = self.compensation
            if self.friction is not None:
                self.friction.learn(error, v, dt)
                feedforward += self.friction(v + c.friction_error_gain * error)
        feedback = s.kp * error + integral + self.derivative
        if self.filter is not None:
            feedback = self.filter(feedback)
        wanted = self.compensator.voltage_for((feedforward + feedback) / self.gain)
        low = max(self.v_min, self.voltage - self.slew)
        high = min(self.v_max, self.voltage + self.slew)
        voltage = min(max(wanted, low), high)
        self.saturated = voltage != wanted
        if self.saturated:
            deeper = (wanted > voltage) == (error > 0.0) and error != 0.0
            if s.anti_windup == "conditional" and deeper:
                integral = self.integral
        self.integral = integral
        self.compensator.commit(voltage)
        self.voltage = voltage
        return voltage


def simulate(
    params: ActuatorParams,
    settings: ServoSettings,
    compensation: Compensation,
    reference: np.ndarray,
    dt: float,
    v_min: float,
    v_max: float,
    plant: ActuatorParams | None = None,
    hold: str = "zoh",
) -> ServoRun:
    """:class:`CompensatedServo` designed on ``params`` driving the model of ``plant``
    (default: the same parameters), offline, from rest at ``reference[0]``'s voltage through
    the inverse static gain, following ``reference[k]`` (m at t = k*dt)."""
    r = np.asarray(reference, dtype=float)
    if r.ndim != 1 or r.size < 2 or not np.all(np.isfinite(r)):
        raise ValueError("reference: expected a finite 1-D array of at least two samples")
    servo = CompensatedServo(settings, compensation, params, dt, v_min, v_max)
    v0 = min(max(r[0] / servo.gain, v_min), v_max)
    stepper = make_model(plant or params).discretise(dt, hold).stepper(voltage=v0)
    index = settings.stage_index
    position = np.empty_like(r)
    voltage = np.empty_like(r)
    velocity = np.gradient(r, dt)
    acceleration = np.gradient(velocity, dt)
    position[0] = stepper.stage_values()[0][index]
    servo.start(position[0], v0, r[0])
    for k in range(r.size):
        j = min(k + 1, r.size - 1)
        voltage[k] = servo.update(position[k], r[k], Reference(r[j], velocity[j], acceleration[j]))
        if k + 1 < r.size:
            stepper.step(voltage[k])
            position[k + 1] = stepper.stage_values()[0][index]
    return ServoRun(dt, r, position, voltage)
