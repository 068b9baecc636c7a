"""Figures: the paper's Fig. 2 (voltage and the three stages against time), Fig. 3 (each
stage's stroke against the drive amplitude), the hysteresis loop and the Bode diagram."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pfh_ros.analysis.summary import DISPLAY_UNITS
from pfh_ros.model.names import STAGES

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _pyplot() -> Any:
    """The pyplot of matplotlib on the headless Agg backend, imported only when a figure is
    asked for."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG at ``path``, release it, and return the path.

    The PNG is rendered in memory and written here, so that a write that fails (a full disk,
    ``/dev/full``, a missing folder) raises OSError naming the path; matplotlib's own writer
    does not always report it."""
    path = Path(path)
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, dpi=110, format="png")
    finally:
        _pyplot().close(fig)
    try:
        with open(path, "wb") as stream:
            stream.write(buffer.getvalue())
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    return path


def _finish_stack(fig: Any, axes: Any, path: str | Path, xlabel: str, title: str) -> Path:
    """A stack of panels sharing the x axis: each gridded, ``xlabel`` under the last and
    ``title`` over the first, then written by :func:`_save`."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    if title:
        axes[0].set_title(title)
    return _save(fig, path)


def plot_fig2(
    time: np.ndarray, voltage: np.ndarray, positions: np.ndarray, path: str | Path, title: str = ""
) -> Path:
    """Write a PNG of four stacked panels: voltage (V), PSA (um), APA (um), PHA (mm) against
    time (s)."""
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7.5, 8.5), constrained_layout=True)
    axes[0].plot(time, voltage, color="black", lw=1.2)
    axes[0].set_ylabel("voltage (V)")
    for ax, name, column in zip(axes[1:], STAGES, np.asarray(positions).T, strict=True):
        label, unit, scale = DISPLAY_UNITS[name]
        ax.plot(time, column / scale, lw=1.2)
        ax.set_ylabel(f"{label} ({unit.replace('um', 'µm')})")
    return _finish_stack(fig, axes, path, "time (s)", title)


def plot_loop(
    voltage: np.ndarray,
    positions: np.ndarray,
    widths: np.ndarray,
    path: str | Path,
    title: str = "",
) -> Path:
    """Write a PNG of three panels: PSA (um), APA (um), PHA (mm) against the stack voltage (V),
    each titled with its loop width (fraction of the peak-to-peak stroke)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12.0, 4.2), constrained_layout=True)
    for ax, name, column, width in zip(axes, STAGES, np.asarray(positions).T, widths, strict=True):
        label, unit, scale = DISPLAY_UNITS[name]
        ax.plot(voltage, column / scale, lw=1.2)
        ax.set_xlabel("stack voltage (V)")
        ax.set_ylabel(f"{label} ({unit.replace('um', 'µm')})")
        ax.set_title(f"{label}: loop width {width:.1%} of the stroke")
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_bode(
    frequency_hz: np.ndarray, responses: dict[str, np.ndarray], path: str | Path, title: str = ""
) -> Path:
    """Write a PNG of the Bode diagram of each stage: magnitude (m/V, log) and phase (degrees)
    against frequency, one line per model in ``responses`` (label -> complex ``(len(f), 3)``)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, sharex=True, figsize=(12.0, 6.0), constrained_layout=True)
    for j, name in enumerate(STAGES):
        label = DISPLAY_UNITS[name][0]
        for model, h in responses.items():
            axes[0, j].loglog(frequency_hz, np.abs(h[:, j]), lw=1.2, label=model)
            axes[1, j].semilogx(
                frequency_hz, np.degrees(np.unwrap(np.angle(h[:, j]))), lw=1.2, label=model
            )
        axes[0, j].set_title(label)
        axes[0, j].set_ylabel("|displacement / voltage| (m/V)")
        axes[1, j].set_ylabel("phase (degrees)")
        axes[1, j].set_xlabel("frequency (Hz)")
        for ax in axes[:, j]:
            ax.grid(True, which="both", alpha=0.3)
    axes[1, 0].legend(fontsize=8, loc="lower left")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_fig3(sweep: dict, path: str | Path, title: str = "") -> Path:
    """Write a PNG of three panels, as the paper's Fig. 3: each stage's peak-to-peak
    displacement against the drive's peak-to-peak voltage, with the fitted line, its slope
    (sensitivity) and R² (``sweep`` as :func:`pfh_ros.analysis.recording.amplitude_sweep`
    returns it)."""
    plt = _pyplot()
    pp_v = np.array([p["pp_v"] for p in sweep["points"]])
    line = np.linspace(0.0, pp_v.max() * 1.05, 50)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(6.5, 8.5), constrained_layout=True)
    for ax, name in zip(axes, STAGES, strict=True):
        label, unit, scale = DISPLAY_UNITS[name]
        fit = sweep["fit"][name]
        ax.plot(pp_v, [p[f"{name}_pp_m"] / scale for p in sweep["points"]], "o", ms=4)
        ax.plot(
            line,
            (fit["sensitivity_m_per_v"] * line + fit["intercept_m"]) / scale,
            lw=1,
            label=f"{fit['sensitivity_m_per_v'] * 1e6:.4f} µm/V, R² = {fit['r_squared']:.5f}",
        )
        ax.set_ylabel(f"{label} ({unit.replace('um', 'µm')} pp)")
        ax.legend(loc="upper left")
    return _finish_stack(fig, axes, path, "drive voltage (V pp)", title)


