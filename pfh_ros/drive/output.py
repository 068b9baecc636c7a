"""What the device publishes: :class:`Sample`, and the sensor noise added to positions."""

from __future__ import annotations

import random
from typing import NamedTuple


class Sample(NamedTuple):
    """One published sample: the state at ``stamp_ns`` (simulated instant on the clock).

    ``position`` (m, noise included), ``velocity`` (m/s) and ``effort`` (N) per stage in the
    order of :data:`~pfh_ros.model.names.STAGES`; ``voltage`` is the applied voltage (V),
    ``current`` the drive current over the last step, C*dV/dt + T_em*dx_p/dt (A);
    ``reference`` the servo's reference position (m) and velocity (m/s), None off servo."""

    stamp_ns: int
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    effort: tuple[float, float, float]
    voltage: float
    current: float
    reference: tuple[float, float] | None = None


class Noise:
    """Gaussian noise of standard deviation ``sigma`` per stage (m, 0 = none) on the positions
    the sensors read, from one generator seeded with ``seed`` (the same seed and the same
    reads give the same noise)."""

    def __init__(self, sigma: tuple[float, float, float], seed: int):
        self.sigma = sigma
        self.seed = seed
        self.on = any(sigma)
        self._rng = random.Random(seed)

    def positions(self, position: tuple[float, float, float]) -> tuple[float, float, float]:
        """Every stage's position as read (m)."""
        if not self.on:
            return position
        gauss = self._rng.gauss
        return tuple(
            x + gauss(0.0, s) if s > 0 else x for x, s in zip(position, self.sigma, strict=True)
        )

    def position(self, position: float, index: int) -> float:
        """Stage ``index``'s position as read (m)."""
        sigma = self.sigma[index]
        return position + self._rng.gauss(0.0, sigma) if sigma > 0 else position
