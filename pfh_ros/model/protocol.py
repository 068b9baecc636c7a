"""What every actuator model offers: one protocol for the paper's model and the non-ideal one.

A caller (the device, ``pfh-sim``) holds a :class:`Model` from
:func:`pfh_ros.model.factory.make_model` and never asks which one it is. The shape follows
:mod:`scipy.signal` and python-control: a continuous model is discretised for a step ``dt`` and
an input hold (``zoh`` or ``foh``, as :func:`scipy.signal.cont2discrete` names them); the
discrete model simulates a whole input record into a :class:`Trajectory` or gives a
:class:`Stepper` that advances in real time. The input is the command voltage (V); the outputs
are the position (m), velocity (m/s) and force (N) of each stage in the order of
:data:`~pfh_ros.model.names.STAGES`, the voltage at the stack (V) and the drive current (A).

A state is the model's own: an array ``[p2, q3]`` for the paper's model, a
:class:`~pfh_ros.model.nonideal.NonidealState` for the non-ideal one. A caller only passes on
what :meth:`Model.rest_state` or :attr:`Stepper.state` gave it.

:class:`Model`, :class:`Discrete` and :class:`Stepper` are :class:`typing.Protocol` classes
(structural: the models do not inherit from them); :class:`StageSignals` and
:class:`Trajectory` are the concrete results both models return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol

import numpy as np

from pfh_ros.model.params import ActuatorParams

#: Three floats, one per stage.
Triple = tuple[float, float, float]


@dataclass(frozen=True)
class Mode:
    """An oscillating mode of a model's linear part: a pair of complex eigenvalues
    ``lambda = -zeta*w_n +- j*w_n*sqrt(1 - zeta^2)`` of its state matrix."""

    #: Undamped natural frequency ``w_n/(2*pi) = |lambda|/(2*pi)`` (Hz).
    frequency: float
    #: Damping ratio ``zeta = -Re(lambda)/|lambda|``.
    damping_ratio: float

    @property
    def angular_frequency(self) -> float:
        """``w_n`` (rad/s)."""
        return 2.0 * math.pi * self.frequency


def oscillating_modes(a: np.ndarray) -> tuple[Mode, ...]:
    """The oscillating modes of the state matrix ``a`` (its eigenvalues with a positive
    imaginary part, one of each conjugate pair), lowest natural frequency first."""
    eigenvalues = np.linalg.eigvals(a)
    upper = sorted(eigenvalues[eigenvalues.imag > 0.0], key=abs)
    return tuple(Mode(abs(e) / (2.0 * math.pi), -e.real / abs(e)) for e in upper)


#: Points of the logarithmic time grid on which :func:`impulse_l1` integrates.
IMPULSE_POINTS = 20_001


def impulse_l1(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The integral over t >= 0 of ``|c[i] @ expm(a t) @ b|`` for each row ``c[i]``: the L1
    norm of a stable system's impulse response, the largest output a drive bounded by 1 can
    make (a bang-bang drive, the time-reversed sign of the response, reaches it).

    The modes the outputs see (through the eigenvectors) set the grid: logarithmic from a
    thousandth of the fastest one's time constant to 40 times the slowest one's, so that a
    stiff system (a stack mode at tens of kHz beside creep over seconds) is resolved at every
    scale. Infinite where the outputs see a mode that does not decay."""
    values, vectors = np.linalg.eig(a)
    modal = (c @ vectors) * np.linalg.solve(vectors, b)  # each row's residue of each mode
    seen = np.max(np.abs(modal), axis=0) > 1e-12 * np.max(np.abs(modal))
    values, modal = values[seen], modal[:, seen]
    if np.any(values.real >= 0.0):
        return np.full(c.shape[0], np.inf)
    slowest, fastest = np.min(-values.real), np.max(np.abs(values))
    t = np.concatenate([[0.0], np.geomspace(1e-3 / fastest, 40.0 / slowest, IMPULSE_POINTS)])
    h = np.abs(np.real(modal @ np.exp(np.outer(values, t))))
    return np.sum((h[:, 1:] + h[:, :-1]) * np.diff(t), axis=1) / 2


@dataclass(frozen=True)
class StageSignals:
    """Per-stage signals, each of shape ``(..., 3)`` in the order of
    :data:`~pfh_ros.model.names.STAGES`: position (m), velocity (m/s) and force (N)."""

    position: np.ndarray
    velocity: np.ndarray
    force: np.ndarray


