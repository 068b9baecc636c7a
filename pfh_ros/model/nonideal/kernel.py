"""The per-step update of the non-ideal actuator, compiled with numba.

One call advances any number of steps; the batch simulator and the real-time stepper both use
it. Each step is split into ``n_sub`` equal substeps; in each:

1. drive electronics: the stack voltage from the command (linear between the step's ends, or
   held), through the output resistance with the current limit, solved in closed form;
2. hysteresis: updated exactly from the change of the stack voltage (rate independent);
3. the linear part (mechanics, creep lags, fluid, leakage), exactly discretised for an input
   linear over the substep, with the seal friction chosen per substep: stuck (the output
   clamped, exact) or sliding against a constant Coulomb force (exact). A slide whose velocity
   would reverse is cut where it stops, to 1/2**J of a substep, by binary fractions whose
   matrices are precomputed; the rest of the substep is stuck. Friction thus never pushes the
   output along its motion: it never adds energy.

Layout of the arrays (see :class:`pfh_ros.model.nonideal.model.NonidealDiscrete`):
``phi[level, mode]`` (n x n), ``gam[level, mode]`` (n x 3: effective voltage, load force,
friction force, held), ``ramp[level, mode]`` (n: effective voltage, linear), mode 0 sliding,
1 stuck, level l the substep times 2**-l. ``el = [V_s, i_amp, u_eff]``, ``fr[0]`` the
friction state: 0 stuck, +1 or -1 sliding in that direction.

The friction's substep functions are inlined into :func:`advance` by numba (``inline=
"always"``): called as functions, 60 s at 1 kHz of the realistic preset (two substeps a step)
took 0.057 s of CPU against 0.036 s inlined (medians of 12 runs, the same results bit for
bit); the first compilation takes 0.8 s longer.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfh_ros.model.nonideal.hysteresis import bouc_wen_update, play

#: Hysteresis kinds in the kernel.
NO_HYSTERESIS, BOUC_WEN, PRANDTL_ISHLINSKII = 0, 1, 2


@njit(cache=True)
def drive_stage(
    v0: float, c0: float, c1: float, dt: float, cap: float, res: float, limit: float
) -> tuple[float, float]:
    """Stack voltage and amplifier current after ``dt`` for a command linear from c0 to c1.

    The amplifier is a voltage source behind ``res`` (0: none) with current limit ``limit``
    (0: none) charging the capacitance ``cap``. Closed form, phase by phase (at most three:
    saturated, linear, saturated). Without resistance or limit the stack follows the command;
    the current is then the mean over the step.
    """
    slope = (c1 - c0) / dt
    if res == 0.0 and limit == 0.0:
        return c1, cap * (c1 - v0) / dt
    tau = res * cap
    if limit == 0.0:
        e = math.exp(-dt / tau)
        v1 = c1 - slope * tau + (v0 - c0 + slope * tau) * e
        return v1, (c1 - v1) / res
    t, v = 0.0, v0
    tol = 1e-12 * (1.0 + abs(c0) + abs(c1))
    for _ in range(4):
        rest = dt - t
        if rest <= 0.0:
            break
        c = c0 + slope * t
        gap = c - v
        if res > 0.0:
            current = gap / res
            saturated = abs(current) > limit * (1.0 + 1e-12)
        else:
            saturated = abs(gap) > tol or abs(slope * cap) > limit
            current = limit * (1.0 if (gap > 0.0 or (abs(gap) <= tol and slope > 0.0)) else -1.0)
        if saturated:
            sign = 1.0 if current > 0.0 else -1.0
            rate = sign * limit / cap
            # Saturation ends where the gap reaches sign*limit*res, if the command lets it.
            closing = slope - rate
            target = sign * limit * res
            end = (target - gap) / closing if closing != 0.0 else -1.0
            if end <= 0.0 or end >= rest:
                return v + rate * rest, sign * limit
            v += rate * end
            t += end
            continue
        if abs(slope * cap) <= limit:
            if res == 0.0:
                return c0 + slope * dt, cap * slope
            e = math.exp(-rest / tau)
            v1 = c1 - slope * tau + (v - c + slope * tau) * e
            return v1, (c1 - v1) / res
        # The command outruns the limit: linear until the current reaches it, then saturated.
        sign = 1.0 if slope > 0.0 else -1.0
        if res == 0.0:
            return v + sign * limit / cap * rest, sign * limit
        ratio = (current - slope * cap) / (sign * limit - slope * cap)
        start = tau * math.log(ratio) if ratio > 1.0 else 0.0
        if start >= rest:
            e = math.exp(-rest / tau)
            v1 = c1 - slope * tau + (v - c + slope * tau) * e
            return v1, (c1 - v1) / res
        v = c + slope * start - slope * tau + (v - c + slope * tau) * math.exp(-start / tau)
        return v + sign * limit / cap * (rest - start), sign * limit
    return v, (c1 - v) / res if res > 0.0 else cap * slope


@njit(cache=True)
def hysteresis_output(kind: int, hyst: np.ndarray, v: float, hp: np.ndarray) -> float:
    """The effective voltage for the stack voltage ``v`` and the hysteresis state ``hyst``.

    ``hp``: Bouc-Wen [scale, alpha, beta, gamma]; Prandtl-Ishlinskii [w0, w_1..w_n, r_1..r_n].
    """
    if kind == BOUC_WEN:
        return hp[0] * (v - hyst[0])
    if kind == PRANDTL_ISHLINSKII:
        n = hyst.size
        out = hp[0] * v
        for i in range(n):
            out += hp[1 + i] * hyst[i]
        return out
    return v


@njit(cache=True)
def hysteresis_update(kind: int, hyst: np.ndarray, v0: float, v1: float, hp: np.ndarray) -> None:
    """Advance the hysteresis state for a monotone change of the stack voltage from v0 to v1."""
    if kind == BOUC_WEN:
        hyst[0] = bouc_wen_update(hyst[0], v1 - v0, hp[1], hp[2], hp[3])
    elif kind == PRANDTL_ISHLINSKII:
        play(hyst, hp[1 + hyst.size :], v1)


@njit(cache=True, inline="always")
def _propagate(
    x: np.ndarray,
    out: np.ndarray,
    phi: np.ndarray,
    gam: np.ndarray,
    ramp: np.ndarray,
    u0: float,
    u1: float,
    force: float,
    friction: float,
) -> None:
    n = x.size
    du = u1 - u0
    for i in range(n):
        acc = gam[i, 0] * u0 + gam[i, 1] * force + gam[i, 2] * friction + ramp[i] * du
        for j in range(n):
            acc += phi[i, j] * x[j]
        out[i] = acc
    for i in range(n):
        x[i] = out[i]


@njit(cache=True, inline="always")
def _hold_force(x: np.ndarray, holdrow: np.ndarray, u: float, force: float) -> float:
    """The friction force that keeps the sliding body's acceleration at zero."""
    n = x.size
    accel = holdrow[n] * u + holdrow[n + 1] * force
    for j in range(n):
        accel += holdrow[j] * x[j]
    return -holdrow[n + 2] * accel


