"""An episode's plan, in small steps, or its rejection with the reason: the marks checked, per
gripper the usable recording covering most of it, the grid steps inside the marks and those
recordings, the keypoints in the robot's convention, both widths, and the cache key of its IK.
The dataset clock is the tracker clock, on a global grid ``k / fps``."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from humi.capture.session import Episode, Session
from humi.capture.source import session_targets
from humi.keypoints import KeypointTargets
from humi.process.config import ProcessConfig
from humi.process.gripper_calibration import width_range, widths_m
from humi.process.gripper_layout import GRIPPER_ROLES, GripperLayout
from humi.process.results import SCHEMA, RecordingResult, digest
from humi.robot import KEYPOINT_NAMES
from humi.spans import span_problem


@dataclass(frozen=True)
class EpisodePlan:
    """Everything an accepted episode needs before its IK."""

    episode: Episode
    entry: dict
    """Report fields so far (episode, label, recordings, calibration flags)."""
    chosen: dict[str, RecordingResult]
    steps: np.ndarray
    """Global grid indices k of the episode (times k / fps)."""
    keypoints: KeypointTargets
    widths: np.ndarray
    """(T, 2) left and right widths at the steps."""
    width_calibrated: dict[str, bool]
    stem: Path
    """Cache stem of its IK result."""
    fps: float

    @property
    def times(self) -> np.ndarray:
        return self.steps / self.fps



@dataclass(frozen=True)
class Rejection:
    entry: dict
    reason: str



@dataclass
class EpisodeContext:
    """What every episode plan reads."""

    session: Session
    config: ProcessConfig
    recordings: list[RecordingResult]
    data: dict[str, dict]
    """Cached arrays of each usable recording, by name."""
    calibrations: dict[str, dict]
    layout: GripperLayout
    cache: Path
    trackers: dict[str, list]
    pelvis_height_scale: float
    """Robot over demonstrator standing pelvis height (1 without a calibration)."""

    def targets(self, times: np.ndarray) -> KeypointTargets:
        """The session's keypoints at ``times`` in the robot's convention (the one
        conversion: the IK and the high-level dataset both take these)."""
        return session_targets(self.session, times).in_robot_convention(
            self.pelvis_height_scale)



def calibration_key(session: Session) -> dict:
    """The calibration as the caches key on it (empty when uncalibrated)."""
    return session.calibration.to_dict() if session.calibration is not None else {}



def check_marks(episode: Episode, config: ProcessConfig) -> str | None:
    if not episode.complete:
        return "incomplete (the recorder stopped before the episode's end)"
    if episode.accepted is False:
        return "discarded by the demonstrator"
    problem = span_problem(episode.start, episode.stop, config.max_episode_seconds)
    return f"its marks: {problem}" if problem else None



def episode_grid(episodes: list[Episode], config: ProcessConfig) -> np.ndarray:
    """Global grid indices inside any usable episode's marks."""
    ks = [np.arange(np.ceil(e.start * config.fps), np.floor(e.stop * config.fps) + 1,
                    dtype=np.int64)
          for e in episodes if check_marks(e, config) is None]
    return np.unique(np.concatenate(ks)) if ks else np.zeros(0, dtype=np.int64)



def _choose_recordings(episode: Episode, recordings: list[RecordingResult]
                       ) -> tuple[dict[str, RecordingResult], str | None]:
    """Per gripper, the usable recording covering most of the episode; or why there is none."""
    chosen: dict[str, RecordingResult] = {}
    for role in GRIPPER_ROLES:
        best, overlap = None, 0.0
        for r in recordings:
            if r.role == role and r.error is None and r.span is not None:
                o = min(episode.stop, r.span[1]) - max(episode.start, r.span[0])
                if o > overlap:
                    best, overlap = r, o
        if best is None:
            bad = [f"{r.name}: {r.error}" for r in recordings if r.role == role and r.error]
            return chosen, (f"no usable {role} video covers it"
                            + (f" ({'; '.join(bad)})" if bad else ""))
        chosen[role] = best
    return chosen, None