def plot_tracking(
    time: np.ndarray,
    reference: np.ndarray,
    position: np.ndarray,
    path: str | Path,
    title: str = "",
) -> Path:
    """Write a PNG of two panels against time (s): reference and actual position (mm), and the
    error, reference minus actual (um)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6.0), constrained_layout=True)
    axes[0].plot(time, np.asarray(reference) * 1e3, color="black", lw=1.0, label="reference")
    axes[0].plot(time, np.asarray(position) * 1e3, lw=1.0, label="actual")
    axes[0].set_ylabel("position (mm)")
    axes[0].legend(loc="upper right")
    axes[1].plot(time, (np.asarray(reference) - np.asarray(position)) * 1e6, lw=1.0)
    axes[1].set_ylabel("error (µm)")
    return _finish_stack(fig, axes, path, "time (s)", title)


def plot_fit(
    time: np.ndarray,
    stages: tuple[str, ...],
    measured: np.ndarray,
    predicted: np.ndarray,
    path: str | Path,
    title: str = "",
) -> Path:
    """Write a PNG of, per measured stage, the measured and the predicted displacement and
    below it their difference (model - measured), against time (s)."""
    plt = _pyplot()
    fig, axes = plt.subplots(
        2 * len(stages), 1, sharex=True, figsize=(7.5, 3.0 * len(stages)), constrained_layout=True
    )
    for k, name in enumerate(stages):
        label, unit, scale = DISPLAY_UNITS[name]
        unit = unit.replace("um", "µm")
        top, bottom = axes[2 * k], axes[2 * k + 1]
        top.plot(time, measured[:, k] / scale, color="black", lw=1.0, label="measured")
        top.plot(time, predicted[:, k] / scale, color="tab:red", lw=0.8, label="model")
        top.set_ylabel(f"{label} ({unit})")
        top.legend(loc="upper right", fontsize=8)
        bottom.plot(time, (predicted[:, k] - measured[:, k]) / scale, color="tab:blue", lw=0.8)
        bottom.set_ylabel(f"residual ({unit})")
    return _finish_stack(fig, axes, path, "time (s)", title)


def plot_servo_loop(
    params: Any,
    stage: str,
    result: Any,
    dt: float,
    delay_samples: int,
    bode: str | Path | None = None,
    step: str | Path | None = None,
) -> None:
    """The designed servo loop (:mod:`pfh_ros.tune`), by python-control: ``bode``, the Bode
    diagram of the plant P and the loop L = C*P with the margins marked; ``step``, the
    closed loop's response to a unit step of the reference, feedback only (the feed-forward
    adds to it)."""
    import control

    from pfh_ros.tune import frequency_grid, loop, plant

    plt = _pyplot()
    loop_tf = loop(params, stage, result.gains, dt, delay_samples)
    if bode is not None:
        omega = frequency_grid(dt, 1500)
        sampled = control.c2d(plant(params, stage), dt, "zoh")
        fig, (mag, phase) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6.5))
        for system, label in ((sampled, "plant P"), (loop_tf, "loop L = C·P")):
            h = control.frd(system, omega).frdata[0, 0]
            hz = omega / (2 * np.pi)
            mag.semilogx(hz, 20 * np.log10(np.abs(h)), label=label)
            phase.semilogx(hz, np.degrees(np.unwrap(np.angle(h))), label=label)
        m = result.margins
        mag.axhline(0.0, color="grey", lw=0.8)
        phase.axhline(-180.0, color="grey", lw=0.8)
        mag.axvline(m.gain_crossover, color="grey", ls=":", lw=0.8)
        phase.axvline(m.gain_crossover, color="grey", ls=":", lw=0.8)
        mag.set_ylabel("magnitude (dB)")
        phase.set_ylabel("phase (deg)")
        phase.set_xlabel("frequency (Hz)")
        mag.set_title(
            f"phase margin {m.phase_margin:.1f}° at {m.gain_crossover:.1f} Hz, "
            f"gain margin {m.gain_margin:.1f} dB"
        )
        mag.legend()
        mag.grid(True, which="both", alpha=0.3)
        phase.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        _save(fig, bode)
    if step is not None:
        closed = control.feedback(loop_tf, 1)
        response = control.step_response(closed, np.arange(0.0, 0.1 + dt / 2, dt))
        fig, ax = plt.subplots(figsize=(7.5, 4.0))
        ax.step(response.time * 1e3, np.squeeze(response.outputs), where="post")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_xlabel("time (ms)")
        ax.set_ylabel("position / step")
        ax.set_title("closed loop, feedback only: a unit step of the reference")
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        _save(fig, step)
