"""Figures in the paper's manner and the Markdown report of ``qp-gaze compare``."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from qp_gaze.loop import RunLog
from qp_gaze.model import HeadModel

# Omrčen & Ude, Table I: object position in the narrow image vs distance (centre (320, 240)).
PAPER_TABLE_I = {
    "distance_cm": [30, 50, 100, 200, 400],
    "u_px": [246, 245, 242, 247, 259],
    "v_px": [317, 316, 327, 311, 318],
}


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path


def pixel_figure(runs: dict[str, tuple[RunLog, HeadModel]], path: Path, title: str,
                 cameras: tuple[str, ...] = ("left_wide", "left_narrow")) -> Path:
    """Target position in the images over time (paper Figs 6, 7, 9): u and v per camera."""
    fig, axes = plt.subplots(len(cameras), 2, figsize=(11, 3.0 * len(cameras)), sharex=True,
                             squeeze=False)
    for label, (log, model) in runs.items():
        t = np.asarray(log.t)
        uv = np.asarray(log.uv)
        for row, cam in enumerate(cameras):
            c = log.cameras.index(cam)
            for col, (name, centre) in enumerate(zip(("u", "v"), model.cameras[cam].centre,
                                                     strict=True)):
                ax = axes[row][col]
                ax.plot(t, uv[:, c, col], label=label, lw=1.2)
                ax.axhline(centre, color="k", lw=0.6, ls=":")
                ax.set_ylabel(f"{name} in {cam} [px]")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def joints_figure(runs: dict[str, tuple[RunLog, HeadModel]], path: Path, title: str,
                  joints: tuple[str, ...]) -> Path:
    """Joint angles against their limits over time (paper Figs 5, 10, 11)."""
    fig, axes = plt.subplots(len(joints), 1, figsize=(9, 2.2 * len(joints)), sharex=True,
                             squeeze=False)
    for label, (log, model) in runs.items():
        t = np.asarray(log.t)
        q = np.asarray(log.q)
        for ax, j in zip(axes[:, 0], joints, strict=True):
            i = model.index(j)
            ax.plot(t, q[:, i], label=label, lw=1.2)
    model = next(iter(runs.values()))[1]
    for ax, j in zip(axes[:, 0], joints, strict=True):
        i = model.index(j)
        for lim in (model.lower[i], model.upper[i]):
            ax.axhline(lim, color="r", lw=0.8, ls="--")
        ax.set_ylabel(f"{j} [rad]")
    axes[-1][0].set_xlabel("t [s]")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def histogram_figure(values: dict[str, np.ndarray], path: Path, title: str, xlabel: str) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for label, v in values.items():
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=25, alpha=0.6, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def sweep_figure(x: list[float], curves: dict[str, list[float]], lines: dict[str, float],
                 path: Path, title: str, xlabel: str, ylabel: str) -> Path:
    """Curves y(x) (markers) and horizontal reference lines (dashed): e.g. the narrow error
    against the IMU's latency, with the visual loop alone as the line."""
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for label, y in curves.items():
        ax.plot(x, y, "o-", label=label)
    for label, y in lines.items():
        ax.axhline(y, linestyle="--", color="grey", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def md_table(header: list[str], rows: list[list]) -> str:
    def fmt(x) -> str:
        if isinstance(x, float):
            return "—" if not np.isfinite(x) else f"{x:.3g}" if abs(x) < 1e4 else f"{x:.0f}"
        return str(x)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


# Human saccades (issue 15; Carpenter 1988, Bahill et al. 1975): peak speed 400–700°/s for
# 20–40°, duration 20–200 ms, main-sequence duration ≈ 21 ms + 2.2 ms/°.
HUMAN_PEAK_DEG_S = (400.0, 700.0)
HUMAN_PEAK_AMPLITUDE_DEG = (20.0, 40.0)


def main_sequence_figure(runs: dict[str, list[dict]], path: Path) -> Path:
    """Peak eye speed and duration against amplitude, beside the human main sequence."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8))
    for label, sacs in runs.items():
        amp = [s["amplitude_deg"] for s in sacs]
        a1.plot(amp, [s["peak_eye_speed_deg_s"] for s in sacs], "o", label=label)
        a2.plot(amp, [1e3 * s["duration_s"] for s in sacs], "o", label=label)
    a1.fill_between(HUMAN_PEAK_AMPLITUDE_DEG, *HUMAN_PEAK_DEG_S, color="0.85",
                    label="human, 20–40°")
    x = np.linspace(0, 45, 10)
    a2.plot(x, 21 + 2.2 * x, "k:", label="human: 21 ms + 2.2 ms/°")
    a1.set_xlabel("amplitude [deg]")
    a1.set_ylabel("peak eye speed [deg/s]")
    a2.set_xlabel("amplitude [deg]")
    a2.set_ylabel("duration [ms]")
    for ax in (a1, a2):
        ax.legend(fontsize=8)
    fig.suptitle("Main sequence")
    return _save(fig, path)


def eye_neck_figure(log: RunLog, model: HeadModel, windows: dict[str, tuple[float, float]],
                    path: Path) -> Path:
    """Neck yaw, the eye pans' mean and their sum (the gaze, roughly) over each time window."""
    fig, axes = plt.subplots(1, len(windows), figsize=(5.5 * len(windows), 3.5), squeeze=False)
    t = np.asarray(log.t)
    q = np.degrees(np.asarray(log.q))
    yaw = q[:, model.index("neck_yaw")]
    eyes = q[:, [model.index(j) for j in model.eye_joints if j.endswith("eye_pan")]].mean(axis=1)
    for ax, (label, (t0, t1)) in zip(axes[0], windows.items(), strict=True):
        m = (t >= t0) & (t < t1)
        ax.plot(t[m] - t0, yaw[m], label="neck yaw")
        ax.plot(t[m] - t0, eyes[m], label="eye pans (mean)")
        ax.plot(t[m] - t0, yaw[m] + eyes[m], "k--", lw=0.8, label="sum")
        ax.set_title(label)
        ax.set_xlabel("t after the jump [s]")
        ax.set_ylabel("angle [deg]")
        ax.legend(fontsize=8)
    return _save(fig, path)
