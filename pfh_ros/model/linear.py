"""The actuator's dynamics: the bond graph of the paper's Fig. 1a as a linear state space,
its exact discretisation, a real-time stepper and a batch simulator.

States ``x = [p2, q3]``: the I element's momentum (kg*m/s) and the C element's displacement,
which is the stack's displacement x_p (m). Input: the drive voltage V (V). The effort source
gives ``e1 = k_p*d33*V``::

    dp2/dt = -(c_p/m_p)*p2 - k*q3 + k_p*d33*V      (k = k_p, or k_p + k_s with flexure loading)
    dq3/dt = p2/m_p

Outputs ``y = [x_p (m), v_p (m/s), F (N)]``, F being the generated force e1. The stages follow
through the ideal gains: APA = AF_f*x_p, PHA = AF_h*APA, forces divided by the same gains.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy import linalg, signal

from pfh_ros.model.names import HOLDS
from pfh_ros.model.params import ActuatorParams
from pfh_ros.model.protocol import (
    Mode,
    StageSignals,
    Trajectory,
    Triple,
    impulse_l1,
    oscillating_modes,
)

Hold = Literal["zoh", "foh"]


class ActuatorModel:
    """The continuous model for one parameter set (see the module docstring); a
    :class:`~pfh_ros.model.protocol.Model`."""

    def __init__(self, params: ActuatorParams):
        self.params = params
        p = params
        stiffness = p.psa_stiffness + (p.flexure_stiffness if p.flexure_loading else 0.0)
        self.A = np.array([[-p.psa_damping / p.psa_mass, -stiffness], [1.0 / p.psa_mass, 0.0]])
        self.B = np.array([[p.transformer_ratio], [0.0]])
        self.C = np.array([[0.0, 1.0], [1.0 / p.psa_mass, 0.0], [0.0, 0.0]])
        self.D = np.array([[0.0], [0.0], [p.transformer_ratio]])
        self.gains = np.array(p.stage_gains)
        self._stiffness = stiffness

    def state_space(self) -> signal.StateSpace:
        """The model as a :class:`scipy.signal.StateSpace` (input V, outputs x_p, v_p, F)."""
        return signal.StateSpace(self.A, self.B, self.C, self.D)

    @property
    def natural_frequency(self) -> float:
        """Undamped natural frequency of the stack (Hz)."""
        return float(np.sqrt(self._stiffness / self.params.psa_mass) / (2 * np.pi))

    @property
    def damping_ratio(self) -> float:
        """Damping ratio zeta of the stack mode."""
        p = self.params
        return float(p.psa_damping / (2.0 * np.sqrt(self._stiffness * p.psa_mass)))

    @property
    def static_gain(self) -> float:
        """Stack displacement per volt at DC (m/V): d33, or less where the flexure loads it."""
        return self.params.transformer_ratio / self._stiffness

    def rest_state(self, voltage: float = 0.0) -> np.ndarray:
        """The state ``[p2, q3]`` at rest under a constant ``voltage`` (V)."""
        return np.array([0.0, self.static_gain * voltage])

    def dc_gain(self) -> np.ndarray:
        """Displacement of each stage per volt at DC, shape ``(3,)`` (m/V)."""
        return self.static_gains()

    def static_gains(self) -> np.ndarray:
        """Displacement of each stage per volt at rest, shape ``(3,)`` (m/V): the DC gain, as
        the paper's model has neither hysteresis nor creep."""
        return self.static_gain * self.gains

    def modes(self) -> tuple[Mode, ...]:
        """The stack's mode (:attr:`natural_frequency`, :attr:`damping_ratio`) if it
        oscillates: one or none."""
        return oscillating_modes(self.A)

    def lowest_mode(self) -> Mode | None:
        """The stack's mode (None: overdamped)."""
        modes = self.modes()
        return modes[0] if modes else None

    def stage_signals(self, state: np.ndarray, voltage: np.ndarray | float) -> StageSignals:
        """Stage position, velocity and force from states of shape ``(..., 2)``."""
        state = np.asarray(state, dtype=float)
        x_p = state[..., 1:2]
        v_p = state[..., 0:1] / self.params.psa_mass
        force = self.params.transformer_ratio * np.asarray(voltage, dtype=float)[..., None]
        return StageSignals(
            position=x_p * self.gains, velocity=v_p * self.gains, force=force / self.gains
        )

    def frequency_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """Displacement of each stage per volt, complex, shape ``(len(f), 3)`` (m/V)."""
        s = 2j * np.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        resolvent = s[:, None, None] * np.eye(2) - self.A
        h = (self.C[0] @ np.linalg.solve(resolvent, np.broadcast_to(self.B, (s.size, 2, 1))))[:, 0]
        return h[:, None] * self.gains

    def peak_velocity(self) -> np.ndarray:
        """The fastest each stage moves per volt of drive amplitude (m/s per V): the L1 norm of
        the stack velocity's impulse response through each stage's gain."""
        return impulse_l1(self.A, self.B[:, 0], self.C[1:2])[0] * self.gains

    def discretise(self, dt: float, hold: Hold = "zoh") -> DiscreteModel:
        """The exact discretisation for a step of ``dt`` seconds (see :class:`DiscreteModel`)."""
        return DiscreteModel(self, dt, hold)


