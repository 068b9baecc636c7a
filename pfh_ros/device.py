"""The actuator as a device: what actuator_node does, without ROS (no rclpy import here).

:class:`Device` wraps the stepper (a :class:`~pfh_ros.model.protocol.Stepper`) of the model
that :func:`~pfh_ros.model.factory.make_model` chooses with what a real drive adds around its
physics: command validation (NaN and inf refused, the last valid command kept), clamping to
``[v_min, v_max]``, a slew-rate limit, a command watchdog, enable/disable and reset. It locks
simulated time to a clock: every call to :meth:`Device.tick` with the clock's time steps the
model to exactly that instant (to one step), so a late wake-up steps through the samples it
missed instead of stretching time. Its parts are in :mod:`pfh_ros.drive`, the diagnostics
and their OK/WARN/ERROR rules in :mod:`pfh_ros.drive.diagnostics`.

Times are integer nanoseconds on the caller's clock; everything else is SI. The node's
settings and the check of its parameters are in :mod:`pfh_ros.device_settings`.
"""

from __future__ import annotations

import dataclasses
import math

from pfh_ros.device_settings import DeviceSettings, check_discretisation
from pfh_ros.drive.diagnostics import Counters, Status
from pfh_ros.drive.outcome import Outcome
from pfh_ros.drive.output import Noise, Sample
from pfh_ros.drive.path import DrivePath
from pfh_ros.drive.servo_switch import ServoSwitch
from pfh_ros.drive.timelock import TimeLock
from pfh_ros.model.factory import make_model
from pfh_ros.model.params import ActuatorParams
from pfh_ros.servo import PreparedTrajectory, ServoSettings
from pfh_ros.trajectory import Reference, TrajectoryPoint

#: The settings that change the discretisation (the others act on the command path or output).
_DISCRETISATION = ("rate_hz", "hold")
_NOISE = ("noise_psa", "noise_apa", "noise_pha", "noise_seed")


