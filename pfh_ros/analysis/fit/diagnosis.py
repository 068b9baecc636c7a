"""Whether a fit can be trusted, from the recording itself: the sensor's noise, the residual
against it, the residual's correlation, intervals widened for it, and whether the drive had
content where a parameter acts.

- The noise of each stage is estimated from the holds (the voltage constant for
  ``noise_min_hold`` s or more): the second half of each hold, a quadratic in time removed (the
  creep and leakage drift of a hold), pooled, the degrees of freedom the quadratic takes
  counted in correlation times. Without holds, from the high-frequency part: the second
  differences' median absolute deviation, which sees white noise only.
- The residual's *correlation factor* is the ratio of its long-run variance (Bartlett weights
  up to the lag where its autocorrelation dies out) to its variance: 1 for white noise, the
  number of samples over which it stays correlated otherwise. The holds' noise has its own:
  the larger of the factor of the longest hold and of first-order noise with the holds' pooled
  lag-one autocorrelation (on a hold of a few hundred samples, its drift removed, the first
  comes out about half the true factor, the second within a fifth of it); a residual
  correlated well beyond the noise is a structure the model lacks.
- Intervals: the sandwich ``H^-1 S H^-1`` with ``S`` summed over blocks of consecutive samples
  several correlation times long (batch means), which stays honest when the residual is
  correlated, with Student's t on the blocks' degrees of freedom.
- Content: the load mode is determined only when the mode lies below the Nyquist frequency and
  the drive has a fraction of its variance in the band about it; the seal's friction only when
  the drive reverses; the creep only with a hold (the fit refuses ``--creep`` without one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The verdicts, in order of gravity.
VERDICTS = ("ok", "unreliable", "failed")


@dataclass
class Noise:
    """The sensor's noise per measured stage (m), how it was estimated and its correlation
    factor (1 for white, or unknown from the high-frequency estimate)."""

    sigma: np.ndarray
    method: str
    correlation: np.ndarray


def holds(voltage: np.ndarray, tolerance: float, min_steps: int) -> list[tuple[int, int]]:
    """The grid steps ``[start, stop)`` over which the voltage stays within ``tolerance`` of
    its first value, at least ``min_steps`` long."""
    v = np.asarray(voltage, dtype=float)
    out, start = [], 0
    for k in range(1, v.size + 1):
        if k == v.size or abs(v[k] - v[start]) > tolerance:
            if k - start >= min_steps:
                out.append((start, k))
            start = k
    return out


def correlation_factor(r: np.ndarray) -> float:
    """Long-run variance over variance of the series ``r`` (1: white)."""
    r = np.asarray(r, dtype=float) - np.mean(r)
    n = r.size
    if n < 8 or not np.any(r):
        return 1.0
    # The lags _bartlett reads, from a transform long enough that none wraps around (10^6
    # samples: 2^20 points where the whole autocorrelation took 2^21).
    lags = min(4 * _limit(n), n - 1)
    size = 1 << (n + lags).bit_length()
    spectrum = np.fft.rfft(r, size)
    spectrum *= np.conj(spectrum)
    acf = np.fft.irfft(spectrum, size)[: lags + 1]
    return _bartlett(acf / acf[0], n)


def _limit(n: int) -> int:
    """The longest lag :func:`_bartlett` looks for the autocorrelation to fall below 0.05."""
    return max(1, min(n // 4, 2000))


def _bartlett(acf: np.ndarray, n: int) -> float:
    """1 + twice the Bartlett-weighted sum of the autocorrelation ``acf`` (lag 0 first) of a
    series of ``n`` samples, up to four times the lag where it falls below 0.05."""
    limit = _limit(n)
    below = np.nonzero(acf[1 : limit + 1] < 0.05)[0]
    lags = int(below[0]) + 1 if below.size else limit
    width = min(4 * lags, n - 1, acf.size - 1)
    k = np.arange(1, width + 1)
    return float(max(1.0, 1.0 + 2.0 * np.sum((1.0 - k / (width + 1)) * acf[1 : width + 1])))


def first_order_factor(pieces: list[np.ndarray], n: int) -> float:
    """The correlation factor (as :func:`correlation_factor` of a series of ``n`` samples) of
    first-order noise with the lag-one autocorrelation pooled over ``pieces`` (columns)."""
    top = sum(float(np.sum(p[1:] * p[:-1])) for p in pieces)
    bottom = sum(float(np.sum(p * p)) for p in pieces)
    rho = min(max(top / bottom, 0.0), 0.999) if bottom > 0 else 0.0
    return _bartlett(rho ** np.arange(min(n, 4 * 2000 + 1)), n)


def estimate_noise(
    voltage: np.ndarray,
    index: np.ndarray,
    measured: np.ndarray,
    dt: float,
    tolerance: float,
    min_hold: float,
) -> Noise:
    """The sensor's noise of each column of ``measured`` (samples at grid steps ``index``)."""
    stages = measured.shape[1]
    pieces = []
    for start, stop in holds(voltage, tolerance, max(8, int(round(min_hold / dt)))):
        lo, hi = np.searchsorted(index, [(start + stop) // 2, stop])
        if hi - lo >= 8:
            pieces.append((lo, hi))
    if pieces:
        resid = []
        for lo, hi in pieces:
            t = (index[lo:hi] - index[lo]) * dt
            design = np.column_stack([np.ones_like(t), t, t * t])
            coef, *_ = np.linalg.lstsq(design, measured[lo:hi], rcond=None)
            resid.append(measured[lo:hi] - design @ coef)
        longest = max(resid, key=len)
        correlation = np.array(
            [
                max(
                    correlation_factor(longest[:, j]),
                    first_order_factor([r[:, j] for r in resid], measured.shape[0]),
                )
                for j in range(stages)
            ]
        )
        # The quadratic removed takes about three correlation times' worth of the variance.
        dof = np.array(
            [
                sum(max(hi - lo - 3.0 * c, 0.25 * (hi - lo)) for lo, hi in pieces)
                for c in correlation
            ]
        )
        sigma = np.sqrt(sum(np.sum(r**2, axis=0) for r in resid) / dof)
        return Noise(sigma, "holds", correlation)
    second = np.diff(measured, n=2, axis=0)
    mad = np.median(np.abs(second - np.median(second, axis=0)), axis=0)
    return Noise(1.4826 * mad / math.sqrt(6.0), "high-frequency", np.ones(stages))


def block_length(residual: np.ndarray) -> int:
    """Samples per block of :func:`block_covariance`: five times the longest correlation of
    the residual's columns ``(N, S)``, at most a twentieth of the recording."""
    rows = residual.shape[0]
    longest = max(correlation_factor(residual[:, j]) for j in range(residual.shape[1]))
    return int(max(1, min(rows // 20, math.ceil(5.0 * longest))))


def block_covariance(jac: np.ndarray, residual: np.ndarray, block: int) -> tuple[np.ndarray, int]:
    """The sandwich covariance of a least-squares estimate whose residual ``(N, S)`` may be
    correlated in time, ``jac`` its Jacobian ``(N*S, P)`` (rows sample-major, as the residual
    flattened); the blocks' degrees of freedom beside it."""
    rows, stages = residual.shape
    p = jac.shape[1]
    bread, unseen = _inverse(jac.T @ jac)
    score = (jac * residual.reshape(-1, 1)).reshape(rows, stages, p).sum(axis=1)
    count = rows // block
    if count < 2:
        dof = max(residual.size - p, 1)
        return _unseen(bread * float(np.sum(residual**2)) / dof, unseen), dof
    sums = score[: count * block].reshape(count, block, p).sum(axis=1)
    tail = score[count * block :].sum(axis=0)
    meat = sums.T @ sums + np.outer(tail, tail)
    meat *= count / max(count - 1, 1) * residual.size / max(residual.size - p, 1)
    return _unseen(bread @ meat @ bread, unseen), max(count - 1, 1)


def _inverse(hessian: np.ndarray) -> np.ndarray:
    """The inverse of ``J^T J``, its rows and columns scaled to a unit diagonal first (the
    quantities' sensitivities span orders of magnitude, and an unscaled pseudo-inverse drops
    the directions it finds small, as if they were known exactly); a direction the recording
    does not show at all (an eigenvalue below 1e-12 of the largest, scaled) is returned as a
    mask of the quantities in it, whose variance :func:`block_covariance` makes NaN: not
    determined, rather than determined exactly."""
    d = np.sqrt(np.diag(hessian))
    d = np.where(d > 0, d, 1.0)
    w, v = np.linalg.eigh(hessian / np.outer(d, d))
    kept = w > 1e-12 * max(float(w.max()), 0.0)
    inverse = (v[:, kept] / w[kept]) @ v[:, kept].T / np.outer(d, d)
    unseen = np.any(v[:, ~kept] ** 2 > 1e-6, axis=1) | (np.diag(hessian) == 0)
    return inverse, unseen


def _unseen(covariance: np.ndarray, unseen: np.ndarray) -> np.ndarray:
    covariance[unseen, :] = np.nan
    covariance[:, unseen] = np.nan
    return covariance


def band_fraction(voltage: np.ndarray, dt: float, low: float, high: float) -> float:
    """The fraction of the drive's variance between ``low`` and ``high`` Hz."""
    v = np.asarray(voltage, dtype=float)
    power = np.abs(np.fft.rfft(v - v.mean())) ** 2
    power[0] = 0.0
    total = power.sum()
    if total <= 0.0:
        return 0.0
    f = np.fft.rfftfreq(v.size, dt)
    return float(power[(f >= low) & (f <= high)].sum() / total)


def reversals(voltage: np.ndarray, swing: float) -> int:
    """How many times the drive turns back after moving ``swing`` volts or more."""
    v = np.asarray(voltage, dtype=float)
    count, direction, top, bottom = 0, 0, v[0], v[0]
    for x in v[1:]:
        top, bottom = max(top, x), min(bottom, x)
        if direction != -1 and top - x >= swing:
            count, direction, bottom = count + (direction == 1), -1, x
        elif direction != 1 and x - bottom >= swing:
            count, direction, top = count + (direction == -1), 1, x
    return count


def verdict(
    ratio: np.ndarray,
    correlation: np.ndarray,
    noise_correlation: np.ndarray,
    percent_of_stroke: np.ndarray,
    ratio_limit: float,
    correlation_limit: float,
    failed_percent: float,
) -> tuple[str, str]:
    """The verdict (one of :data:`VERDICTS`) and its reason in words."""
    worst = float(np.max(percent_of_stroke))
    if not worst <= failed_percent:
        return "failed", (
            f"the fit failed: the residual is {worst:.3g} % of the stroke (a sensor of the "
            "wrong sign or scale, another topic, or a model that does not apply)"
        )
    high = float(np.max(ratio))
    if not high <= ratio_limit:
        return "unreliable", (
            f"the residual is {high:.3g} times the sensor's noise: a local minimum or a "
            "structure the model lacks; the intervals are not reliable"
        )
    # A residual within the noise shows no structure, however correlated.
    beyond = np.where(ratio > 1.0, correlation / np.maximum(noise_correlation, 1.0), 1.0)
    if float(np.max(beyond)) > correlation_limit:
        return "unreliable", (
            f"the residual is correlated over {float(np.max(correlation)):.3g} samples, beyond "
            "the sensor's noise: a structure the model lacks; the intervals are not reliable"
        )
    return "ok", (
        f"the residual is at the sensor's noise ({high:.3g} times) and as correlated as it: "
        "the model explains the recording"
    )


__all__ = [
    "VERDICTS",
    "Noise",
    "band_fraction",
    "block_covariance",
    "block_length",
    "correlation_factor",
    "estimate_noise",
    "holds",
    "reversals",
    "verdict",
]