def _episode_steps(episode: Episode, chosen: dict[str, RecordingResult], ctx: EpisodeContext
                   ) -> np.ndarray:
    fps = ctx.config.fps
    lo = max([episode.start] + [r.span[0] for r in chosen.values()])
    hi = min([episode.stop] + [r.span[1] for r in chosen.values()])
    ks = np.arange(np.ceil(lo * fps), np.floor(hi * fps) + 1, dtype=np.int64)
    for r in chosen.values():
        ks = ks[np.isin(ks, ctx.data[r.name]["grid"])]
    return ks



def _episode_widths(times: np.ndarray, chosen: dict[str, RecordingResult], ctx: EpisodeContext
                    ) -> tuple[np.ndarray, dict[str, list[float] | None]] | str:
    """(T, 2) left and right widths at ``times``, and per gripper role the calibrated width
    range [closed, open] in metres (None: uncalibrated, the widths are raw separations)."""
    widths = np.zeros((len(times), 2))
    calibrated = {}
    for column, role in enumerate(GRIPPER_ROLES):
        r = chosen[role]
        d = ctx.data[r.name]
        inside = (d["frame_times"] >= times[0]) & (d["frame_times"] <= times[-1])
        good = d["valid"]
        if not good[inside].mean() >= 0.5:
            return (f"{r.name}: the finger tags are seen in only "
                    f"{100 * good[inside].mean():.0f}% of its frames")
        cal = ctx.calibrations.get(r.camera or r.name)
        gripper_id = ctx.layout.gripper_id(role)
        metres = widths_m(d["raw_width"][good], cal, gripper_id)
        widths[:, column] = np.interp(times, d["frame_times"][good], metres)
        calibrated[role] = width_range(cal, gripper_id)
    return widths, calibrated



def robot_key() -> dict:
    """What of the robot the episode's IK depends on beyond the targets (its gripper TCP and
    natural posture): part of the episode's cache key, so that a changed robot re-solves."""
    from humi.robot import default_robot

    config = default_robot().config
    return {"gripper_tcp_offset": list(config.gripper_tcp_offset),
            "natural_posture": dict(sorted(config.natural_posture.items()))}



def plan_episode(episode: Episode, ctx: EpisodeContext) -> EpisodePlan | Rejection:
    """One episode's plan from small steps, or its rejection with the reason."""
    config = ctx.config
    entry: dict = {"episode": episode.index, "label": episode.label}
    reason = check_marks(episode, config)
    if reason:
        return Rejection(entry, reason)
    chosen, reason = _choose_recordings(episode, ctx.recordings)
    if reason:
        return Rejection(entry, reason)
    ks = _episode_steps(episode, chosen, ctx)
    covered = (ks[-1] - ks[0]) / config.fps if len(ks) > 1 else 0.0
    if covered < config.min_covered:
        return Rejection(entry, f"the videos cover {covered:.2f} s of it (fewer than "
                                f"{config.min_covered:g} s)")
    times = ks / config.fps
    keypoints = ctx.targets(times)
    lost = [r for k, r in enumerate(KEYPOINT_NAMES) if not keypoints.valid[:, k].all()]
    if lost:
        return Rejection(entry, f"tracker lost during it: {', '.join(lost)}")
    widths = _episode_widths(times, chosen, ctx)
    if isinstance(widths, str):
        return Rejection(entry, widths)
    widths, ranges = widths
    entry["videos"] = {role: r.name for role, r in chosen.items()}
    entry["width_calibrated"] = {role: r is not None for role, r in ranges.items()}
    entry["width_range"] = ranges
    key = digest({"schema": SCHEMA, "episode": asdict(episode), "steps": [int(ks[0]),
                   int(ks[-1]), len(ks)], "videos": [r.key for r in chosen.values()],
                   "calibration": calibration_key(ctx.session),
                   "trackers": ctx.trackers, "settings": config.settings(),
                   "robot": robot_key()})
    return EpisodePlan(episode, entry, chosen, ks, keypoints, widths, entry["width_calibrated"],
                       ctx.cache / f"episode_{episode.index:04d}-{key}", config.fps)
