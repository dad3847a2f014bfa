"""``humi process``: a recorded session to the two training datasets.

**Clocks.** The session's clock is the tracker's: Unix seconds, as recorded. Each video
recording (one camera's chapter files, :class:`~humi.capture.session.VideoRecording`) is put
on it by its gyro (:mod:`humi.process.sync`), searched over the tracker recording's whole
span and ranked by the camera's own loose idea of the time (:mod:`humi.process.clock_prior`).

**Recordings.** Per recording, in one worker: GPMF telemetry of its chapters joined on one
clock, sync to its gripper's tracker, then **one decode** per chapter that measures the raw
finger-tag separation in every frame and keeps the frames the dataset needs (the 20 Hz grid
points inside the episode marks, as the policy's pinhole view, into one memory-mapped
``.npy``). Results are cached under ``DATASET/cache`` keyed by the files' sizes and
modification times, the tracker stream, the episode marks and the settings; a failure (no
telemetry, a truncated file, a failed sync, no finger tags) is cached too, with its reason,
and rejects only what needed that recording.

**Gripper calibration.** Per camera, the raw separations of a calibration clip (by default
the camera's first recording, or one named in ``calibration_clips``) give the closed and open
separations (1st and 99th percentiles, as UMI and the public HuMI pipeline do); widths are the
finger opening in metres, ``raw - closed``, clipped to the range. A camera whose clip cannot
calibrate (the gripper never closed and opened) keeps raw separations, flagged in the report
and in the dataset (``width_calibrated`` per episode and gripper).

**Episodes.** The dataset clock is the tracker clock, on a global grid ``k / fps``. Each
complete, accepted episode is planned in small steps (:func:`_plan_episode`): for each
gripper the usable recording covering most of it; the intersection of the marks with those
recordings' spans; keypoint poses (calibrated tracker poses, interpolated); both widths. Then
the batch IK at 50 Hz (one low-level motion file per episode, cached per episode). An episode
that cannot be made is rejected with its reason and the rest goes on.

**Outputs** are written beside the dataset and swapped in when complete; a run that keeps no
episode never replaces a dataset that has some (unless ``force``). ``DATASET/report/index.html``
(:mod:`humi.process.report`) shows it all.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time as _time
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from humi.camera import PinholeView
from humi.capture.session import Episode, Session, VideoRecording
from humi.capture.source import session_targets
from humi.errors import HumiError
from humi.io import load_npz, save_npz_atomic
from humi.keypoints import KeypointTargets, convention_of
from humi.process.config import ProcessConfig
from humi.process.gripper_layout import GRIPPER_ROLES, GripperLayout
from humi.robot import KEYPOINT_NAMES
from humi.spans import span_problem

SCHEMA = "humi.process/5"
"""The version of the recording and episode caches' contents."""
DATASET_SCHEMA = "humi.dataset/3"
"""The version of what a run writes (2: each episode records its grippers' width_range; 3: and
its motion file's name); part of the run's key, so that a dataset an older humi wrote is
rewritten, not reported as up to date."""


@dataclass
class RecordingResult:
    name: str
    role: str
    camera: str | None = None
    chapters: list[str] = field(default_factory=list)
    role_source: str = ""
    offset_s: float | None = None
    """Tracker (Unix) time of video time 0."""
    drift_ppm: float | None = None
    confidence: float | None = None
    prior: dict | None = None
    sync_note: str = ""
    valid_width_fraction: float | None = None
    span: tuple[float, float] | None = None
    """The recording's span on the tracker clock."""
    error: str | None = None
    key: str = ""


@dataclass
class ProcessResult:
    recordings: list[RecordingResult] = field(default_factory=list)
    kept: list[dict] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    skipped_videos: list[dict] = field(default_factory=list)
    gripper_calibrations: list[dict] = field(default_factory=list)
    tracker_calibrated: bool = True
    cached_steps: int = 0
    computed_steps: int = 0
    """Recording steps read from the cache and computed."""
    cached_episodes: int = 0
    computed_episodes: int = 0
    seconds: float = 0.0
    kept_previous: int = 0
    """When no episode was kept: the episodes of the existing dataset left in place."""


