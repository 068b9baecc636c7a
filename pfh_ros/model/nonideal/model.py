"""The non-ideal actuator: the paper's stack with hysteresis, creep, an output load, fluid
compliance, seal friction, leakage and drive electronics (each switched by ``config/``).

Coordinates: every mechanical quantity of the output side is written at the stack, through
the total gain G = AF_f*AF_h (an output mass m looks like m*G^2, a force F like F*G, an output
displacement z like z/G). The linear part, with the effective voltage ``u`` (after the
hysteresis), the load force ``F`` and the seal friction ``f`` as inputs::

    effort = T_em*g_c*(u + gamma_c*sum_i c_i)        (creep lags: dc_i/dt = (u - c_i)/tau_i)

    rigid fluid (one body, the stack carrying the output):
        M1*dv/dt = effort - K1*x - C1*v + G*F + G*f,  M1 = m_p + m_out*G^2, K1 = k + k_L*G^2,
                                                      C1 = c_p + c_v*G^2
    compliant fluid (the oil between the pistons; states x_p, v_p, y, v_y, delta):
        m_p*dv_p/dt = effort - k*x_p - c_p*v_p - k_f*delta
        M*dv_y/dt   = k_f*delta - k_L*G^2*y - c_v*G^2*v_y + G*F + G*f,  M = m_out*G^2
        d delta/dt  = v_p - v_y - delta/tau_leak,   k_f = AF_f^2*A_1^2*beta_e/V_0,
                                                    tau_leak = V_0/(beta_e*G_leak)

with k = k_p (+ k_s with flexure loading), 1/beta_e = (1 - a)/beta + a/p_air,
G_leak = pi*d_2*h^3/(12*eta*l), V_0 = pi/4*D_c^2*h_c and A_1 = pi/4*d_1^2. The drive: the
stack voltage V_s charges C through R from the command with the current limit; the drive
current is i = C*dV_s/dt + T_em*dx_p/dt. :mod:`pfh_ros.model.nonideal.kernel` holds the update.

Longer than 500 lines on purpose: the continuous model, its state, its discretisation and its
stepper share one layout (the state's indices, the recorded columns of :data:`OUTPUTS`, the
matrices the kernel multiplies by), and each makes the next (``discretise``, ``stepper``). Apart,
the model's module would import the discretisation's, which needs the model's: a circle, or a
discretisation reaching into another module's internals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from pfh_ros.model.names import HOLDS
from pfh_ros.model.nonideal import kernel
from pfh_ros.model.nonideal.hysteresis import PrandtlIshlinskii, bouc_wen_scale
from pfh_ros.model.params import ActuatorParams
from pfh_ros.model.protocol import (
    Mode,
    StageSignals,
    Trajectory,
    Triple,
    impulse_l1,
    oscillating_modes,
)

#: Binary fractions of a substep at which a stopping slide is cut: 2**-(LEVELS-1).
LEVELS = 7
#: A substep is at most this fraction of the time in which the output's velocity response to
#: its own force falls to half (a sixth of the period of the mode it sits on).
SUBSTEP_FRACTION = 0.25
#: Recorded columns: the linear outputs, then the stack voltage and the drive current.
OUTPUTS = ("x_p", "v_p", "z_out", "v_out", "effort", "motion_current", "stack_voltage", "current")


class NonidealModel:
    """The continuous non-ideal model for one parameter set (see the module docstring); a
    :class:`~pfh_ros.model.protocol.Model`."""

    def __init__(self, params: ActuatorParams):
        self.params = p = params
        self.gain = p.flexure_gain * p.hydraulic_gain
        self.stiffness = p.psa_stiffness + (p.flexure_stiffness if p.flexure_loading else 0.0)
        self.output_mass = p.output_piston_mass + p.load_mass
        self.two_body = p.fluid_bulk_modulus > 0.0
        area_in = math.pi / 4.0 * p.input_piston_diameter**2
        self.chamber_volume = math.pi / 4.0 * p.chamber_diameter**2 * p.chamber_depth
        self.output_area = area_in / p.hydraulic_gain
        self.bulk_modulus = 0.0
        if self.two_body:
            a = p.entrained_air_fraction
            self.bulk_modulus = 1.0 / ((1.0 - a) / p.fluid_bulk_modulus + a / p.air_pressure)
        self.fluid_stiffness = (
            (p.flexure_gain * area_in) ** 2 * self.bulk_modulus / self.chamber_volume
        )
        self.leak_conductance = (
            math.pi
            * p.output_piston_diameter
            * p.leakage_clearance**3
            / (12.0 * p.oil_viscosity * p.leakage_length)
        )
        self.creep_times = self._creep_times()
        self.creep_norm = 1.0 / (
            1.0
            + p.creep_per_decade
            * float(np.sum(1.0 - np.exp(-p.creep_start_time / self.creep_times)))
        )
        self.hysteresis_kind, self.hysteresis_params, self.hysteresis_size = self._hysteresis()
        self._build()

    def _creep_times(self) -> np.ndarray:
        p = self.params
        if p.creep_per_decade == 0.0:
            return np.zeros(0)
        decades = math.ceil(math.log10(p.creep_end_time / p.creep_start_time) - 1e-9)
        return p.creep_start_time * 10.0 ** (np.arange(decades) + 0.5)

    def _hysteresis(self) -> tuple[int, np.ndarray, int]:
        p = self.params
        if p.hysteresis_model == "bouc_wen":
            scale = bouc_wen_scale(
                p.hysteresis_reference_pp, p.bouc_wen_alpha, p.bouc_wen_beta, p.bouc_wen_gamma
            )
            return (
                kernel.BOUC_WEN,
                np.array([scale, p.bouc_wen_alpha, p.bouc_wen_beta, p.bouc_wen_gamma]),
                1,
            )
        if p.hysteresis_model == "prandtl_ishlinskii":
            plain = PrandtlIshlinskii.from_params(
                p.pi_operator_count, p.pi_threshold_max, p.pi_hysteretic_fraction
            )
            scale = p.hysteresis_reference_pp / plain.loop_stroke(p.hysteresis_reference_pp)
            op = self.prandtl_ishlinskii = PrandtlIshlinskii.from_params(
                p.pi_operator_count, p.pi_threshold_max, p.pi_hysteretic_fraction, scale
            )
            return (
                kernel.PRANDTL_ISHLINSKII,
                np.concatenate([[op.w0], op.weights, op.thresholds]),
                op.thresholds.size,
            )
        return kernel.NO_HYSTERESIS, np.zeros(1), 1

    @property
    def hysteresis_scale(self) -> float:
        """s: the factor that keeps the free stroke at the reference drive (1 without
        hysteresis)."""
        if self.hysteresis_kind == kernel.BOUC_WEN:
            return float(self.hysteresis_params[0])
        if self.hysteresis_kind == kernel.PRANDTL_ISHLINSKII:
            p = self.params
            return p.hysteresis_reference_pp / PrandtlIshlinskii.from_params(
                p.pi_operator_count, p.pi_threshold_max, p.pi_hysteretic_fraction
            ).loop_stroke(p.hysteresis_reference_pp)
        return 1.0

    def _build(self) -> None:
        p, g = self.params, self.gain
        t_em = p.transformer_ratio
        creep = self.creep_times.size
        mech = 5 if self.two_body else 2
        n = mech + creep
        a = np.zeros((n, n))
        b = np.zeros((n, 3))
        effort_row = np.zeros(n)
        effort_row[mech:] = t_em * self.creep_norm * p.creep_per_decade
        effort_u = t_em * self.creep_norm
        viscous = p.seal_viscous_friction * g**2
        spring = p.load_stiffness * g**2
        if self.two_body:
            mass = self.output_mass * g**2
            a[0, 1] = 1.0
            a[1, :] += effort_row / p.psa_mass
            a[1, 0] -= self.stiffness / p.psa_mass
            a[1, 1] -= p.psa_damping / p.psa_mass
            a[1, 4] -= self.fluid_stiffness / p.psa_mass
            b[1, 0] = effort_u / p.psa_mass
            a[2, 3] = 1.0
            a[3, 4] = self.fluid_stiffness / mass
            a[3, 2] = -spring / mass
            a[3, 3] = -viscous / mass
            b[3, 1] = b[3, 2] = g / mass
            a[4, 1], a[4, 3] = 1.0, -1.0
            if self.leak_conductance > 0.0:
                a[4, 4] = -self.bulk_modulus * self.leak_conductance / self.chamber_volume
            self.position_index, self.velocity_index, self.body_mass = 2, 3, mass
        else:
            mass = p.psa_mass + self.output_mass * g**2
            a[0, 1] = 1.0
            a[1, :] += effort_row / mass
            a[1, 0] -= (self.stiffness + spring) / mass
            a[1, 1] -= (p.psa_damping + viscous) / mass
            b[1, 0] = effort_u / mass
            b[1, 1] = b[1, 2] = g / mass
            self.position_index, self.velocity_index, self.body_mass = 0, 1, mass
        for i, tau in enumerate(self.creep_times):
            a[mech + i, mech + i] = -1.0 / tau
            b[mech + i, 0] = 1.0 / tau
        self.A, self.B = a, b
        out = self.position_index
        c = np.zeros((6, n))
        c[0, 0], c[1, 1], c[2, out], c[3, out + 1] = 1.0, 1.0, 1.0, 1.0
        c[4] = effort_row
        c[5, 1] = t_em
        self.C = c
        self.D = np.zeros(6)
        self.D[4] = effort_u
        self.mechanical_states = mech

    @property
    def body_index(self) -> tuple[int, int]:
        """(position, velocity) state indices of the body that carries the seal friction."""
        return self.position_index, self.velocity_index

    def stuck_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """A and B with the friction body clamped (its position and velocity held)."""
        a, b = self.A.copy(), self.B.copy()
        for i in self.body_index:
            a[i] = 0.0
            b[i] = 0.0
        return a, b

    def rest_state(self, voltage: float = 0.0) -> NonidealState:
        """At rest after a long hold of ``voltage`` with the chamber sealed: hysteresis without
        memory, creep settled, the mechanics in equilibrium without friction."""
        p, g = self.params, self.gain
        hyst = np.zeros(self.hysteresis_size)
        if self.hysteresis_kind == kernel.PRANDTL_ISHLINSKII:
            hyst[:] = voltage
        u = float(
            kernel.hysteresis_output(
                self.hysteresis_kind, hyst, float(voltage), self.hysteresis_params
            )
        )
        x = np.zeros(self.A.shape[0])
        x[self.mechanical_states :] = u
        x_p, y, delta = self._statics(self._settled_effort(u), g * p.load_force)
        if self.two_body:
            x[0], x[2], x[4] = x_p, y, delta
        else:
            x[0] = x_p
        return NonidealState(
            x=x,
            electrical=np.array([float(voltage), 0.0, u]),
            hysteresis=hyst,
            friction=np.zeros(1, dtype=np.int64),
        )

    def _settled_effort(self, u: float) -> float:
        """The effort (N) once the creep has settled under the effective voltage ``u`` (V)."""
        p = self.params
        return (
            p.transformer_ratio
            * self.creep_norm
            * u
            * (1.0 + p.creep_per_decade * self.creep_times.size)
        )

    def _statics(self, effort: float, load: float) -> tuple[float, float, float]:
        """The mechanics at rest with the chamber sealed under ``effort`` and the output
        ``load`` (N, at the stack), without friction: ``(x_p, y, delta)`` (m; y = x_p and
        delta = 0 for a rigid fluid)."""
        spring = self.params.load_stiffness * self.gain**2
        if self.two_body:
            k, kf = self.stiffness, self.fluid_stiffness
            # k x_p + kf d = E;  kf d - spring y + load = 0;  d = x_p - y
            m = np.array([[k, 0.0, kf], [0.0, -spring, kf], [1.0, -1.0, -1.0]])
            x_p, y, delta = np.linalg.solve(m, [effort, -load, 0.0])
            return float(x_p), float(y), float(delta)
        x_p = (effort + load) / (self.stiffness + spring)
        return x_p, x_p, 0.0

    def stage_signals(self, record: np.ndarray) -> StageSignals:
        """Per-stage position, velocity and force from recorded rows (columns of
        :data:`OUTPUTS`)."""
        gains = np.array(self.params.stage_gains)
        x_p, v_p, z, v_z, effort = (record[..., i] for i in range(5))
        position = np.stack([x_p, self.params.flexure_gain * x_p, gains[2] * z], axis=-1)
        velocity = np.stack([v_p, self.params.flexure_gain * v_p, gains[2] * v_z], axis=-1)
        return StageSignals(position=position, velocity=velocity, force=effort[..., None] / gains)

    def small_signal_gain(self) -> float:
        """Effective volts per stack volt for small signals: the hysteresis's initial slope."""
        if self.hysteresis_kind == kernel.BOUC_WEN:
            return float(self.hysteresis_params[0] * (1.0 - self.params.bouc_wen_alpha))
        if self.hysteresis_kind == kernel.PRANDTL_ISHLINSKII:
            return float(self.hysteresis_params[0])
        return 1.0

    def dc_gain(self) -> np.ndarray:
        """Small-signal displacement of each stage per command volt at rest, shape ``(3,)``
        (m/V): as :meth:`rest_state`, creep settled and the chamber sealed (so that a free
        output behind a leaking seal still has one), the hysteresis at its initial slope."""
        settled = self._settled_effort(self.small_signal_gain()) / self.params.transformer_ratio
        return self.static_gains() * settled

    def static_gains(self) -> np.ndarray:
        """Displacement of each stage per effective stack volt at rest, shape ``(3,)`` (m/V):
        the effort ``T_em`` of creep at its reference time, without a load force, the chamber
        sealed (the fluid and a load spring in series behind the stack)."""
        x_p, y, _ = self._statics(self.params.transformer_ratio, 0.0)
        gains = self.params.stage_gains
        return np.array([x_p, gains[1] * x_p, gains[2] * y])

    def modes(self) -> tuple[Mode, ...]:
        """The oscillating modes of the linear part (stack, output on the fluid), lowest
        first; creep and leakage only decay."""
        return oscillating_modes(self.A)

    def output_mass_at(self, frequency_hz: float) -> float:
        """kg: the output mass whose load mode, undamped, lies at ``frequency_hz`` (the output
        on the fluid in series with the stack's spring, with the load spring; the stack's own
        mass neglected). 0 for a rigid fluid (no load mode of the output alone)."""
        if not self.two_body:
            return 0.0
        k, kf = self.stiffness, self.fluid_stiffness
        spring = k * kf / (k + kf) + self.params.load_stiffness * self.gain**2
        return spring / ((2.0 * math.pi * frequency_hz) ** 2 * self.gain**2)

    def lowest_mode(self) -> Mode | None:
        """The lowest oscillating mode: the reflected load's, where there is an output mass
        (None: no mode oscillates)."""
        modes = self.modes()
        return modes[0] if modes else None

    def frequency_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """Small-signal displacement of each stage per command volt, complex, ``(len(f), 3)``:
        the drive's RC, the hysteresis at its initial slope, creep, load and fluid; Coulomb
        friction and the current limit left out (a small signal would stick or not saturate)."""
        s = 2j * np.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        n = self.A.shape[0]
        resolvent = s[:, None, None] * np.eye(n) - self.A
        x = np.linalg.solve(resolvent, np.broadcast_to(self.B[:, :1], (s.size, n, 1)))[..., 0]
        drive = 1.0 / (1.0 + s * self.params.drive_resistance * self.params.psa_capacitance)
        h = x * (drive * self.small_signal_gain())[:, None]
        gains = np.array(self.params.stage_gains)
        return np.stack(
            [h[:, 0], gains[1] * h[:, 0], gains[2] * h[:, self.position_index]], axis=-1
        )

    def peak_velocity(self) -> np.ndarray:
        """The fastest each stage moves per volt of drive amplitude (m/s per V), small-signal
        as :meth:`frequency_response`: the drive's RC in series with the linear part, the
        hysteresis at its initial slope; Coulomb friction and the current limit left out."""
        n = self.A.shape[0]
        rc = self.params.drive_resistance * self.params.psa_capacitance
        b = self.B[:, 0] * self.small_signal_gain()
        a = self.A
        if rc > 0.0:  # the stack's voltage a state: dV_s/dt = (V - V_s) / RC
            a = np.block([[a, b[:, None]], [np.zeros((1, n)), -1.0 / rc]])
            b = np.concatenate([np.zeros(n), [1.0 / rc]])
        gains = self.params.stage_gains
        c = np.zeros((3, a.shape[0]))
        c[0, 1], c[1, 1], c[2, self.velocity_index] = gains[0], gains[1], gains[2]
        return impulse_l1(a, b, c)

    def substep_limit(self) -> float:
        """The longest substep for the seal friction (s; infinite without Coulomb friction)."""
        if self.params.seal_coulomb_friction == 0.0:
            return math.inf
        times = np.geomspace(1e-8, 10.0, 2000)
        # The body's velocity after an impulse of its own force, summed over the modes.
        eigenvalues, vectors = np.linalg.eig(self.A)
        weights = vectors[self.velocity_index] * np.linalg.solve(vectors, self.B[:, 2])
        # Summed, not multiplied by the matrix-vector product: a threaded BLAS call on a
        # loaded machine costs several times the sum.
        response = (np.exp(np.outer(times, eigenvalues)) * weights).sum(axis=1).real
        below = np.nonzero(response < 0.5 * self.B[self.velocity_index, 2])[0]
        return SUBSTEP_FRACTION * (times[below[0]] if below.size else times[-1])

    def discretise(self, dt: float, hold: str = "zoh") -> NonidealDiscrete:
        """The model stepped every ``dt`` seconds (see :class:`NonidealDiscrete`)."""
        return NonidealDiscrete(self, dt, hold)


