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
    ref = result.reference_time  # Unix-scale clocks are plotted from the reference second
    mid = 0.5 * (starts + ends) - ref
    speed = np.linalg.norm(omega, axis=1)
    # Break the line across dropouts instead of drawing a bridge through them.
    gaps = np.flatnonzero(np.diff(mid) > 0.1) + 1
    mid, speed = np.insert(mid, gaps, np.nan), np.insert(speed, gaps, np.nan)
    ax.plot(mid, speed, lw=0.8, label="tracker")
    ax.plot(result.video_to_tracker(video_gyro_time) - ref, np.linalg.norm(video_gyro, axis=1),
            lw=0.8, alpha=0.8, label="camera gyro, synced")
    ax.set_xlabel(f"tracker time - {ref:.0f} (s)" if ref else "tracker time (s)")
    ax.set_ylabel("angular speed (rad/s)")
    ax.legend(loc="upper right")
    ax.set_title(title or f"offset {result.offset_s:+.4f} s, drift {result.drift_ppm:+.1f} ppm, "
                 f"confidence {result.confidence:.2f}")
    ax = axes[1]
    ax.plot(result.lags, result.correlation_curve, lw=0.8)
    ax.axvline(result.coarse_offset_s - ref, color="C3", lw=0.8, ls="--", label="chosen peak")
    ax.set_xlabel("offset: tracker time - video time" + (f" - {ref:.0f}" if ref else "")
                  + " (s)")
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


def plot_episode(path: str | Path, times: np.ndarray, keypoint_pos: np.ndarray,
                 widths: np.ndarray, ik_time: np.ndarray, position_error: np.ndarray,
                 unreachable: np.ndarray, position_threshold: float, title: str = "") -> None:
    """One processed episode: keypoint trajectories, gripper widths, IK feasibility.

    ``keypoint_pos`` (T, 5, 3) and ``widths`` (T, 2) on ``times``; ``position_error`` (M, 5)
    and ``unreachable`` (M,) of the IK on ``ik_time``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from humi.robot import KEYPOINT_NAMES

    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True, constrained_layout=True)
    t0 = times[0] if len(times) else 0.0
    for k, name in enumerate(KEYPOINT_NAMES):
        for axis, ax in zip("xz", axes[:2], strict=True):
            ax.plot(times - t0, keypoint_pos[:, k, "xyz".index(axis)], lw=1, label=name)
    axes[0].set_ylabel("x (m)")
    axes[1].set_ylabel("height z (m)")
    axes[0].legend(loc="upper left", ncol=5, fontsize=8)
    axes[2].plot(times - t0, 1000 * widths[:, 0], label="left gripper")
    axes[2].plot(times - t0, 1000 * widths[:, 1], label="right gripper")
    axes[2].set_ylabel("width (mm)")
    axes[2].legend(loc="upper left", fontsize=8)
    ax = axes[3]
    for k, name in enumerate(KEYPOINT_NAMES):
        ax.plot(ik_time - t0, 1000 * position_error[:, k], lw=1, label=name)
    ax.axhline(1000 * position_threshold, color="k", ls="--", lw=0.8, label="reach threshold")
    bad = np.asarray(unreachable, dtype=bool)
    if bad.any():
        ax.fill_between(ik_time - t0, 0, 1, where=bad, color="red", alpha=0.15,
                        transform=ax.get_xaxis_transform(), label="unreachable")
    ax.set_ylabel("IK position residual (mm)")
    ax.set_xlabel("episode time (s)")
    ax.legend(loc="upper left", ncol=4, fontsize=8)
    axes[0].set_title(title)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