@njit(cache=True, inline="always")
def _span(
    x: np.ndarray,
    work: np.ndarray,
    phi: np.ndarray,
    gam: np.ndarray,
    ramp: np.ndarray,
    level: int,
    mode: int,
    done: int,
    top: int,
    u0: float,
    u1: float,
    force: float,
    friction: float,
) -> None:
    """Propagate over the piece [done, done + 2**(top-level)] (units 2**-top of the substep)."""
    total = float(1 << top)
    span = 1 << (top - level)
    ua = u0 + (u1 - u0) * done / total
    ub = u0 + (u1 - u0) * (done + span) / total
    _propagate(
        x, work, phi[level, mode], gam[level, mode], ramp[level, mode], ua, ub, force, friction
    )


@njit(cache=True, inline="always")
def _holds(
    x: np.ndarray,
    mode: int,
    vel: int,
    holdrow: np.ndarray,
    u: float,
    force: float,
    fc: float,
    sign: float,
) -> bool:
    """Whether the phase goes on: sliding while the velocity keeps its sign, stuck while the
    force needed to hold the body stays within the Coulomb force."""
    if mode == 0:
        return sign * x[vel] > 0.0
    return abs(_hold_force(x, holdrow, u, force)) <= fc


@njit(cache=True, inline="always")
def _phase(
    x: np.ndarray,
    work: np.ndarray,
    trial: np.ndarray,
    mode: int,
    vel: int,
    phi: np.ndarray,
    gam: np.ndarray,
    ramp: np.ndarray,
    holdrow: np.ndarray,
    done: int,
    top: int,
    u0: float,
    u1: float,
    force: float,
    fc: float,
    sign: float,
) -> int:
    """Advance in ``mode`` (0 sliding, 1 stuck) from ``done`` (units 2**-top of the substep)
    for as long as the phase goes on, by binary pieces; returns where it ended."""
    n = x.size
    total = 1 << top
    rest = total - done
    friction = -sign * fc if mode == 0 else 0.0
    for level in range(top + 1):
        span = 1 << (top - level)
        if rest < span:
            continue
        for i in range(n):
            trial[i] = x[i]
        _span(trial, work, phi, gam, ramp, level, mode, done, top, u0, u1, force, friction)
        u_end = u0 + (u1 - u0) * (done + span) / total
        if _holds(trial, mode, vel, holdrow, u_end, force, fc, sign):
            for i in range(n):
                x[i] = trial[i]
            done += span
            rest -= span
            continue
        for finer in range(level + 1, top + 1):
            piece = 1 << (top - finer)
            for i in range(n):
                trial[i] = x[i]
            _span(trial, work, phi, gam, ramp, finer, mode, done, top, u0, u1, force, friction)
            if _holds(
                trial, mode, vel, holdrow, u0 + (u1 - u0) * (done + piece) / total, force, fc, sign
            ):
                for i in range(n):
                    x[i] = trial[i]
                done += piece
        return done
    return done


