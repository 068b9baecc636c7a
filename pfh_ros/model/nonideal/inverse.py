"""Inverse hysteresis models: the stack voltage that gives a demanded effective voltage, from
the model's own hysteresis (the servo's feed-forward, :mod:`pfh_ros.servo`)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from pfh_ros.model.nonideal import kernel
from pfh_ros.model.nonideal.hysteresis import PrandtlIshlinskii, bouc_wen_update, play
from pfh_ros.model.nonideal.model import NonidealModel
from pfh_ros.model.params import ActuatorParams


class Compensator(Protocol):
    """An inverse hysteresis model: the stack voltage that gives an effective voltage."""

    def reset(self, voltage: float) -> float:
        """Start without memory at ``voltage``; returns the effective voltage there."""

    def voltage_for(self, effective: float) -> float:
        """The stack voltage that would give ``effective`` from the present memory."""

    def commit(self, voltage: float) -> None:
        """The voltage applied: advance the memory to it."""


class NoHysteresis:
    """The identity: the stack voltage is the effective voltage."""

    def reset(self, voltage: float) -> float:
        return voltage

    def voltage_for(self, effective: float) -> float:
        return effective

    def commit(self, voltage: float) -> None:
        pass


class BoucWenInverse:
    """The inverse-model compensator of Bouc-Wen hysteresis, ``u = s*(V - h)``: it runs the
    model's own hysteretic voltage ``h`` on the voltage it applies and solves
    ``V = u/s + h(V)`` for each demand (Newton on a monotone function, as ``dh/dV < 1``), so
    that the model driven by V gives u exactly (Rakotondrabe's inverse multiplicative
    structure, solved at each sample instead of with a one-sample delay)."""

    def __init__(self, scale: float, alpha: float, beta: float, gamma: float):
        self.scale, self.alpha, self.beta, self.gamma = scale, alpha, beta, gamma
        self.h = 0.0
        self.v = 0.0

    def reset(self, voltage: float) -> float:
        self.h, self.v = 0.0, float(voltage)
        return self.scale * self.v

    def voltage_for(self, effective: float) -> float:
        a, b, c, h0, v0 = self.alpha, self.beta, self.gamma, self.h, self.v
        target = effective / self.scale
        v = target + h0
        for _ in range(30):
            h = bouc_wen_update(h0, v - v0, a, b, c)
            residual = v - h - target
            if abs(residual) <= 1e-12 * (1.0 + abs(target)):
                break
            slope = a - (b if v >= v0 else -b) * h - c * abs(h)
            v -= residual / (1.0 - slope)
        return v

    def commit(self, voltage: float) -> None:
        self.h = bouc_wen_update(self.h, voltage - self.v, self.alpha, self.beta, self.gamma)
        self.v = float(voltage)


class PrandtlIshlinskiiInverse:
    """The inverse of a Prandtl-Ishlinskii operator with positive weights, from the forward
    operator's own plays: for a demand above the present output the voltage rises, and the
    output ``w0*V + sum w_i*max(V - r_i, z_i)`` is piecewise linear and increasing in V, so
    the voltage is read off by linear interpolation between its corners (likewise falling).
    It equals Kuhnen's analytic inverse (:meth:`PrandtlIshlinskii.inverse`) on histories
    starting without memory, and keeps the memory of the voltage actually applied when that
    is limited."""

    def __init__(self, operator: PrandtlIshlinskii):
        self.w0, self.r, self.w = operator.w0, operator.thresholds, operator.weights
        if np.any(self.w < 0.0):
            raise ValueError("PrandtlIshlinskiiInverse: needs positive play weights")
        self.z = np.zeros_like(self.r)
        self.v = 0.0

    def _output(self, voltage: float, z: np.ndarray) -> float:
        return self.w0 * voltage + float(self.w @ z)

    def reset(self, voltage: float) -> float:
        self.v = float(voltage)
        self.z = np.full_like(self.r, self.v)
        return self._output(self.v, self.z)

    def voltage_for(self, effective: float) -> float:
        now = self._output(self.v, self.z)
        if effective == now:
            return self.v
        rising = effective > now
        # the corners of the output along the direction of travel, from the present voltage
        ahead = np.sort(self.z + self.r) if rising else np.sort(self.z - self.r)[::-1]
        corners = np.concatenate([[self.v], ahead])
        if rising:
            outputs = (
                self.w0 * corners
                + np.maximum(corners[:, None] - self.r[None, :], self.z[None, :]) @ self.w
            )
        else:
            outputs = (
                self.w0 * corners
                + np.minimum(corners[:, None] + self.r[None, :], self.z[None, :]) @ self.w
            )
        full = self.w0 + float(np.sum(self.w))
        if rising:
            if effective >= outputs[-1]:
                return float(corners[-1] + (effective - outputs[-1]) / full)
            return float(np.interp(effective, outputs, corners))
        if effective <= outputs[-1]:
            return float(corners[-1] + (effective - outputs[-1]) / full)
        return float(np.interp(effective, outputs[::-1], corners[::-1]))

    def commit(self, voltage: float) -> None:
        self.v = float(voltage)
        play(self.z, self.r, self.v)


def compensator(params: ActuatorParams) -> Compensator:
    """The inverse of the hysteresis model the parameters switch on (identity for none),
    with the model's own scale and operator."""
    if params.hysteresis_model == "none":
        return NoHysteresis()
    model = NonidealModel(params)
    if model.hysteresis_kind == kernel.BOUC_WEN:
        return BoucWenInverse(*model.hysteresis_params.tolist())
    return PrandtlIshlinskiiInverse(model.prandtl_ishlinskii)