class Model(Protocol):
    """A continuous actuator model for one parameter set."""

    params: ActuatorParams

    def rest_state(self, voltage: float = 0.0) -> Any:
        """The state at rest after a long hold of the command ``voltage`` (V)."""
        ...

    def dc_gain(self) -> np.ndarray:
        """Small-signal displacement of each stage per command volt at DC, shape ``(3,)``
        (m/V), as python-control's ``dcgain``."""
        ...

    def static_gains(self) -> np.ndarray:
        """Displacement of each stage per effective stack volt at rest, shape ``(3,)`` (m/V):
        the chain's statics alone, the voltage taken after the hysteresis, creep as at its
        reference time (the nominal displacement), the chamber sealed. What a feed-forward
        inverts; :meth:`dc_gain` is it with the hysteresis's initial slope and creep
        settled."""
        ...

    def modes(self) -> tuple[Mode, ...]:
        """The oscillating modes of the model's linear part, lowest first."""
        ...

    def lowest_mode(self) -> Mode | None:
        """The oscillating mode of the lowest natural frequency (None: the model has none)."""
        ...

    def frequency_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """Small-signal displacement of each stage per command volt at ``frequency_hz`` (Hz),
        complex, shape ``(len(f), 3)`` (m/V)."""
        ...

    def peak_velocity(self) -> np.ndarray:
        """The fastest each stage moves per volt of drive amplitude, shape ``(3,)`` (m/s per
        V): the integral of ``|h_v|``, ``h_v`` the stage velocity's small-signal impulse
        response (:func:`impulse_l1`), which a bang-bang drive of +-1 V about a hold reaches; a
        step gives less, a drive at the resonance more."""
        ...

    def discretise(self, dt: float, hold: str = "zoh") -> Discrete:
        """The model stepped every ``dt`` seconds with the input hold ``hold``."""
        ...


class Discrete(Protocol):
    """A model sampled every ``dt`` seconds with an input hold."""

    model: Model
    dt: float
    hold: str

    @property
    def transition(self) -> np.ndarray:
        """The state transition matrix of one free step (a stable model keeps its
        eigenvalues inside the unit circle)."""
        ...

    @property
    def matrices(self) -> tuple[np.ndarray, ...]:
        """Every matrix the stepper multiplies by (all finite for a model that can be
        stepped)."""
        ...

    def record_signals(self, record: np.ndarray, voltage: np.ndarray) -> StageSignals:
        """Per-stage signals from the rows of a :class:`Trajectory`'s ``record`` and the
        command ``voltage`` (V) at the same samples."""
        ...

    def record_stack_voltage(self, record: np.ndarray, voltage: np.ndarray) -> np.ndarray:
        """The voltage at the stack (V) from a record and its command."""
        ...

    def record_current(self, record: np.ndarray, voltage: np.ndarray) -> np.ndarray:
        """The drive current (A) from a record and its command."""
        ...

    def simulate(self, voltage: np.ndarray, x0: Any = None) -> Trajectory:
        """Run the command record ``voltage[k]`` (V at t = k*dt) from the state ``x0``
        (default: rest at 0 V); sample k of the result is the state at t = k*dt."""
        ...

    def stepper(self, x0: Any = None, voltage: float = 0.0) -> Stepper:
        """A real-time stepper from ``x0`` (default: rest under ``voltage``) with the command
        ``voltage`` (V)."""
        ...


class Stepper(Protocol):
    """Advances a discrete model step by step in real time.

    :attr:`voltage` is the command of the last step (V), :attr:`current` the drive current
    after it (A), :attr:`steps` the steps taken since the stepper was made.
    """

    discrete: Discrete
    voltage: float
    steps: int

    @property
    def state(self) -> Any:
        """The model's state now."""
        ...

    @property
    def current(self) -> float:
        """The drive current after the last step (A)."""
        ...

    def step(self, voltage: float, count: int = 1) -> None:
        """Advance ``count`` steps with the command ``voltage`` (V): zoh holds it over the
        steps; foh ramps from the previous command over the first step, then holds it."""
        ...

    def signals(self) -> StageSignals:
        """Per-stage position, velocity and force now, shape ``(3,)`` each."""
        ...

    def stage_values(self) -> tuple[Triple, Triple, Triple]:
        """The same as :meth:`signals` as plain floats ``(position, velocity, force)``, for a
        hot path: no array is made."""
        ...

    def rebind(self, discrete: Discrete) -> None:
        """Continue from the current state with another discretisation (new parameters, dt or
        hold) of a model of the same kind."""
        ...

    def reset(self, x0: Any = None, voltage: float = 0.0) -> None:
        """Back to ``x0`` (default: rest under ``voltage``) with the command ``voltage``."""
        ...


@dataclass(frozen=True)
class Trajectory:
    """The result of :meth:`Discrete.simulate`, one type for every model.

    ``voltage`` is the command (V) at each sample; ``record`` holds what the model recorded at
    each sample, in its own columns (the states ``[p2, q3]`` for the paper's model, the
    columns of :data:`~pfh_ros.model.nonideal.OUTPUTS` for the non-ideal one): read it through
    :attr:`stages`, :attr:`stack_voltage` and :attr:`current`, which are worked out on first
    use (the batch simulator's speed is not spent on what a caller does not read).
    """

    discrete: Discrete
    voltage: np.ndarray
    record: np.ndarray

    @property
    def time(self) -> np.ndarray:
        """Sample instants (s) from 0."""
        return np.arange(self.voltage.size) * self.discrete.dt

    @cached_property
    def stages(self) -> StageSignals:
        """Per-stage position, velocity and force at every sample, shape ``(N, 3)``."""
        return self.discrete.record_signals(self.record, self.voltage)

    @cached_property
    def stack_voltage(self) -> np.ndarray:
        """The voltage at the stack (V), after the drive electronics."""
        return self.discrete.record_stack_voltage(self.record, self.voltage)

    @cached_property
    def current(self) -> np.ndarray:
        """The drive current i = C*dV_s/dt + T_em*dx_p/dt (A)."""
        return self.discrete.record_current(self.record, self.voltage)
