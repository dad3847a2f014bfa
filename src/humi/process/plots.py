"""PNG plots of processing results, for people who would rather look than read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from humi.process.sync import SyncResult, tracker_angular_velocity


def plot_sync(
    path: str | Path,
    result: SyncResult,
    video_gyro_time: np.ndarray,
    video_gyro: np.ndarray,
    tracker_time: np.ndarray,
    tracker_quat: np.ndarray,
    tracker_valid: np.ndarray | None = None,
    title: str = "",
) -> None:
    """Both angular speeds on the tracker clock, the correlation curve and window offsets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    starts, ends, omega = tracker_angular_velocity(tracker_time, tracker_quat, tracker_valid)
    rows = 3 if len(result.window_centers) else 2
    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.8 * rows), constrained_layout=True)
    ax = axes[0]
    mid = 0.5 * (starts + ends)
    speed = np.linalg.norm(omega, axis=1)
    # Break the line across dropouts instead of drawing a bridge through them.
    gaps = np.flatnonzero(np.diff(mid) > 0.1) + 1
    mid, speed = np.insert(mid, gaps, np.nan), np.insert(speed, gaps, np.nan)
    ax.plot(mid, speed, lw=0.8, label="tracker")
    ax.plot(result.video_to_tracker(video_gyro_time), np.linalg.norm(video_gyro, axis=1),
            lw=0.8, alpha=0.8, label="camera gyro, synced")
    ax.set_xlabel("tracker time (s)")
    ax.set_ylabel("angular speed (rad/s)")
    ax.legend(loc="upper right")
    ax.set_title(title or f"offset {result.offset_s:+.4f} s, drift {result.drift_ppm:+.1f} ppm, "
                 f"confidence {result.confidence:.2f}")
    ax = axes[1]
    ax.plot(result.lags, result.correlation_curve, lw=0.8)
    ax.axvline(result.coarse_offset_s, color="C3", lw=0.8, ls="--", label="coarse peak")
    ax.set_xlabel("offset: tracker time - video time (s)")
    ax.set_ylabel("correlation of |w|")
    ax.legend(loc="upper right")
    if rows == 3:
        ax = axes[2]
        fit = result.offset_s + result.drift_ppm * 1e-6 * result.window_centers
        ax.plot(result.window_centers, 1000 * (result.window_offsets - result.offset_s), "o",
                label="window offsets")
        ax.plot(result.window_centers, 1000 * (fit - result.offset_s), "-", label="drift fit")
        ax.set_xlabel("video time (s)")
        ax.set_ylabel("offset - offset(0) (ms)")
        ax.legend(loc="upper left")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_gripper_widths(path: str | Path, widths, title: str = "") -> None:
    """Width over time; interpolated samples and invalid stretches marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 3.2), constrained_layout=True)
    measured = widths.valid & ~widths.interpolated
    ax.plot(widths.time, 1000 * widths.width, lw=0.9, label="width")
    ax.plot(widths.time[widths.interpolated], 1000 * widths.width[widths.interpolated], ".",
            ms=3, color="C1", label="interpolated")
    invalid = ~widths.valid
    if invalid.any():
        top = np.nanmax(1000 * widths.width) if measured.any() else 1.0
        ax.fill_between(widths.time, 0, top, where=invalid, color="C3", alpha=0.15,
                        step="mid", label="invalid")
    ax.set_xlabel("video time (s)")
    ax.set_ylabel("gripper width (mm)")
    ax.set_title(title or f"valid {100 * widths.valid_fraction:.1f}% of frames")
    ax.legend(loc="upper right")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
