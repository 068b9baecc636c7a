"""Rate-independent hysteresis of the stack, in volts: Bouc-Wen and Prandtl-Ishlinskii.

Both act on the stack voltage ``V`` and give the *effective* voltage ``u`` whose free stroke is
``d33*u``. Both are updated exactly for a monotone change of ``V`` over a step, so the update
is the same at any step size.

Bouc-Wen (n = 1), the hysteretic voltage ``h``::

    dh = alpha*dV - beta*|dV|*h - gamma*dV*|h|,     u = s*(V - h)

Prandtl-Ishlinskii, play operators ``z_i`` of thresholds ``r_i = i*r_max/n``::

    z_i = max(V - r_i, min(V + r_i, z_i)),          u = s*((1 - rho)*V + rho/n * sum z_i)

``s`` scales each so that a symmetric loop of the reference peak-to-peak voltage keeps the free
stroke ``d33*Vpp`` (the paper's 20 um at 150 Vpp).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy import optimize


@njit(cache=True)
def bouc_wen_rise(h: float, rise: float, alpha: float, beta: float, gamma: float) -> float:
    """``h`` after the voltage rises by ``rise >= 0``: the exact solution of
    dh/dV = alpha - beta*h - gamma*|h| (piecewise exponential, split where h crosses 0).
    A fall is the same map on ``-h``: h_after = -bouc_wen_rise(-h, fall, ...)."""
    if h < 0.0:
        k = beta - gamma
        to_zero = -h / alpha if k == 0.0 else math.log1p(-k * h / alpha) / k
        if rise < to_zero:
            return (
                h + alpha * rise if k == 0.0 else alpha / k + (h - alpha / k) * math.exp(-k * rise)
            )
        rise -= to_zero
        h = 0.0
    k = beta + gamma
    return alpha / k + (h - alpha / k) * math.exp(-k * rise)


@njit(cache=True)
def bouc_wen_update(h: float, dv: float, alpha: float, beta: float, gamma: float) -> float:
    """``h`` after a monotone voltage change ``dv`` (either sign)."""
    if dv >= 0.0:
        return bouc_wen_rise(h, dv, alpha, beta, gamma)
    return -bouc_wen_rise(-h, -dv, alpha, beta, gamma)


@njit(cache=True)
def play(z: np.ndarray, thresholds: np.ndarray, voltage: float) -> None:
    """The play operators ``z`` (in place) after the input moves monotonically to ``voltage``:
    ``z_i = max(V - r_i, min(V + r_i, z_i))`` for the thresholds ``r_i``."""
    for i in range(z.size):
        z[i] = max(voltage - thresholds[i], min(voltage + thresholds[i], z[i]))


def plays(voltage: np.ndarray, thresholds: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
    """The play operators' outputs along the record ``voltage``, shape ``(len(voltage), n)``,
    from ``z`` (default: every play at the first sample, i.e. no memory)."""
    v = np.asarray(voltage, dtype=float)
    thresholds = np.asarray(thresholds, dtype=float)
    z = np.full(thresholds.size, v[0]) if z is None else np.array(z, dtype=float)
    out = np.empty((v.size, thresholds.size))
    for k, x in enumerate(v):
        play(z, thresholds, x)
        out[k] = z
    return out


def bouc_wen_loop_amplitude(pp: float, alpha: float, beta: float, gamma: float) -> float:
    """H of the symmetric steady loop between V0 and V0 + pp: h runs from -H to +H."""
    if alpha == 0.0:
        return 0.0
    return optimize.brentq(
        lambda big_h: bouc_wen_rise(-big_h, pp, alpha, beta, gamma) - big_h,
        0.0,
        alpha * pp,
        xtol=1e-14,
    )


def bouc_wen_scale(pp: float, alpha: float, beta: float, gamma: float) -> float:
    """The scale s such that the steady loop of ``pp`` volts has the stroke of ``pp`` volts:
    s = pp/(pp - 2H)."""
    return pp / (pp - 2.0 * bouc_wen_loop_amplitude(pp, alpha, beta, gamma))


class PrandtlIshlinskii:
    """A Prandtl-Ishlinskii operator ``y = w0*V + sum_i w_i*play_{r_i}[V]`` (0 < r_1 < ... < r_n)
    with its analytic inverse (Kuhnen's), the feed-forward compensator of the hysteresis.

    ``__call__`` runs a whole input record from the state ``z`` (default: all plays at the
    first sample, i.e. no memory); :meth:`inverse` is another PI operator.
    """

    def __init__(self, w0: float, thresholds: np.ndarray, weights: np.ndarray):
        self.w0 = float(w0)
        self.thresholds = np.asarray(thresholds, dtype=float)
        self.weights = np.asarray(weights, dtype=float)
        if self.w0 <= 0.0 or np.any(np.diff(self.thresholds) <= 0) or np.any(self.thresholds <= 0):
            raise ValueError("PrandtlIshlinskii: needs w0 > 0 and increasing thresholds > 0")
        if np.any(self.w0 + np.cumsum(self.weights) <= 0):
            raise ValueError(
                "PrandtlIshlinskii: every partial slope w0 + w_1 + ... + w_j must be > 0"
            )

    @classmethod
    def from_params(
        cls, count: int, threshold_max: float, fraction: float, scale: float = 1.0
    ) -> PrandtlIshlinskii:
        """The operator of the parameter file: ``count`` plays evenly up to ``threshold_max``,
        weight ``fraction`` shared among them, the rest linear, all times ``scale``."""
        thresholds = threshold_max * np.arange(1, count + 1) / count
        return cls(scale * (1.0 - fraction), thresholds, np.full(count, scale * fraction / count))

    def loop_stroke(self, pp: float) -> float:
        """Peak-to-peak output of the steady loop of a ``pp`` volt input."""
        return self.w0 * pp + float(
            np.sum(self.weights * np.maximum(pp - 2.0 * self.thresholds, 0.0))
        )

    def __call__(self, voltage: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
        v = np.asarray(voltage, dtype=float)
        return self.w0 * v + plays(v, self.thresholds, z) @ self.weights

    def inverse(self) -> PrandtlIshlinskii:
        """The PI operator P^-1 with P^-1[P[V]] = V for histories starting without memory:
        r'_j = w0*r_j + sum_{i<j} w_i*(r_j - r_i), w'_0 = 1/w0,
        w'_j = -w_j / ((w0 + sum_{i<=j} w_i) * (w0 + sum_{i<j} w_i))."""
        r, w = self.thresholds, self.weights
        cumulative = self.w0 + np.concatenate([[0.0], np.cumsum(w)])
        thresholds = np.array(
            [self.w0 * r[j] + np.sum(w[:j] * (r[j] - r[:j])) for j in range(r.size)]
        )
        weights = -w / (cumulative[1:] * cumulative[:-1])
        return PrandtlIshlinskii(1.0 / self.w0, thresholds, weights)