def _digest(obj: object) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _stream_digest(session: Session, role: str) -> list:
    s = session.streams.get(role)
    if s is None or not len(s.time):
        return [0]
    return [len(s.time), float(s.time[0]), float(s.time[-1]),
            hashlib.sha1(s.quat.tobytes()).hexdigest()[:12]]


# ------------------------------------------------------------------------------ recordings


@dataclass(frozen=True)
class _RecordingTask:
    recording: VideoRecording
    files: tuple[Path, ...]
    layout: GripperLayout
    tracker: tuple[np.ndarray, np.ndarray, np.ndarray]
    """(time, quat, valid) of the role's tracker."""
    grid: np.ndarray
    """Grid indices k (times k / fps) the dataset may need from this recording."""
    fps: float
    view: PinholeView
    camera_utc_offset: str | None
    cache: Path
    """Cache file stem: ``.npz`` results, ``.npy`` thumbnails, ``-sync.png``."""
    workers: int


def _nearest_frames(frame_times: np.ndarray, times: np.ndarray) -> np.ndarray:
    nearest = np.clip(np.searchsorted(frame_times, times), 0, len(frame_times) - 1)
    earlier = np.clip(nearest - 1, 0, None)
    closer = np.abs(frame_times[earlier] - times) < np.abs(frame_times[nearest] - times)
    return np.where(closer, earlier, nearest)


def _recording_step(task: _RecordingTask) -> RecordingResult:
    """Telemetry, sync, raw widths and thumbnails of one recording (a worker process). A
    recording that fails keeps its reason (``error``) and is cached with it."""
    from humi.process.plots import plot_sync

    r = task.recording
    out = RecordingResult(r.name, r.role, r.camera, list(r.chapters), r.role_source)
    t_time, t_quat, t_valid = task.tracker
    arrays: dict[str, np.ndarray] = {}
    try:
        if not len(t_time):
            raise HumiError(f"no {r.role} tracker stream in the session")
        parts, tel, chapter_starts, sync = _sync_recording(task, out)
        frame_times = sync.video_to_tracker(tel.frame_times)
        out.offset_s, out.drift_ppm = sync.offset_s, sync.drift_ppm
        out.confidence, out.sync_note = sync.confidence, sync.note
        out.span = (float(frame_times[0]), float(frame_times[-1]))
        times = task.grid / task.fps
        inside = (times >= frame_times[0]) & (times <= frame_times[-1])
        nearest = _nearest_frames(frame_times, times[inside])
        frames = np.unique(nearest)
        raw_width, width_valid = _raw_widths(task, parts, frames)
        out.valid_width_fraction = float(width_valid.mean())
        plot_sync(str(task.cache) + "-sync.png", sync, tel.gyro.time, tel.gyro.data, t_time,
                  t_quat, t_valid, title=f"{r.name} -> {r.role} tracker")
        arrays = {"frame_times": frame_times, "raw_width": raw_width, "valid": width_valid,
                  "grid": task.grid[inside], "grid_rows": np.searchsorted(frames, nearest),
                  "chapter_starts": chapter_starts}
    except HumiError as exc:
        out.error = str(exc)
    save_npz_atomic(task.cache.with_suffix(".npz"), info=np.array(json.dumps(asdict(out))),
                    **arrays)
    return out


def _sync_recording(task: _RecordingTask, out: RecordingResult):
    """The chapters' telemetry joined, the clock prior from the metadata (recorded in
    ``out``; a video wholly outside the session is refused), and the gyro-to-tracker sync."""
    from humi.process.clock_prior import video_prior
    from humi.process.sync import synchronize
    from humi.process.telemetry import join_chapters, read_telemetry

    t_time, t_quat, t_valid = task.tracker
    parts = [read_telemetry(f) for f in task.files]
    tel, chapter_starts = join_chapters(parts)
    prior = video_prior(task.files[0], tel.gps_start_utc, task.camera_utc_offset)
    out.prior = None if prior is None else prior.summary()
    span = (float(np.nanmin(t_time)), float(np.nanmax(t_time)))
    outside = None if prior is None else prior.outside(float(tel.duration or 0.0), span)
    if outside:
        raise HumiError(outside)
    sync = synchronize(tel.gyro.time, tel.gyro.data, t_time, t_quat, t_valid, prior=prior)
    return parts, tel, chapter_starts, sync