class Device:
    """The simulated actuator with its drive electronics; see the module docstring.

    Its parts (:mod:`pfh_ros.drive`): :attr:`clock` (the time lock), :attr:`drive` (the voltage
    command path), :attr:`servo` (servo mode) and :attr:`noise`, all counting into the one
    :attr:`counters`. Not thread-safe: a caller that uses it from several threads holds a lock
    around each call.
    """

    def __init__(
        self,
        params: ActuatorParams,
        settings: DeviceSettings,
        servo: ServoSettings | None = None,
    ):
        self.params = params
        self.settings = settings
        self.counters = Counters()
        self.clock = TimeLock(settings.rate_hz, self.counters)
        self.drive = DrivePath(settings, self.counters)
        self.servo = ServoSwitch(servo, self.counters)
        self.noise = Noise(settings.noise, settings.noise_seed)
        self._model = make_model(params)
        discrete = self._model.discretise(settings.period, settings.hold)
        check_discretisation(discrete)
        self._stepper = discrete.stepper()
        #: The model's state stopped being finite: no sample is published until a reset.
        self.model_fault = False

    @property
    def servo_settings(self) -> ServoSettings | None:
        """The servo's settings (None: no servo available)."""
        return self.servo.settings

    @property
    def servoed_joint(self) -> str:
        """The name of the joint the servo drives (``joint_prefix`` + ``servo.stage``)."""
        return self.settings.joint_prefix + self.servo.settings.stage

    # -- commands and modes -------------------------------------------------------------------

    def command(self, voltage: float, now_ns: int) -> Outcome:
        """Take a voltage command (V) received at ``now_ns``: accepted, clamped (outside
        [v_min, v_max]: it applies clamped), refused (NaN or inf: ignored, the last valid
        command stays) or, in servo mode, refused_in_servo (ignored); each is counted."""
        if self.servo.on:
            self.counters.refused_in_servo += 1
            return Outcome.REFUSED_IN_SERVO
        return self.drive.take(float(voltage), now_ns)

    def set_enabled(self, enabled: bool) -> None:
        """Disable (the applied voltage drops to 0 V at once and stays there) or enable the
        drive (it follows the last valid command again, through the slew limit; in servo mode
        the servo starts again, bumplessly, holding where the stage is)."""
        if enabled and not self.drive.enabled and self.servo.on:
            self.drive.enabled = True
            self._start_servo()
        self.drive.enabled = bool(enabled)

    def set_servo(self, on: bool) -> None:
        """Servo mode on (the servo takes over bumplessly, holding the present position) or off
        (the voltage applied now becomes the command: the stage stays where it is)."""
        if on and self.servo.settings is None:
            raise ValueError("servo: no servo settings given to the device")
        if on and not self.servo.on:
            self._start_servo()
        elif not on and self.servo.on:
            self.servo.stop()
            self.drive.command = self._stepper.voltage

    def _start_servo(self, resume: bool = False) -> None:
        clock = self.clock
        origin = clock.stamp(clock.step) if clock.started else 0
        position = self._measured()
        self.servo.start(
            self.params, self.settings, origin, position, self._stepper.voltage, resume
        )

    def _measured(self) -> float:
        """The servoed stage's position as its sensor reads it (m, noise included)."""
        index = self.servo.settings.stage_index
        return self.noise.position(self._stepper.stage_values()[0][index], index)

    def position_command(self, position: float, now_ns: int) -> Outcome:
        """A target position (m) for the servoed stage, received at ``now_ns``: accepted,
        clamped (beyond the reachable stroke), refused (not finite) or not_servo (servo mode
        off); each is counted."""
        return self._fresh(self.servo.target(float(position)), now_ns)

    def trajectory(
        self, points: list[TrajectoryPoint], start_ns: int | None, now_ns: int
    ) -> Outcome:
        """A trajectory for the servoed stage (times from ``start_ns``, None = now), replacing
        the present reference from where it is: accepted, clamped (a point beyond the stroke),
        refused (not followable) or not_servo; each is counted."""
        measured = self._measured_state() if self.servo.on else None
        return self._fresh(self.servo.trajectory(points, start_ns, now_ns, measured), now_ns)

    def prepare_trajectory(
        self, points: list[TrajectoryPoint], start_ns: int | None, now_ns: int
    ) -> PreparedTrajectory:
        """:meth:`trajectory`'s checks and interpolation, for a thread other than the loop's
        (it only reads the device; no lock needed); TrajectoryError saying why it is refused
        (count it with :meth:`refuse_target`)."""
        return self.servo.prepare(points, start_ns, now_ns)

    def install_trajectory(self, prepared: PreparedTrajectory, now_ns: int) -> Outcome:
        """Follow a :meth:`prepare_trajectory` d trajectory from now, as :meth:`trajectory`
        does; counted."""
        measured = self._measured_state() if self.servo.on else None
        return self._fresh(self.servo.install(prepared, measured), now_ns)

    def _measured_state(self) -> Reference:
        """The servoed stage's measured position (noise included) and velocity."""
        index = self.servo.settings.stage_index
        return Reference(self._measured(), self._stepper.stage_values()[1][index])

    def _fresh(self, outcome: Outcome, now_ns: int) -> Outcome:
        """A target the servo took feeds the watchdog as a voltage command does."""
        if outcome in (Outcome.ACCEPTED, Outcome.CLAMPED):
            self.drive.fresh(now_ns)
        return outcome

    def refuse_target(self) -> None:
        """Count a position command refused before it reached the servo (e.g. an unknown
        joint name)."""
        self.servo.refuse()

    def reset(self) -> None:
        """The model back to rest: state zero, applied voltage and command 0 V (this also
        clears a model fault; in servo mode the servo starts again there)."""
        self._stepper.reset()
        self.drive.command = 0.0
        self.model_fault = False
        if self.servo.on:
            self._start_servo()

    def reconfigure(
        self,
        params: ActuatorParams | None = None,
        settings: DeviceSettings | None = None,
        servo: ServoSettings | None = None,
    ) -> None:
        """Swap in new (validated) model parameters and/or settings without a jump of the
        state: the model is discretised again and continues from where it is. A change of the
        model's structure (a non-ideal effect switched on or off) starts it at rest under the
        applied voltage instead. A new rate restarts the time lock from the current simulated
        instant. In servo mode the servo goes on with the new values, bumplessly, its target
        or trajectory kept.

        Raises ConfigError, changing nothing, if the new model cannot be stepped (see
        :func:`~pfh_ros.device_settings.check_discretisation`)."""
        old = self.settings
        new = settings if settings is not None else old
        discrete = None
        restructured = False
        if params is not None or any(getattr(old, k) != getattr(new, k) for k in _DISCRETISATION):
            model = make_model(params) if params is not None else self._model
            discrete = model.discretise(new.period, new.hold)
            check_discretisation(discrete)
            restructured = type(model) is not type(self._model)
            self._model = model
        if params is not None:
            self.params = params
        self.settings = self.drive.limits = new
        if restructured or (discrete is not None and self.model_fault):
            self._restart_at_rest()
            self.model_fault = False
        elif discrete is not None:
            self._stepper.rebind(discrete)
        if old.rate_hz != new.rate_hz:
            self.clock.set_rate(new.rate_hz)
        if any(getattr(old, k) != getattr(new, k) for k in _NOISE):
            self.noise = Noise(new.noise, new.noise_seed)
        if servo is not None:
            self.servo.settings = servo
        if self.servo.on and (params or settings or servo):
            self._start_servo(resume=True)

    def _restart_at_rest(self) -> None:
        """A stepper of the current model at rest under the applied voltage."""
        discrete = self._model.discretise(self.settings.period, self.settings.hold)
        self._stepper = discrete.stepper(voltage=self._stepper.voltage)

    # -- time and stepping ----------------------------------------------------------------------

    def next_deadline_ns(self) -> int | None:
        """When the next sample is due (ns on the clock); None before the first tick."""
        return self.clock.next_deadline_ns()

    @property
    def simulated_ns(self) -> int | None:
        """The simulated instant of the model's state (ns on the clock); None before the first
        tick."""
        return self.clock.simulated_ns

    def tick(self, now_ns: int, every: bool = False, stalled: bool = False) -> list[Sample]:
        """Step the model to ``now_ns`` and return the samples to publish, oldest first: none
        if no sample has come due since the last tick.

        The first tick starts the time lock and returns the state at rest at that instant.
        A late wake-up steps every sample that came due, the commands taken for it acting from
        the first, and returns those of the last :data:`~pfh_ros.drive.timelock.LATE_WINDOW`
        seconds: a complete stream, late. Older ones count as missed. With ``every`` (a
        simulated clock that moves in coarse steps) all are returned and nothing counts as
        late. ``stalled``: the caller did not run since its last tick for longer than the lock
        catches up (:meth:`~pfh_ros.drive.timelock.TimeLock.wake`): the samples of the gap
        count as missed, not as a jump of the clock.
        """
        clock = self.clock
        if not clock.started:
            clock.start(now_ns)
            self.servo.origin_ns = now_ns
            self.drive.start(now_ns)
            return self._finite([self._sample()])
        skipped, publish = clock.wake(now_ns, every, stalled)
        if not publish:
            return []
        if skipped:
            clock.step += skipped
            self.drive.watch(clock.stamp(clock.step))
            self._advance(skipped)
        samples = []
        for _ in range(publish):
            clock.step += 1
            self.drive.watch(clock.stamp(clock.step))
            self._advance(1)
            samples.append(self._sample())
        return self._finite(samples)

    def _finite(self, samples: list[Sample]) -> list[Sample]:
        """``samples`` if the model's state is finite; else none (counted as withheld, and a
        model fault until :meth:`reset`): a NaN or inf is never published."""
        last = samples[-1]
        if not self.model_fault and math.isfinite(
            sum(last.position) + sum(last.velocity) + last.current
        ):
            return samples
        self.model_fault = True
        self.counters.withheld_samples += len(samples)
        self.counters.published -= len(samples)
        return []

    def _advance(self, count: int) -> None:
        """Step ``count`` samples, up to the present one: in servo mode the servo's output, one
        sample at a time; else the voltage command through the drive's limits."""
        if self.servo.on and self.drive.enabled and not self.drive.zeroing:
            stepper, clock = self._stepper, self.clock
            first = clock.step - count + 1
            for i in range(count):
                position = self._measured()
                # a model whose state is no longer finite (a fault) keeps the applied voltage
                stepper.step(
                    self.servo.step(position, clock.stamp(first + i))
                    if math.isfinite(position)
                    else stepper.voltage
                )
            return
        self.drive.drive(self._stepper, count)

    # -- outputs --------------------------------------------------------------------------------

    def _sample(self) -> Sample:
        self.counters.published += 1
        stepper = self._stepper
        position, velocity, effort = stepper.stage_values()
        controller = self.servo.controller
        return Sample(
            self.clock.stamp(self.clock.step),
            self.noise.positions(position),
            velocity,
            effort,
            stepper.voltage,
            stepper.current,
            None if controller is None else controller.reference[:2],
        )

    def status(self, now_ns: int) -> Status:
        """A snapshot for the diagnostics at ``now_ns``, as of the last tick (it changes
        nothing)."""
        drive = self.drive
        age = (
            None
            if drive.command_ns is None or self.counters.commands == 0
            else (now_ns - drive.command_ns) / 1e9
        )
        return Status(
            now_ns=now_ns,
            counters=dataclasses.replace(self.counters),
            rate_hz=self.settings.rate_hz,
            enabled=drive.enabled,
            watchdog_enabled=self.settings.command_timeout > 0,
            watchdog_tripped=drive.tripped,
            command_age=age,
            target_voltage=drive.clamped,
            applied_voltage=self._stepper.voltage,
            model_fault=self.model_fault,
            **self.servo.status(),
        )