class DiscreteModel:
    """The model sampled every ``dt`` seconds, exact for the chosen input hold; a
    :class:`~pfh_ros.model.protocol.Discrete`.

    ``zoh``: each input sample is held until the next (exact for piecewise-constant input).
    ``foh``: the input is linear between samples (exact for piecewise-linear input; removes
    the ZOH's half-sample lag at the cost of knowing the next sample). Both come from one
    matrix exponential of the augmented system, as :func:`scipy.signal.cont2discrete` does::

        x[k+1] = Phi x[k] + Gamma1 u[k] + Gamma2 (u[k+1] - u[k])     (Gamma2 = 0 for zoh)
    """

    def __init__(self, model: ActuatorModel, dt: float, hold: Hold = "zoh"):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: {dt!r} is out of range: must be a finite step > 0 s")
        if hold not in HOLDS:
            raise ValueError(f"hold: {hold!r} is not allowed: must be one of {', '.join(HOLDS)}")
        self.model, self.dt, self.hold = model, float(dt), hold
        n, m = model.B.shape
        augmented = np.zeros((n + 2 * m, n + 2 * m))
        augmented[:n, :n] = model.A * dt
        augmented[:n, n : n + m] = model.B * dt
        augmented[n : n + m, n + m :] = np.eye(m)
        blocks = linalg.expm(augmented)
        self.Phi = blocks[:n, :n]
        self.Gamma1 = blocks[:n, n : n + m]
        self.Gamma2 = blocks[:n, n + m :] if hold == "foh" else np.zeros((n, m))
        # The batch simulator runs on xi = x - Gamma2 u, a plain state space in u:
        # xi[k+1] = Phi xi[k] + Bxi u[k].
        self._Bxi = self.Gamma1 + (self.Phi - np.eye(n)) @ self.Gamma2
        self._filters = [self._state_filter(j) for j in range(n)]

    def _state_filter(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Transfer function u -> xi_j and the map from an initial xi to lfilter's zi.

        For a 2-state system adj(zI - Phi) = (z - tr Phi) I + Phi, so the numerator is
        ``[0, r B, r (Phi - tr Phi I) B]`` and the denominator ``[1, -tr Phi, det Phi]`` with
        det Phi = exp(tr A dt) exactly. Written out, not via ``ss2tf``: its difference of
        characteristic polynomials loses digits when dt is small against the mode.
        """
        n = self.Phi.shape[0]
        row = np.eye(n)[j]
        trace = np.trace(self.Phi)
        num = np.array(
            [0.0, row @ self._Bxi[:, 0], row @ (self.Phi - trace * np.eye(n)) @ self._Bxi[:, 0]]
        )
        den = np.array([1.0, -trace, np.exp(np.trace(self.model.A) * self.dt)])
        # lfilter's state zi that reproduces the free response row @ Phi^k @ xi0, k < n.
        basis = np.column_stack(
            [signal.lfilter(num, den, np.zeros(n), zi=e)[0] for e in np.eye(n)]
        )
        observe = np.vstack([row @ np.linalg.matrix_power(self.Phi, k) for k in range(n)])
        return num, den, np.linalg.solve(basis, observe)

    def simulate(self, voltage: np.ndarray, x0: np.ndarray | None = None) -> Trajectory:
        """Run the whole input ``voltage[k]`` (V at t = k*dt) from state ``x0`` (default: rest
        at 0 V); the trajectory's record holds the states ``[p2, q3]``.

        Runs at compiled speed (:func:`scipy.signal.lfilter`); sample k of the result is the
        state at t = k*dt, before input k acts.
        """
        u = np.asarray(voltage, dtype=float)
        if u.ndim != 1 or u.size == 0:
            raise ValueError("voltage: expected a non-empty 1-D array")
        if not np.all(np.isfinite(u)):
            raise ValueError("voltage: every sample must be finite")
        x0 = np.zeros(2) if x0 is None else np.asarray(x0, dtype=float)
        gamma2 = self.Gamma2[:, 0]
        xi0 = x0 - gamma2 * u[0]
        # One contiguous row per state; .T gives (N, 2) without a copy.
        rows = np.empty((2, u.size))
        for j, (num, den, zi_map) in enumerate(self._filters):
            rows[j], _ = signal.lfilter(num, den, u, zi=zi_map @ xi0)
            if gamma2[j] != 0.0:
                rows[j] += gamma2[j] * u
        return Trajectory(self, u, rows.T)

    def stepper(self, x0: np.ndarray | None = None, voltage: float = 0.0) -> Stepper:
        """A real-time stepper from ``x0`` (default: rest under ``voltage``) with input
        ``voltage`` (V)."""
        return Stepper(self, x0, voltage)

    @property
    def transition(self) -> np.ndarray:
        """Phi, the state transition over one step."""
        return self.Phi

    @property
    def matrices(self) -> tuple[np.ndarray, ...]:
        """Phi, Gamma1 and Gamma2."""
        return self.Phi, self.Gamma1, self.Gamma2

    def record_signals(self, record: np.ndarray, voltage: np.ndarray) -> StageSignals:
        """Per-stage signals from recorded states ``[p2, q3]`` and the voltage (V)."""
        return self.model.stage_signals(record, voltage)

    def record_stack_voltage(self, record: np.ndarray, voltage: np.ndarray) -> np.ndarray:
        """The voltage at the stack (V): the command itself (the paper's ideal drive)."""
        return voltage

    def record_current(self, record: np.ndarray, voltage: np.ndarray) -> np.ndarray:
        """The mean drive current over the step that ends at each sample (A), as
        :attr:`Stepper.current` gives it: the charge C*dV + T_em*dx_p of the step over dt, 0
        at the first sample. Under zoh the step to sample k holds the voltage k-1, to which
        it jumps at its start from the voltage k-2; under foh it ramps from k-1 to k."""
        p = self.model.params
        u = np.asarray(voltage, dtype=float)
        held = u if self.hold == "foh" else np.concatenate([u[:1], u[:-1]])
        charge = np.zeros(u.size)
        charge[1:] = p.psa_capacitance * np.diff(held) + p.transformer_ratio * np.diff(
            np.asarray(record, dtype=float)[:, 1]
        )
        return charge / self.dt


class Stepper:
    """Advances the model step by step in real time; the hot path of actuator_node; a
    :class:`~pfh_ros.model.protocol.Stepper`.

    The state is physical (``[p2, q3]``), so :meth:`rebind` can swap in a model with new
    parameters or step without a jump. Plain floats: a step costs about 1 µs.
    """

    def __init__(
        self, discrete: DiscreteModel, x0: np.ndarray | None = None, voltage: float = 0.0
    ):
        self.steps = 0
        self.rebind(discrete)
        self.reset(x0, voltage)

    def rebind(self, discrete: DiscreteModel) -> None:
        """Continue from the current state with another discretisation (new parameters or dt)."""
        self.discrete = discrete
        (self._a11, self._a12), (self._a21, self._a22) = discrete.Phi.tolist()
        self._g1 = discrete.Gamma1[:, 0].tolist()
        self._g2 = discrete.Gamma2[:, 0].tolist()
        p = discrete.model.params
        self._gains = p.stage_gains
        self._inverse_mass = 1.0 / p.psa_mass
        self._force_per_volt = tuple(p.transformer_ratio / g for g in self._gains)
        rate = 1.0 / discrete.dt
        self._charge = (p.psa_capacitance * rate, p.transformer_ratio * rate)

    @property
    def state(self) -> np.ndarray:
        """The state ``[p2, q3]`` now."""
        return np.array([self.p2, self.q3])

    @property
    def current(self) -> float:
        """The mean drive current over the last step, the charge C*dV + T_em*dx_p it took
        over dt (A); 0 before the first step."""
        x_before, u_before = self._before
        return self._charge[0] * (self.voltage - u_before) + self._charge[1] * (self.q3 - x_before)

    def reset(self, x0: np.ndarray | None = None, voltage: float = 0.0) -> None:
        """Back to ``x0`` (default: rest under ``voltage``) with input ``voltage`` (V)."""
        x = self.discrete.model.rest_state(voltage) if x0 is None else np.asarray(x0, float)
        self.p2, self.q3 = float(x[0]), float(x[1])
        self.voltage = float(voltage)
        self._before = (self.q3, self.voltage)

    def step(self, voltage: float, count: int = 1) -> None:
        """Advance ``count`` steps with input ``voltage``.

        zoh: ``voltage`` is held from now over the steps. foh: the input ramps from the
        previous voltage to ``voltage`` over the first step and stays there after.
        """
        u = float(voltage)
        if not np.isfinite(u):
            raise ValueError(f"voltage: {voltage!r} is not a finite number")
        if count < 1:
            raise ValueError(f"count: {count!r} is out of range: must be >= 1")
        g1a, g1b = self._g1
        g2a, g2b = self._g2
        a11, a12, a21, a22 = self._a11, self._a12, self._a21, self._a22
        # First step: foh ramps from the previous input (Gamma2 carries the ramp), zoh holds u.
        # Gamma2 is zero for zoh, so one formula serves both.
        held = self.voltage if self.discrete.hold == "foh" else u
        ramp = u - held
        p2, q3 = self.p2, self.q3
        before = (q3, self.voltage)
        p2, q3 = (
            a11 * p2 + a12 * q3 + g1a * held + g2a * ramp,
            a21 * p2 + a22 * q3 + g1b * held + g2b * ramp,
        )
        if count > 1:
            for _ in range(count - 2):
                p2, q3 = a11 * p2 + a12 * q3 + g1a * u, a21 * p2 + a22 * q3 + g1b * u
            before = (q3, u)
            p2, q3 = a11 * p2 + a12 * q3 + g1a * u, a21 * p2 + a22 * q3 + g1b * u
        self.p2, self.q3, self.voltage, self._before = p2, q3, u, before
        self.steps += count

    def signals(self) -> StageSignals:
        """Per-stage position, velocity and force now, shape ``(3,)`` each."""
        return self.discrete.model.stage_signals(self.state, self.voltage)

    def stage_values(self) -> tuple[Triple, Triple, Triple]:
        """:meth:`signals` as plain floats ``(position, velocity, force)``: no array made."""
        q3, v, u = self.q3, self.p2 * self._inverse_mass, self.voltage
        g0, g1, g2 = self._gains
        f0, f1, f2 = self._force_per_volt
        return (q3 * g0, q3 * g1, q3 * g2), (v * g0, v * g1, v * g2), (u * f0, u * f1, u * f2)
