"""What the servo adds to its PID for the realistic actuator (pure, no rclpy): the seal
friction fed forward and a filter at the load mode.

**Friction.** The output seal's Coulomb friction ``F_c`` (N) shifts the output stage by
``c*F_c`` against the motion, ``c`` being the stage's static compliance to a force on the
output piston (m/N; :func:`output_compliance`: 5.5 mm/N on the realistic preset, so its 0.2 N
cost 1.1 mm each way). :class:`CoulombFeedforward` adds that shift, in metres asked of the
plant, along the reference's velocity ``v``::

    f = c*F_c*tanh(v/v_b)                        (a smooth sign; v_b the small-velocity band)

With the friction as configured, a plant driven so tracks a ramp without steady error (the
test works it out by hand). Viscous friction is linear: it is in the model's lowest mode, which
the inverse-dynamics feed-forward inverts already.

**The load mode.** On the realistic preset the output mass makes the lowest mode of the chain a
48 Hz one (damping ratio 0.35), and an integral gain high enough to break the stiction fast
puts the loop's phase crossover on it. :class:`Biquad` is a second-order section;
:func:`mode_filter` the notch that cancels the mode's poles, with zeros at the mode
(``w_n``, ``zeta``) and poles at the same frequency with the damping ``zeta_f``::

    N(s) = (s^2 + 2*zeta*w_n*s + w_n^2) / (s^2 + 2*zeta_f*w_n*s + w_n^2)

discretised by the bilinear transform prewarped at ``w_n`` (its unit DC gain kept), so the loop
sees a mode damped at ``zeta_f``; the feedback passes it, and so does the reference's position
feed-forward of a step (a step is not smooth enough for the inverse dynamics).
"""

from __future__ import annotations

import math

import numpy as np

from pfh_ros.model.factory import make_model
from pfh_ros.model.names import STAGES
from pfh_ros.model.params import ActuatorParams

FRICTIONS: tuple[str, ...] = ("none", "coulomb")
#: The adaptive Coulomb feed-forward's shift stays within this multiple of the configured one.
ADAPT_LIMIT = 3.0


def output_compliance(params: ActuatorParams, stage: str) -> float:
    """The stage's static displacement per newton pushing the output piston back (m/N): the
    difference of its rest positions under the configured load force and one newton less,
    the chamber sealed and creep settled (:meth:`~pfh_ros.model.protocol.Model.rest_state`).
    The paper's model has no output piston; a load force on it is the stack's stiffness
    seen through the gains (5.1 mm/N at the output)."""
    index = STAGES.index(stage)

    def rest(p: ActuatorParams) -> float:
        return make_model(p).discretise(1e-3).stepper(voltage=0.0).stage_values()[0][index]

    return rest(params) - rest(params.replace(load_force=params.load_force - 1.0))


class CoulombFeedforward:
    """The seal's Coulomb friction fed forward along the reference's velocity (metres asked of
    the plant): ``c*F_c*tanh(v/v_b)``. ``friction`` is F_c (N), ``compliance`` c (m/N),
    ``band`` v_b (m/s, > 0). With ``adaptation`` g (1/s) the shift ``s = c*F_c`` learns from
    the tracking error e along the motion, ``s += g*dt*e*tanh(v/v_b)`` (a friction
    stronger than configured leaves the stage behind, e along v), kept within
    ``[0, ADAPT_LIMIT*c*F_c]``."""

    def __init__(self, friction: float, compliance: float, band: float, adaptation: float = 0.0):
        if not band > 0.0:
            raise ValueError(f"band: {band!r} is out of range: must be > 0 m/s")
        self.nominal = float(friction) * float(compliance)
        self.shift = self.nominal
        self.band = float(band)
        self.adaptation = float(adaptation)

    @classmethod
    def from_params(
        cls, params: ActuatorParams, stage: str, band: float, adaptation: float = 0.0
    ) -> CoulombFeedforward:
        """From the parameters' seal friction and the stage's compliance."""
        return cls(
            params.seal_coulomb_friction, output_compliance(params, stage), band, adaptation
        )

    def __call__(self, velocity: float) -> float:
        """The shift (m) to add to the position asked for a reference moving at ``velocity``."""
        return self.shift * math.tanh(velocity / self.band)

    def learn(self, error: float, velocity: float, dt: float) -> None:
        """One sample of adaptation from the tracking ``error`` (m) while the reference moves
        at ``velocity`` (m/s)."""
        if self.adaptation > 0.0:
            step = self.adaptation * dt * error * math.tanh(velocity / self.band)
            self.shift = min(max(self.shift + step, 0.0), ADAPT_LIMIT * self.nominal)


class Biquad:
    """A second-order section ``y = (b0 + b1 z^-1 + b2 z^-2)/(1 + a1 z^-1 + a2 z^-2) x``
    (transposed direct form II), one :meth:`__call__` per sample."""

    def __init__(self, b: np.ndarray, a: np.ndarray):
        b, a = np.asarray(b, dtype=float), np.asarray(a, dtype=float)
        self.b, self.a = b / a[0], a / a[0]
        self.z1 = self.z2 = 0.0

    @property
    def dc_gain(self) -> float:
        return float(np.sum(self.b) / np.sum(self.a))

    def prime(self, value: float) -> None:
        """The state of a long hold of input ``value`` (the output ``dc_gain*value``)."""
        y = self.dc_gain * value
        self.z2 = self.b[2] * value - self.a[2] * y
        self.z1 = self.b[1] * value - self.a[1] * y + self.z2

    def __call__(self, x: float) -> float:
        b, a = self.b, self.a
        y = b[0] * x + self.z1
        self.z1 = b[1] * x - a[1] * y + self.z2
        self.z2 = b[2] * x - a[2] * y
        return float(y)


def mode_filter_coefficients(
    frequency: float, damping: float, filter_damping: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of the mode filter of the module docstring in z^-1 for the mode at
    ``frequency`` (rad/s) with ``damping`` and the filter's poles at ``filter_damping``,
    sampled every ``dt`` s (bilinear, prewarped at the mode)."""
    w = float(frequency)
    k = w / math.tan(w * dt / 2.0)

    def quadratic(zeta: float) -> np.ndarray:  # s^2 + 2*zeta*w*s + w^2 at s = k(1-q)/(1+q)
        return np.array(
            [
                k * k + 2 * zeta * w * k + w * w,
                2 * (w * w - k * k),
                k * k - 2 * zeta * w * k + w * w,
            ]
        )

    return quadratic(damping), quadratic(filter_damping)


def mode_filter(frequency: float, damping: float, filter_damping: float, dt: float) -> Biquad:
    """The mode filter as a :class:`Biquad` (see :func:`mode_filter_coefficients`)."""
    return Biquad(*mode_filter_coefficients(frequency, damping, filter_damping, dt))