def _raw_widths(task: _RecordingTask, parts: list, frames: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Raw finger separations and their validity for every frame of the recording, chapter
    by chapter, with the thumbnails of ``frames`` (recording-wide indices) written to the
    cache; raises for a chapter that decodes short or tags never seen."""
    from humi.process.gripper_width import (
        GripperWidthConfig,
        Thumbnails,
        allocate_thumbnails,
        measure_gripper_widths,
    )

    allocate_thumbnails(task.cache.with_suffix(".npy"), len(frames), task.view.size)
    counts = np.array([len(p.frame_times) for p in parts])
    first_frame = np.concatenate([[0], np.cumsum(counts)[:-1]])
    config = GripperWidthConfig.for_role(task.layout, task.recording.role, workers=task.workers)
    raw, valid = [], []
    for c, path in enumerate(task.files):
        mine = (frames >= first_frame[c]) & (frames < first_frame[c] + counts[c])
        thumbs = Thumbnails(frames[mine] - first_frame[c], task.cache.with_suffix(".npy"),
                            task.view, rows=np.flatnonzero(mine), preallocated=True)
        widths = measure_gripper_widths(path, config=config, thumbnails=thumbs)
        if len(widths.time) != counts[c]:
            raise HumiError(f"{path.name}: {len(widths.time)} frames decoded, the container "
                            f"lists {counts[c]} (truncated or corrupt)")
        raw.append(widths.width)
        valid.append(widths.valid)
    raw_width, width_valid = np.concatenate(raw), np.concatenate(valid)
    if not width_valid.any():
        left, right = config.tag_ids
        raise HumiError(f"gripper {config.gripper_id}'s finger tags (ids {left}, {right}) "
                        "never seen at the depth gate")
    return raw_width, width_valid


def _load_recording(cache: Path) -> RecordingResult | None:
    path = cache.with_suffix(".npz")
    if not path.exists():
        return None
    try:
        info = json.loads(str(load_npz(path, ("info",))["info"]))
        info["span"] = tuple(info["span"]) if info.get("span") else None
        return RecordingResult(**info)
    except (HumiError, json.JSONDecodeError, TypeError):
        return None  # an unreadable or older cache entry is recomputed


# ------------------------------------------------------------------------------ calibration


def _gripper_calibrations(recordings: list[RecordingResult], data: dict[str, dict],
                          layout: GripperLayout, config: ProcessConfig) -> dict[str, dict]:
    """Per camera: the calibration clip and closed/open raw separations, or why none."""
    from humi.process.gripper_width import calibration_from_raw

    cameras: dict[str, list[RecordingResult]] = {}
    for r in recordings:
        if r.error is None:
            cameras.setdefault(r.camera or r.name, []).append(r)
    out = {}
    for camera, mine in sorted(cameras.items()):
        mine.sort(key=lambda r: r.span[0] if r.span else 0.0)
        named = [r for r in mine if r.name in config.calibration_clips]
        clip = named[0] if named else mine[0]
        entry = {"camera": camera, "role": clip.role, "clip": clip.name,
                 "chosen": "named" if named else "the camera's first clip",
                 "calibrated": False}
        if not config.gripper_calibration:
            entry["reason"] = "gripper calibration switched off"
        else:
            try:
                cal = calibration_from_raw(data[clip.name]["raw_width"],
                                           layout.gripper_id(clip.role))
                entry.update(calibrated=True, closed_raw=cal.closed_raw, open_raw=cal.open_raw)
            except HumiError as exc:
                entry["reason"] = f"{clip.name}: {exc}"
        out[camera] = entry
    return out


def _widths_m(raw: np.ndarray, calibration: dict | None, gripper_id: int) -> np.ndarray:
    """Finger opening (m) from raw separations, or the raw separations if uncalibrated."""
    from humi.process.gripper_width import GripperCalibration

    if not calibration or not calibration["calibrated"]:
        return raw
    return GripperCalibration(gripper_id, calibration["closed_raw"],
                              calibration["open_raw"]).apply(raw)


def _width_range(calibration: dict | None, gripper_id: int) -> list[float] | None:
    """The calibrated widths' range [closed, open] in metres, or None if uncalibrated."""
    from humi.process.gripper_width import GripperCalibration

    if not calibration or not calibration["calibrated"]:
        return None
    return list(GripperCalibration(gripper_id, calibration["closed_raw"],
                                   calibration["open_raw"]).width_range)


# ------------------------------------------------------------------------------ episodes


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
class _Context:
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


def _calibration_key(session: Session) -> dict:
    """The calibration as the caches key on it (empty when uncalibrated)."""
    return session.calibration.to_dict() if session.calibration is not None else {}


def _check_marks(episode: Episode, config: ProcessConfig) -> str | None:
    if not episode.complete:
        return "incomplete (the recorder stopped before the episode's end)"
    if episode.accepted is False:
        return "discarded by the demonstrator"
    problem = span_problem(episode.start, episode.stop, config.max_episode_seconds)
    return f"its marks: {problem}" if problem else None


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


def _episode_steps(episode: Episode, chosen: dict[str, RecordingResult], ctx: _Context
                   ) -> np.ndarray:
    fps = ctx.config.fps
    lo = max([episode.start] + [r.span[0] for r in chosen.values()])
    hi = min([episode.stop] + [r.span[1] for r in chosen.values()])
    ks = np.arange(np.ceil(lo * fps), np.floor(hi * fps) + 1, dtype=np.int64)
    for r in chosen.values():
        ks = ks[np.isin(ks, ctx.data[r.name]["grid"])]
    return ks


def _episode_widths(times: np.ndarray, chosen: dict[str, RecordingResult], ctx: _Context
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
        metres = _widths_m(d["raw_width"][good], cal, gripper_id)
        widths[:, column] = np.interp(times, d["frame_times"][good], metres)
        calibrated[role] = _width_range(cal, gripper_id)
    return widths, calibrated


def _robot_key() -> dict:
    """What of the robot the episode's IK depends on beyond the targets (its gripper TCP and
    natural posture): part of the episode's cache key, so that a changed robot re-solves."""
    from humi.robot import default_robot

    config = default_robot().config
    return {"gripper_tcp_offset": list(config.gripper_tcp_offset),
            "natural_posture": dict(sorted(config.natural_posture.items()))}


def _plan_episode(episode: Episode, ctx: _Context) -> EpisodePlan | Rejection:
    """One episode's plan from small steps, or its rejection with the reason."""
    config = ctx.config
    entry: dict = {"episode": episode.index, "label": episode.label}
    reason = _check_marks(episode, config)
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
    key = _digest({"schema": SCHEMA, "episode": asdict(episode), "steps": [int(ks[0]),
                   int(ks[-1]), len(ks)], "videos": [r.key for r in chosen.values()],
                   "calibration": _calibration_key(ctx.session),
                   "trackers": ctx.trackers, "settings": config.settings(),
                   "robot": _robot_key()})
    return EpisodePlan(episode, entry, chosen, ks, keypoints, widths, entry["width_calibrated"],
                       ctx.cache / f"episode_{episode.index:04d}-{key}", config.fps)


# ------------------------------------------------------------------------------ IK


@dataclass(frozen=True)
class _EpisodeTask:
    targets: KeypointTargets
    """The 50 Hz keypoint targets of the episode."""
    motion_fps: float
    motion_path: Path
    cache: Path
    times: np.ndarray
    """(T,) the 20 Hz grid of the episode, with its keypoint positions and widths."""
    keypoint_pos: np.ndarray
    widths: np.ndarray
    plot_path: Path
    title: str


def _episode_step(task: _EpisodeTask) -> dict:
    """Batch IK of one episode, its motion file and plot (a worker process)."""
    from humi.ik import IKConfig
    from humi.ik.solver import WholeBodyIK
    from humi.process.plots import plot_episode
    from humi.retarget import motion_from_ik
    from humi.robot import default_robot

    robot = default_robot()
    ik = WholeBodyIK(robot, IKConfig())  # the targets are in the robot's convention already
    solved = ik.solve_batch(task.targets)
    motion = motion_from_ik(robot, solved, task.motion_fps)
    # The gripper command at the motion's rate, for the low-level controller's grippers.
    motion.gripper_width = np.stack([np.interp(solved.targets.time, task.times,
                                               task.widths[:, c]) for c in (0, 1)], 1)
    motion.save(task.motion_path)
    report = solved.report
    t0 = float(task.times[0])
    plot_episode(task.plot_path, task.times - t0, task.keypoint_pos, task.widths,
                 solved.targets.time - t0, report.position_error, report.unreachable,
                 ik.config.feasibility.max_position_error, title=task.title)
    summary = {"feasible_fraction": report.feasible_fraction,
               "mean_position_error_mm": float(1000 * np.nanmean(report.position_error)),
               "min_collision_distance_mm": float(1000 * np.min(
                   report.min_collision_distance)),
               "joint_limit_violations": int(report.joint_limit_violations)}
    save_npz_atomic(task.cache, time=solved.targets.time, joint_pos=motion.joint_pos,
                    summary=np.array(json.dumps(summary)))
    return summary


class _Inline(Executor):
    """An executor that runs each task at once in this process (``workers=1``)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            future.set_exception(exc)
        return future


def _motion_path(plan: EpisodePlan) -> Path:
    return plan.stem.parent / (plan.stem.name + "-motion.npz")


def _solve_episodes(plans: list[EpisodePlan], ctx: _Context, pool: Executor,
                    result: ProcessResult) -> dict[int, str]:
    """IK of every plan not in the cache; returns the errors by episode index."""
    from tqdm import tqdm

    config = ctx.config
    futures = {}
    for plan in plans:
        if not config.force and plan.stem.with_suffix(".npz").exists() and _motion_path(
                plan).exists():
            result.cached_episodes += 1
            continue
        lo, hi = plan.times[0], plan.times[-1]
        targets = ctx.targets(np.arange(lo, hi + 1e-9, 1.0 / config.motion_fps))
        task = _EpisodeTask(targets, config.motion_fps, _motion_path(plan),
                            plan.stem.with_suffix(".npz"), plan.times, plan.keypoints.pos,
                            plan.widths, plan.stem.parent / (plan.stem.name + ".png"),
                            f"episode {plan.episode.index} {plan.episode.label}".strip())
        futures[pool.submit(_episode_step, task)] = plan.episode.index
    result.computed_episodes = len(futures)
    bar = tqdm(total=len(futures), desc="episodes (IK)", unit="episode",
               disable=not config.progress or not futures)
    errors = {}
    for future, index in futures.items():
        try:
            future.result()
        except Exception as exc:
            errors[index] = f"IK failed: {exc!r}"
        bar.update()
    bar.close()
    return errors


# ------------------------------------------------------------------------------ outputs


def _write_outputs(plans: list[EpisodePlan], errors: dict[int, str], ctx: _Context,
                   result: ProcessResult, staging: Path) -> None:
    """The zarr, motion files and report plots of the kept episodes, into ``staging``."""
    from humi.datasets import Motion
    from humi.datasets.highlevel import HighLevelDatasetWriter
    from humi.robot import default_robot

    config = ctx.config
    robot = default_robot()
    writer = HighLevelDatasetWriter(
        staging / "highlevel.zarr", robot.joint_names, fps=config.fps,
        image_size=config.image_size,
        attrs={"image": config.view.summary(), "tracker_calibrated": result.tracker_calibrated,
               "gripper_layout": ctx.layout.to_dict(), "clock": "unix",
               "keypoints_convention": convention_of(ctx.pelvis_height_scale)})
    motions, report_dir = staging / "motions", staging / "report"
    motions.mkdir(parents=True)
    report_dir.mkdir(parents=True)
    for plan in plans:
        entry = plan.entry
        if plan.episode.index in errors:
            result.rejected.append({**entry, "reason": errors[plan.episode.index]})
            continue
        ik = load_npz(plan.stem.with_suffix(".npz"), ("joint_pos", "time", "summary"))
        summary = json.loads(str(ik["summary"]))
        feasible = summary["feasible_fraction"]
        if feasible < config.min_feasible_fraction:
            result.rejected.append({**entry, "reason": (
                f"mostly unreachable for the robot: feasible {100 * feasible:.0f}% < "
                f"{100 * config.min_feasible_fraction:.0f}%"), **summary})
            continue
        times = plan.times
        joint_pos = np.stack([np.interp(times, ik["time"], ik["joint_pos"][:, j])
                              for j in range(ik["joint_pos"].shape[1])], axis=1)
        images = {}
        for cam, role in zip(("camera0", "camera1"), GRIPPER_ROLES, strict=True):
            r = plan.chosen[role]
            d = ctx.data[r.name]
            rows = d["grid_rows"][np.searchsorted(d["grid"], plan.steps)]
            images[cam] = np.load(ctx.cache / f"{r.key}.npy", mmap_mode="r")[rows]
        motion_name = f"episode_{plan.episode.index:04d}.npz"
        writer.add_episode(times, images, plan.keypoints.pos, plan.keypoints.quat, plan.widths,
                           joint_pos, source=f"{ctx.session.path}#{plan.episode.index}",
                           info={"label": plan.episode.label, "prompt": plan.episode.label,
                                 "videos": entry["videos"],
                                 "width_calibrated": entry["width_calibrated"],
                                 "width_range": entry["width_range"], "motion": motion_name})
        motion = Motion.load(_motion_path(plan))  # the cached IK, with today's prompt
        motion.prompt = plan.episode.label
        motion.save(motions / motion_name)
        plot_name = f"episode_{plan.episode.index:04d}.png"
        shutil.copyfile(plan.stem.parent / (plan.stem.name + ".png"), report_dir / plot_name)
        result.kept.append({**entry, "steps": len(plan.steps),
                            "seconds": float(times[-1] - times[0]), "motion": motion_name,
                            "plot": plot_name, **summary})
    result.rejected.sort(key=lambda e: e["episode"])
    for r in result.recordings:
        png = ctx.cache / f"{r.key}-sync.png"
        if png.exists():
            shutil.copyfile(png, report_dir / f"sync_{r.name.replace('/', '_')}.png")


def _existing_episodes(out: Path) -> int:
    manifest = out / "cache" / "manifest.json"
    try:
        return len(json.loads(manifest.read_text())["kept"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0


def swap_in(staging: Path, out: Path) -> None:
    """Replace the dataset's outputs (zarr, motions, report) by the staged ones, each by a
    rename; the staging folder goes."""
    for name in ("highlevel.zarr", "motions", "report"):
        target = out / name
        old = out / f".{name}.old"
        shutil.rmtree(old, ignore_errors=True)
        if target.exists():
            target.rename(old)
        (staging / name).rename(target)
        shutil.rmtree(old, ignore_errors=True)
    shutil.rmtree(staging, ignore_errors=True)


# ------------------------------------------------------------------------------ the run


def _episode_grid(episodes: list[Episode], config: ProcessConfig) -> np.ndarray:
    """Global grid indices inside any usable episode's marks."""
    ks = [np.arange(np.ceil(e.start * config.fps), np.floor(e.stop * config.fps) + 1,
                    dtype=np.int64)
          for e in episodes if _check_marks(e, config) is None]
    return np.unique(np.concatenate(ks)) if ks else np.zeros(0, dtype=np.int64)


def _session_layout(session: Session) -> GripperLayout:
    try:
        return GripperLayout.from_dict(session.meta.get("gripper_layout", "umi"))
    except HumiError as exc:
        raise HumiError(f"{session.path / 'session.json'}: gripper_layout: {exc}") from None


def _check_session(session: Session, config: ProcessConfig) -> list[VideoRecording]:
    recordings = session.recordings
    if not recordings:
        raise HumiError(f"{session.path}: no videos in the session; add a GoPro card's files "
                        f"with `humi session add-videos {session.path} CARD_DIR`")
    for r in recordings:
        if r.role not in GRIPPER_ROLES:
            raise HumiError(f"{session.path}: recording {r.name} has role {r.role!r}; use one "
                            f"of {list(GRIPPER_ROLES)}")
    if session.calibration is None and not config.uncalibrated:
        raise HumiError(f"{session.path}: no tracker calibration; run `humi calibrate "
                        f"{session.path}` first, or pass --uncalibrated to process the raw "
                        "tracker poses (the dataset then records that it is uncalibrated)")
    return recordings


def _recording_tasks(session: Session, recordings: list[VideoRecording], layout: GripperLayout,
                     config: ProcessConfig, cache: Path, result: ProcessResult
                     ) -> list[_RecordingTask]:
    """A task per recording not in the cache (cached ones go straight into ``result``)."""
    grid = _episode_grid(session.episodes, config)
    marks = [asdict(e) for e in session.episodes]
    workers = config.workers or os.cpu_count() or 1
    tasks = []
    for rec in recordings:
        files = tuple(session.path / "videos" / c for c in rec.chapters)
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            result.recordings.append(RecordingResult(
                rec.name, rec.role, rec.camera, list(rec.chapters), rec.role_source,
                error=f"file(s) missing from videos/: {', '.join(missing)}"))
            continue
        stats = [(f.stat().st_size, f.stat().st_mtime_ns) for f in files]
        key = _digest({"schema": SCHEMA, "files": stats, "recording": rec.to_dict(),
                       "tracker": _stream_digest(session, rec.role), "marks": marks,
                       "layout": layout.to_dict(), "settings": config.settings()})
        stem = cache / f"{rec.name.replace('/', '_')}-{key}"
        cached = None if config.force else _load_recording(stem)
        if cached is not None:
            result.cached_steps += 1
            cached.key = stem.name
            result.recordings.append(cached)
            continue
        s = session.streams.get(rec.role)
        tracker = ((s.time, s.quat, s.valid) if s is not None else
                   (np.zeros(0), np.zeros((0, 4)), np.zeros(0, bool)))
        tasks.append(_RecordingTask(rec, files, layout, tracker, grid, config.fps, config.view,
                                    config.camera_utc_offset, stem,
                                    workers if len(recordings) == 1 else 1))
    return tasks


def _run_recordings(tasks: list[_RecordingTask], pool: Executor, config: ProcessConfig,
                    result: ProcessResult) -> None:
    from tqdm import tqdm

    result.computed_steps = len(tasks)
    futures = {pool.submit(_recording_step, t): t for t in tasks}
    bar = tqdm(total=len(futures), desc="videos", unit="recording",
               disable=not config.progress or not futures)
    for future, t in futures.items():
        try:
            rec = future.result()
        except Exception as exc:
            r = t.recording
            rec = RecordingResult(r.name, r.role, r.camera, list(r.chapters), r.role_source,
                                  error=f"failed: {exc!r}")
        rec.key = t.cache.name
        result.recordings.append(rec)
        bar.update()
    bar.close()
    result.recordings.sort(key=lambda r: r.name)


def process_session(session_path: str | Path, out: str | Path,
                    config: ProcessConfig | None = None) -> ProcessResult:
    """Process one session into ``out`` (see the module docstring)."""
    config = config or ProcessConfig()
    config.check()
    started = _time.perf_counter()
    session = Session.open(session_path)
    recordings = _check_session(session, config)
    layout = _session_layout(session)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise HumiError(f"{out}: exists and is not a folder; --out names the dataset folder")
    if out.resolve() == session.path.resolve() or session.path.resolve() in out.resolve(
            ).parents:
        raise HumiError(f"{out}: inside the session; write the dataset elsewhere")
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    result = ProcessResult(tracker_calibrated=session.calibration is not None,
                           skipped_videos=list(session.meta.get("skipped_videos", [])))
    workers = config.workers or os.cpu_count() or 1
    tasks = _recording_tasks(session, recordings, layout, config, cache, result)
    pool: Executor = (_Inline() if workers == 1 else
                      ProcessPoolExecutor(workers, mp_context=get_context("spawn")))
    try:
        _run_recordings(tasks, pool, config, result)
        _run_episodes(session, out, config, result, layout, pool)
    finally:
        pool.shutdown()
    result.seconds = _time.perf_counter() - started
    return result


def _run_episodes(session: Session, out: Path, config: ProcessConfig, result: ProcessResult,
                  layout: GripperLayout, pool: Executor) -> None:
    from humi.process.report import write_report

    cache = out / "cache"
    trackers = {r: _stream_digest(session, r) for r in KEYPOINT_NAMES}
    run_key = _digest({"schema": SCHEMA, "dataset": DATASET_SCHEMA,
                       "recordings": [asdict(r) for r in result.recordings],
                       "episodes": [asdict(e) for e in session.episodes],
                       "calibration": _calibration_key(session),
                       "trackers": trackers, "settings": config.settings(),
                       "robot": _robot_key()})
    manifest = cache / "manifest.json"
    if not config.force and manifest.exists() and (out / "highlevel.zarr").exists():
        previous = json.loads(manifest.read_text())
        if previous.get("key") == run_key:
            result.kept, result.rejected = previous["kept"], previous["rejected"]
            result.gripper_calibrations = previous.get("gripper_calibrations", [])
            result.cached_episodes = len(result.kept)
            return
    data = {r.name: load_npz(cache / f"{r.key}.npz") for r in result.recordings
            if r.error is None}
    calibrations = _gripper_calibrations(result.recordings, data, layout, config)
    result.gripper_calibrations = list(calibrations.values())
    ctx = _Context(session, config, result.recordings, data, calibrations, layout, cache,
                   trackers, session.calibration.pelvis_height_scale
                   if session.calibration is not None else 1.0)
    plans = []
    for episode in session.episodes:
        plan = _plan_episode(episode, ctx)
        if isinstance(plan, Rejection):
            result.rejected.append({**plan.entry, "reason": plan.reason})
        else:
            plans.append(plan)
    errors = _solve_episodes(plans, ctx, pool, result)
    staging = out / f".staging-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    _write_outputs(plans, errors, ctx, result, staging)
    write_report(staging / "report", session, result)
    previous = _existing_episodes(out)
    if not result.kept and not (out / "highlevel.zarr").exists():
        # Nothing to write a dataset of: no empty skeleton that looks like one; the report
        # (why) and the cache (a rerun reuses the video work) stay.
        shutil.rmtree(out / "report", ignore_errors=True)
        (staging / "report").rename(out / "report")
        shutil.rmtree(staging, ignore_errors=True)
        return
    if not result.kept and previous and not config.force:
        # The existing dataset stays; this run's report goes beside it.
        last = out / "report-of-failed-run"
        shutil.rmtree(last, ignore_errors=True)
        (staging / "report").rename(last)
        shutil.rmtree(staging, ignore_errors=True)
        result.kept_previous = previous
        return
    swap_in(staging, out)
    manifest.write_text(json.dumps({"key": run_key, "kept": result.kept,
                                    "rejected": result.rejected,
                                    "gripper_calibrations": result.gripper_calibrations})
                        + "\n")
