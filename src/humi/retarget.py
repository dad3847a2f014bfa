"""Retargeting: human keypoint motion (BVH, a keypoint-target file or a recorded session) to
G1 motion files.

Targets are resampled to the output rate, solved by the whole-body IK (unscaled, only the
pelvis height scaled by robot over demonstrator standing height) and written as a low-level
motion file with the keypoint targets, beside a JSON feasibility report. A session (a folder
with ``session.json``, calibrated by ``humi calibrate``) gives one motion per complete,
not-discarded episode (:func:`session_episodes`): the offline-IK step for recordings that have
no videos to process.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from humi import __version__
from humi.capture.mocap import BVHSource, MocapConfig
from humi.datasets.motion import Motion, motion_from_qpos
from humi.errors import ConfigError, InputError, warn
from humi.ik.config import IKConfig
from humi.keypoints import KeypointTargets, pelvis_height_scale
from humi.parsers import positive_float, rate_hz
from humi.robot import G1Robot, default_robot
from humi.spans import span_problem

if TYPE_CHECKING:
    from humi.ik.solver import IKResult


@dataclass
class RetargetConfig:
    fps: float = field(default=50.0, metadata={"parse": rate_hz})
    """Output rate, Hz (the low-level controller's 50)."""
    mode: Literal["batch", "streaming"] = "batch"
    """batch: every frame iterated to tolerance (offline quality); streaming: the live
    preview's fixed budget."""
    pelvis_height_scale: float | None = field(default=None, metadata={"parse": positive_float})
    """Pelvis height scale; None: the robot's over the demonstrator's standing pelvis height
    for BVH input, the calibration's for a session, 1 for keypoint files in the
    demonstrator's convention (a file in the robot's is solved as it is)."""
    ik: IKConfig = field(default_factory=IKConfig)
    mocap: MocapConfig = field(default_factory=MocapConfig)


@dataclass
class RetargetResult:
    motion: Motion
    ik: IKResult
    report: dict


def load_targets(
    path: str | Path, mocap: MocapConfig | None = None
) -> tuple[KeypointTargets, dict]:
    """Keypoint targets from a ``.bvh`` or keypoint ``.npz`` file, and what was calibrated."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        source = BVHSource(path, mocap or MocapConfig())
        c = source.calibration
        info = {
            "source": "bvh",
            "skeleton_family": source.mapping.family,
            "bvh_metres_per_unit": source.metres_per_unit,
            "source_fps": source.rate,
            "floor_height_m": c.floor_height,
            "ankle_height_m": c.ankle_height,
            "demonstrator_standing_pelvis_height_m": c.standing_pelvis_height,
            "calibration_frame": c.reference_frame,
        }
        return source.targets(), info
    if suffix == ".npz":
        return KeypointTargets.load(path), {"source": "keypoints"}
    raise InputError(f"{path}: unsupported input; give a .bvh file or a keypoint .npz file")


def is_session(path: str | Path) -> bool:
    return (Path(path) / "session.json").is_file()


def session_episodes(path: str | Path) -> list[tuple[str, KeypointTargets, dict]]:
    """``(name, targets, info)`` for each complete, not-discarded episode of a calibrated
    session: its tracker samples from start to stop, in the robot's keypoint convention (the
    session calibration's pelvis scale)."""
    from humi.capture.session import Session
    from humi.capture.source import session_targets

    session = Session.open(path)
    calibration = session.calibration
    if calibration is None:
        raise InputError(f"{session.path}: not calibrated; run `humi calibrate {session.path}` "
                        "first (tracker poses are not keypoint frames without it)")
    first = session.streams[next(iter(session.streams))].time if session.streams else []
    out = []
    for e in session.episodes:
        if not e.complete or e.accepted is False:
            continue
        problem = span_problem(e.start, e.stop)
        if problem:  # the rule humi process rejects it by
            warn(f"{session.path}: episode {e.index} skipped: its marks: {problem}")
            continue
        times = np.asarray(first)[(np.asarray(first) >= e.start) & (np.asarray(first) <= e.stop)]
        if len(times) < 2:
            continue
        times = times[np.concatenate([[True], np.diff(times) > 0])]
        info = {"source": "session", "session": str(session.path), "episode": e.index,
                "label": e.label, "demonstrator_standing_pelvis_height_m":
                calibration.standing_pelvis_height}
        out.append((f"episode_{e.index:04d}", session_targets(session, times)
                    .in_robot_convention(calibration.pelvis_height_scale), info))
    if not out:
        raise InputError(f"{session.path}: no complete, accepted episode to retarget")
    return out


def retarget(
    path: str | Path,
    config: RetargetConfig | None = None,
    robot: G1Robot | None = None,
    progress: bool = False,
) -> RetargetResult:
    """Retarget one clip; see the module docstring."""
    config = config or RetargetConfig()
    targets, info = load_targets(path, config.mocap)
    return retarget_targets(targets, info, str(path), config, robot, progress)


def retarget_targets(
    targets: KeypointTargets,
    info: dict,
    name: str,
    config: RetargetConfig | None = None,
    robot: G1Robot | None = None,
    progress: bool = False,
) -> RetargetResult:
    """Retarget keypoint targets (``info``: what their source calibrated)."""
    config = config or RetargetConfig()
    robot = robot or default_robot()
    if config.mode not in ("batch", "streaming"):
        raise ConfigError(f"mode must be 'batch' or 'streaming', not {config.mode!r}")
    if not config.fps > 0:
        raise ConfigError(f"fps must be positive, got {config.fps}")
    path = name
    if targets.num_frames < 2:
        raise InputError(f"{path}: needs at least two frames to retarget")
    targets = _in_robot_convention(targets, info, config.pelvis_height_scale, robot, path)
    targets = targets.resampled(config.fps)
    from humi.ik.solver import WholeBodyIK

    solver = WholeBodyIK(robot, config.ik)
    result = (
        solver.solve_batch(targets, progress=progress)
        if config.mode == "batch"
        else solver.solve_streaming(targets)
    )
    motion = motion_from_ik(robot, result, config.fps)
    summary = result.report.summary()
    report = {
        "input": str(path),
        "humi_version": __version__,
        "mode": config.mode,
        "frames": summary["frames"],
        "fps": config.fps,
        "duration_s": float(result.time[-1] - result.time[0]),
        "ik_frames_per_second": result.frames_per_second,
        "ik_iterations_mean": float(np.mean(result.iterations)),
        "keypoints_convention": targets.convention(),
        "robot_standing_pelvis_height_m": robot.standing_pelvis_height,
        "feasible_fraction": summary["feasible_fraction"],
        "unreachable_frames": summary["unreachable_frames"],
        "residuals": summary["residuals"],
        "min_collision_distance": summary["min_collision_distance"],
        "collision_margin": config.ik.collision.margin,
        "joint_limit_violations": summary["joint_limit_violations"],
        "frames_at_joint_limits": summary["frames_at_joint_limits"],
        "worst_frames": summary["worst_frames"],
        "unreachable_thresholds": {
            "position_m": config.ik.feasibility.max_position_error,
            "orientation_deg": config.ik.feasibility.max_orientation_error_deg,
        },
        "calibration": info,
    }
    return RetargetResult(motion, result, report)


def _in_robot_convention(targets: KeypointTargets, info: dict, scale: float | None,
                         robot: G1Robot, name: str) -> KeypointTargets:
    """``targets`` in the robot's convention: as they are when they are already (a session's
    episodes, a converted target file), else scaled by ``scale`` or the source's standing
    height (BVH), 1 without one."""
    if targets.pelvis_height_scale is not None:
        if scale is not None and abs(scale - targets.pelvis_height_scale) > 1e-9:
            raise ConfigError(f"{name}: --pelvis-height-scale {scale:g}, but these keypoints are "
                              "in the robot's convention already (scale "
                              f"{targets.pelvis_height_scale:.4f}, from their calibration); "
                              "recalibrate to change it")
        return targets
    if scale is None:
        standing = info.get("demonstrator_standing_pelvis_height_m")
        scale = (pelvis_height_scale(standing, robot.standing_pelvis_height) if standing
                 else 1.0)
    return targets.in_robot_convention(scale)


def motion_from_ik(robot: G1Robot, result: IKResult, fps: float) -> Motion:
    """The low-level motion file of a solved trajectory, with its keypoint targets and the
    per-frame unreachable flag."""
    motion = motion_from_qpos(robot, result.qpos, fps)
    motion.keypoint_names = robot.keypoint_names
    motion.keypoint_pos_w = result.targets.pos
    motion.keypoint_quat_w = result.targets.quat
    motion.keypoint_valid = result.targets.valid
    motion.unreachable = result.report.unreachable
    return motion


def write_report(report: dict, path: str | Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n")


def format_summary(report: dict) -> str:
    """The feasibility summary as a short table for the terminal."""
    lines = [
        f"{report['input']}: {report['frames']} frames at {report['fps']:g} Hz "
        f"({report['duration_s']:.1f} s), {report['mode']} IK at "
        f"{report['ik_frames_per_second']:.0f} frames/s",
        f"pelvis height scale {KeypointTargets.scale_of(report['keypoints_convention']):.3f}; "
        f"feasible "
        f"{100 * report['feasible_fraction']:.1f}% of frames "
        f"(unreachable: residual > {100 * report['unreachable_thresholds']['position_m']:g} cm "
        f"or {report['unreachable_thresholds']['orientation_deg']:g} deg)",
        f"{'keypoint':<14}{'pos mean':>10}{'pos max':>10}{'rot mean':>10}{'rot max':>10}"
        f"{'unreach.':>10}",
    ]
    for name, r in report["residuals"].items():
        if r["position_mean_m"] is None:
            lines.append(f"{name:<14}{'(no valid target)':>40}")
            continue
        lines.append(
            f"{name:<14}{100 * r['position_mean_m']:>8.1f}cm{100 * r['position_max_m']:>8.1f}cm"
            f"{r['orientation_mean_deg']:>8.1f}°{r['orientation_max_deg']:>9.1f}°"
            f"{100 * r['unreachable_fraction']:>9.1f}%"
        )
    lines.append(
        f"min self-collision distance {100 * report['min_collision_distance']:.1f} cm "
        f"(margin {100 * report['collision_margin']:g} cm); joint limit violations "
        f"{report['joint_limit_violations']}"
    )
    return "\n".join(lines)