@dataclass
class NonidealState:
    """The full state: linear states ``x``, ``electrical = [V_s, i_amp, u_eff]``, the
    hysteresis state and the friction state (0 stuck, +-1 sliding that way)."""

    x: np.ndarray
    electrical: np.ndarray
    hysteresis: np.ndarray
    friction: np.ndarray

    def copy(self) -> NonidealState:
        return NonidealState(
            self.x.copy(), self.electrical.copy(), self.hysteresis.copy(), self.friction.copy()
        )


def _expm_levels(
    a: np.ndarray, b: np.ndarray, dt: float, levels: int
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Phi, Gamma (held inputs) and the ramp column of input 0 over ``dt / 2**level`` for each
    level below ``levels``: one matrix exponential of the augmented system over the finest
    step, balanced first (the states span many orders of magnitude), squared for each coarser
    one (exp(2M) = exp(M)**2, the squaring that expm itself ends with). The augmented input
    ramps from 0 to 1 over the finest step, so to 2**k over k squarings: its column is scaled
    back."""
    n, m = b.shape
    step = dt / 2 ** (levels - 1)
    aug = np.zeros((n + m + 1, n + m + 1))
    aug[:n, :n] = a * step
    aug[:n, n : n + m] = b * step
    aug[n, n + m] = 1.0
    balanced, (scale, _) = linalg.matrix_balance(aug, permute=False, separate=True)
    unbalance = scale[:, None] / scale[None, :]
    power = linalg.expm(balanced)
    out = []
    for k in range(levels):
        blocks = power * unbalance
        out.append((blocks[:n, :n], blocks[:n, n : n + m], blocks[:n, n + m] / 2**k))
        power = power @ power
    return out[::-1]


class NonidealDiscrete:
    """The non-ideal model stepped every ``dt`` seconds; the command held (``zoh``) or linear
    between samples (``foh``); a :class:`~pfh_ros.model.protocol.Discrete`. The linear part is
    exact for an input linear over each substep; ``n_sub`` substeps per step keep the seal
    friction resolved (one without it)."""

    def __init__(self, model: NonidealModel, dt: float, hold: str = "zoh"):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: {dt!r} is out of range: must be a finite step > 0 s")
        if hold not in HOLDS:
            raise ValueError(f"hold: {hold!r} is not allowed: must be one of {', '.join(HOLDS)}")
        self.model, self.dt, self.hold = model, float(dt), hold
        self.n_sub = max(1, math.ceil(dt / model.substep_limit() - 1e-9))
        sub = self.dt / self.n_sub
        n = model.A.shape[0]
        self.phi = np.zeros((LEVELS, 2, n, n))
        self.gam = np.zeros((LEVELS, 2, n, 3))
        self.ramp = np.zeros((LEVELS, 2, n))
        modes = [(model.A, model.B), model.stuck_matrices()]
        levels = LEVELS if model.params.seal_coulomb_friction > 0.0 else 1
        for mode, (a, b) in enumerate(modes):
            for level, blocks in enumerate(_expm_levels(a, b, sub, levels)):
                self.phi[level, mode], self.gam[level, mode], self.ramp[level, mode] = blocks
        v = model.velocity_index
        self.holdrow = np.concatenate([model.A[v], model.B[v, :2], [model.body_mass / model.gain]])
        p = model.params
        self._ideal_zoh = (
            hold == "zoh" and p.drive_resistance == 0.0 and p.drive_current_limit == 0.0
        )

    def run(self, commands: np.ndarray, state: NonidealState, record: np.ndarray) -> None:
        """Advance ``state`` in place over ``commands.size - 1`` steps, rows written to
        ``record``."""
        m, p = self.model, self.model.params
        kernel.advance(
            commands,
            self.hold == "foh",
            self.n_sub,
            self.dt,
            state.x,
            state.electrical,
            state.hysteresis,
            state.friction,
            self.phi,
            self.gam,
            self.ramp,
            self.holdrow,
            p.seal_coulomb_friction,
            p.load_force,
            m.velocity_index,
            m.hysteresis_kind,
            m.hysteresis_params,
            p.psa_capacitance,
            p.drive_resistance,
            p.drive_current_limit,
            self._ideal_zoh,
            m.C,
            m.D,
            record,
        )

    def record_now(self, state: NonidealState) -> np.ndarray:
        """One row of :data:`OUTPUTS` for ``state``."""
        m = self.model
        linear = m.C @ state.x + m.D * state.electrical[2]
        return np.concatenate([linear, [state.electrical[0], state.electrical[1] + linear[5]]])

    def simulate(self, voltage: np.ndarray, x0: NonidealState | None = None) -> Trajectory:
        """Run the command record ``voltage[k]`` (V at t = k*dt) from the state ``x0``
        (default: rest at 0 V); the trajectory's record holds the columns of
        :data:`OUTPUTS`. Sample k is the state at t = k*dt, as
        :meth:`pfh_ros.model.linear.DiscreteModel.simulate`."""
        u = np.ascontiguousarray(voltage, dtype=float)
        if u.ndim != 1 or u.size == 0:
            raise ValueError("voltage: expected a non-empty 1-D array")
        if not np.all(np.isfinite(u)):
            raise ValueError("voltage: every sample must be finite")
        state = self.model.rest_state(0.0) if x0 is None else x0.copy()
        record = np.empty((u.size, len(OUTPUTS)))
        record[0] = self.record_now(state)
        if u.size > 1:
            self.run(u, state, record[1:])
        return Trajectory(self, u, record)

    def stepper(self, x0: NonidealState | None = None, voltage: float = 0.0) -> NonidealStepper:
        """A real-time stepper from ``x0`` (default: rest under ``voltage``) with the command
        ``voltage`` (V)."""
        return NonidealStepper(self, x0, voltage)

    @property
    def transition(self) -> np.ndarray:
        """The transition over a whole substep with the friction body free (clamping it only
        removes modes)."""
        return self.phi[0, 0]

    @property
    def matrices(self) -> tuple[np.ndarray, ...]:
        """The transitions, held-input and ramp matrices of every level and mode."""
        return self.phi, self.gam, self.ramp

    def record_signals(self, record: np.ndarray, voltage: np.ndarray) -> StageSignals:
        """Per-stage signals from recorded rows (columns of :data:`OUTPUTS`)."""
        return self.model.stage_signals(record)

    def record_stack_voltage(self, record: np.ndarray, voltage: np.ndarray) -> np.ndarray:
        """The voltage at the stack (V), after the drive electronics, from recorded rows."""
        return record[:, OUTPUTS.index("stack_voltage")]

    def record_current(self, record: np.ndarray, voltage: np.ndarray) -> np.ndarray:
        """The drive current i = C*dV_s/dt + T_em*dx_p/dt at each sample (A)."""
        return record[:, OUTPUTS.index("current")]


class NonidealStepper:
    """The real-time stepper of the non-ideal model; a
    :class:`~pfh_ros.model.protocol.Stepper`."""

    def __init__(
        self, discrete: NonidealDiscrete, x0: NonidealState | None = None, voltage: float = 0.0
    ):
        self.steps = 0
        self.rebind(discrete)
        self.reset(x0, voltage)

    def rebind(self, discrete: NonidealDiscrete) -> None:
        """Continue with another discretisation of a model of the same structure (new dt,
        hold or values). A model of another structure (other effects on) starts from rest."""
        old = getattr(self, "discrete", None)
        self.discrete = discrete
        same = old is not None and (
            old.model.A.shape == discrete.model.A.shape
            and old.model.hysteresis_kind == discrete.model.hysteresis_kind
            and old.model.hysteresis_size == discrete.model.hysteresis_size
        )
        if old is not None and not same:
            self.reset(None, self.voltage)

    def reset(self, x0: NonidealState | None = None, voltage: float = 0.0) -> None:
        """Back to ``x0`` (default: rest under ``voltage``) with the command ``voltage`` (V)."""
        self.state = self.discrete.model.rest_state(voltage) if x0 is None else x0.copy()
        self.voltage = float(voltage)
        self._last = self.discrete.record_now(self.state)

    def step(self, voltage: float, count: int = 1) -> None:
        """Advance ``count`` steps with command ``voltage`` (foh: ramp from the previous
        command over the first step, then held; zoh: held)."""
        u = float(voltage)
        if not np.isfinite(u):
            raise ValueError(f"voltage: {voltage!r} is not a finite number")
        if count < 1:
            raise ValueError(f"count: {count!r} is out of range: must be >= 1")
        commands = np.full(count + 1, u)
        commands[0] = self.voltage
        record = np.empty((count, len(OUTPUTS)))
        self.discrete.run(commands, self.state, record)
        self._last = record[-1]
        self.voltage = u
        self.steps += count

    def signals(self) -> StageSignals:
        """Per-stage position, velocity and force now, shape ``(3,)`` each."""
        return self.discrete.model.stage_signals(self._last)

    def stage_values(self) -> tuple[Triple, Triple, Triple]:
        """:meth:`signals` as plain floats ``(position, velocity, force)``."""
        signals = self.signals()
        return (
            tuple(signals.position.tolist()),
            tuple(signals.velocity.tolist()),
            tuple(signals.force.tolist()),
        )

    @property
    def current(self) -> float:
        """The drive current now (A)."""
        return float(self._last[OUTPUTS.index("current")])


__all__ = [
    "NonidealModel",
    "NonidealDiscrete",
    "NonidealStepper",
    "NonidealState",
    "OUTPUTS",
]