#: Stick-slip transitions followed within one substep; past them the body stays stuck to its end.
TRANSITIONS = 6


@njit(cache=True, inline="always")
def mechanics_substep(
    x: np.ndarray,
    work: np.ndarray,
    trial: np.ndarray,
    fr: np.ndarray,
    phi: np.ndarray,
    gam: np.ndarray,
    ramp: np.ndarray,
    u0: float,
    u1: float,
    force: float,
    fc: float,
    vel: int,
    holdrow: np.ndarray,
    levels: int,
) -> None:
    """Advance the linear part over one substep with the seal friction (see the module docstring).

    ``holdrow = [a_v (n values), b_u, b_F, mass]``: the sliding body's acceleration is
    ``a_v @ x + b_u*u + b_F*F + f/mass``. Stuck, the body breaks away where the force needed to
    hold it passes ``fc``; sliding, it stops where its velocity would reverse (an inelastic
    stop: the velocity left at the located instant is taken out). Both instants are located to
    2**-(levels-1) of the substep; the phases alternate until the substep is done.
    """
    if fc == 0.0:
        _propagate(x, work, phi[0, 0], gam[0, 0], ramp[0, 0], u0, u1, force, 0.0)
        return
    top = levels - 1
    total = 1 << top
    done = 0
    for _ in range(TRANSITIONS):
        if fr[0] == 0:
            x[vel] = 0.0
            done = _phase(
                x, work, trial, 1, vel, phi, gam, ramp, holdrow, done, top, u0, u1, force, fc, 0.0
            )
            if done >= total:
                return
            hold = _hold_force(x, holdrow, u0 + (u1 - u0) * done / total, force)
            if abs(hold) <= fc:
                # The breakaway lies within the finest piece: stay stuck to its end.
                _span(x, work, phi, gam, ramp, top, 1, done, top, u0, u1, force, 0.0)
                done += 1
                if done >= total:
                    return
                hold = _hold_force(x, holdrow, u0 + (u1 - u0) * done / total, force)
            fr[0] = -1 if hold > 0.0 else 1
        done = _phase(
            x,
            work,
            trial,
            0,
            vel,
            phi,
            gam,
            ramp,
            holdrow,
            done,
            top,
            u0,
            u1,
            force,
            fc,
            float(fr[0]),
        )
        if done >= total:
            return
        x[vel] = 0.0
        fr[0] = 0
    x[vel] = 0.0
    rest = total - done
    for level in range(top + 1):
        span = 1 << (top - level)
        if rest >= span:
            _span(x, work, phi, gam, ramp, level, 1, done, top, u0, u1, force, 0.0)
            done += span
            rest -= span


@njit(cache=True)
def advance(
    commands: np.ndarray,
    foh: bool,
    n_sub: int,
    dt: float,
    x: np.ndarray,
    el: np.ndarray,
    hyst: np.ndarray,
    fr: np.ndarray,
    phi: np.ndarray,
    gam: np.ndarray,
    ramp: np.ndarray,
    holdrow: np.ndarray,
    fc: float,
    force: float,
    vel: int,
    kind: int,
    hp: np.ndarray,
    cap: float,
    res: float,
    limit: float,
    ideal_zoh: bool,
    cout: np.ndarray,
    dout: np.ndarray,
    record: np.ndarray,
) -> None:
    """Advance ``commands.size - 1`` steps; step k takes the command from commands[k] to
    commands[k+1] (foh) or holds commands[k+1] (zoh). Writes the outputs after each step to
    ``record[k]``: ``cout @ x + dout * u_eff`` then the stack voltage and the drive current."""
    n = x.size
    work = np.empty(n)
    trial = np.empty(n)
    levels = phi.shape[0]
    sub = dt / n_sub
    rows = cout.shape[0]
    for k in range(commands.size - 1):
        c_start = commands[k] if foh else commands[k + 1]
        c_end = commands[k + 1]
        for j in range(n_sub):
            c0 = c_start + (c_end - c_start) * j / n_sub
            c1 = c_start + (c_end - c_start) * (j + 1) / n_sub
            v0 = el[0]
            v1, current = drive_stage(v0, c0, c1, sub, cap, res, limit)
            hysteresis_update(kind, hyst, v0, v1, hp)
            u0 = el[2]
            u1 = hysteresis_output(kind, hyst, v1, hp)
            if ideal_zoh:
                u0 = u1
            mechanics_substep(
                x, work, trial, fr, phi, gam, ramp, u0, u1, force, fc, vel, holdrow, levels
            )
            el[0], el[1], el[2] = v1, current, u1
        for r in range(rows):
            acc = dout[r] * el[2]
            for i in range(n):
                acc += cout[r, i] * x[i]
            record[k, r] = acc
        record[k, rows] = el[0]
        record[k, rows + 1] = el[1] + record[k, rows - 1]
