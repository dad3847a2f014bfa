"""``humi process``: a recorded session to the two training datasets.

Per video (the session's ``videos`` map names each file's gripper role): GPMF telemetry, sync
to that gripper's tracker, gripper width; each step's result is cached under
``DATASET/cache`` keyed by the video's size and modification time and the step's settings, so a
rerun redoes only what changed. Per episode mark: the episode is the intersection of the mark
with every video's span on the tracker clock; on it, a 20 Hz timeline (the policy's rate)
takes the keypoint poses (calibrated tracker poses), both gripper widths and both cameras'
nearest frames (224 × 224), and the batch IK solves the keypoints at 50 Hz into a low-level
motion file. An episode that cannot be made (a video without telemetry, a failed sync, a
gripper never seen, a robot that cannot follow most of it) is rejected with its reason and the
rest goes on. ``DATASET/report/index.html`` shows it all.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from humi.capture.calibration import Calibration
from humi.capture.session import Session
from humi.datasets.highlevel import CAMERAS, HighLevelDatasetWriter
from humi.errors import HumiError
from humi.geometry import quat_slerp
from humi.ik import IKConfig, KeypointTargets, WholeBodyIK
from humi.io import load_npz, save_npz_atomic
from humi.process.sample import GRIPPER_IDS
from humi.retarget import motion_from_ik
from humi.robot import KEYPOINT_NAMES, default_robot


@dataclass
class ProcessConfig:
    fps: float = 20.0
    motion_fps: float = 50.0
    image_size: int = 224
    min_feasible_fraction: float = 0.5
    """Episodes the robot can follow for less than this fraction are rejected."""
    force: bool = False


@dataclass
class VideoResult:
    name: str
    role: str
    offset_s: float | None = None
    drift_ppm: float | None = None
    confidence: float | None = None
    valid_width_fraction: float | None = None
    span: tuple[float, float] | None = None
    """The video's span on the tracker clock."""
    error: str | None = None


@dataclass
class ProcessResult:
    videos: list[VideoResult] = field(default_factory=list)
    kept: list[dict] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    cached_steps: int = 0
    computed_steps: int = 0


def _key(path: Path, settings: dict) -> str:
    stat = path.stat()
    text = json.dumps({"size": stat.st_size, "mtime": stat.st_mtime_ns, **settings},
                      sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _video_steps(video: Path, role: str, session: Session, cache: Path, result: ProcessResult,
                 force: bool) -> tuple[VideoResult, dict | None]:
    """Telemetry, sync and width of one video, cached."""
    from humi.process.gripper import GripperWidthConfig, measure_gripper_widths
    from humi.process.sync import synchronize
    from humi.process.telemetry import read_telemetry

    out = VideoResult(video.name, role)
    stream = session.streams.get(role)
    gripper_id = GRIPPER_IDS[role]
    key = _key(video, {"role": role, "gripper": gripper_id, "trackers": len(stream.time)
                       if stream is not None else 0})
    cached = cache / f"{video.stem}-{key}.npz"
    if cached.exists() and not force:
        data = load_npz(cached)
        result.cached_steps += 1
        info = json.loads(str(data["info"]))
        out = VideoResult(**{**info, "span": tuple(info["span"]) if info["span"] else None})
        if out.error:
            return out, None
        return out, {"frame_times": data["frame_times"], "width": data["width"],
                     "valid": data["valid"]}
    result.computed_steps += 1
    def failed(reason: str) -> tuple[VideoResult, None]:
        out.error = reason
        save_npz_atomic(cached, frame_times=np.zeros(0), width=np.zeros(0),
                        valid=np.zeros(0, bool), info=np.array(json.dumps(asdict(out))))
        return out, None

    if stream is None:
        return failed(f"no {role} tracker stream in the session")
    try:
        tel = read_telemetry(video)
        sync = synchronize(tel.gyro.time, tel.gyro.data, stream.time, stream.quat, stream.valid)
        # The width step spreads itself over all cores (decoding dominates).
        widths = measure_gripper_widths(video, config=GripperWidthConfig(gripper_id=gripper_id))
    except HumiError as exc:
        return failed(str(exc))
    if not widths.valid.any():
        return failed(f"gripper {gripper_id}'s finger tags never seen")
    tracker_times = sync.video_to_tracker(widths.time)
    out.offset_s, out.drift_ppm, out.confidence = sync.offset_s, sync.drift_ppm, sync.confidence
    out.valid_width_fraction = widths.valid_fraction
    out.span = (float(tracker_times[0]), float(tracker_times[-1]))
    save_npz_atomic(cached, frame_times=tracker_times, width=widths.width, valid=widths.valid,
                    info=np.array(json.dumps(asdict(out))))
    return out, {"frame_times": tracker_times, "width": widths.width, "valid": widths.valid}


def _frames_at(video: Path, tracker_frame_times: np.ndarray, times: np.ndarray, size: int
               ) -> np.ndarray:
    """Nearest video frame (resized) at each tracker time; one pass over the video."""
    import av
    import cv2

    wanted = np.clip(np.searchsorted(tracker_frame_times, times), 0,
                     len(tracker_frame_times) - 1)
    prev = np.clip(wanted - 1, 0, len(tracker_frame_times) - 1)
    closer = np.abs(tracker_frame_times[prev] - times) < np.abs(
        tracker_frame_times[wanted] - times)
    wanted = np.where(closer, prev, wanted)
    out = np.zeros((len(times), size, size, 3), dtype=np.uint8)
    need: dict[int, list[int]] = {}
    for i, f in enumerate(wanted):
        need.setdefault(int(f), []).append(i)
    with av.open(str(video)) as container:
        container.streams.video[0].thread_type = "AUTO"  # FFmpeg's frame threads
        for index, frame in enumerate(container.decode(video=0)):
            if index in need:
                image = cv2.resize(frame.to_ndarray(format="rgb24"), (size, size),
                                   interpolation=cv2.INTER_AREA)
                for i in need[index]:
                    out[i] = image
            if index >= max(need):
                break
    return out


def _keypoints_at(session: Session, times: np.ndarray, calibration: Calibration | None
                  ) -> KeypointTargets:
    pos = np.full((len(times), 5, 3), np.nan)
    quat = np.full((len(times), 5, 4), np.nan)
    valid = np.zeros((len(times), 5), dtype=bool)
    for k, role in enumerate(KEYPOINT_NAMES):
        s = session.streams[role]
        ok = s.valid
        t, p, q = s.time[ok], s.pos[ok], s.quat[ok]
        if len(t) < 2:
            continue
        hi = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
        lo = hi - 1
        frac = np.clip((times - t[lo]) / (t[hi] - t[lo]), 0, 1)
        inside = (times >= t[0]) & (times <= t[-1]) & (t[hi] - t[lo] < 0.1)
        pk = (1 - frac)[:, None] * p[lo] + frac[:, None] * p[hi]
        qk = quat_slerp(q[lo], q[hi], frac)
        if calibration is not None and role in calibration.offsets:
            pk, qk = calibration.apply(role, pk, qk)
        pos[inside, k], quat[inside, k], valid[inside, k] = pk[inside], qk[inside], True
    return KeypointTargets.create(times, pos, quat, valid)


def process_session(session_path: str | Path, out: str | Path,
                    config: ProcessConfig | None = None) -> ProcessResult:
    """Process one session into ``out`` (see the module docstring)."""
    config = config or ProcessConfig()
    session = Session.open(session_path)
    out = Path(out)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    videos = session.meta.get("videos", {})
    if not videos:
        raise HumiError(f"{session.path}: session.json names no videos (\"videos\": {{file: "
                        "role}})")
    calib_data = session.meta.get("calibration", {})
    calibration = Calibration.from_dict(calib_data) if "offsets" in calib_data else None
    scale = (calibration.pelvis_height_scale if calibration
             else float(calib_data.get("pelvis_height_scale", 1.0)))
    result = ProcessResult()
    per_video = {}
    for name, role in videos.items():
        video_result, data = _video_steps(session.path / "videos" / name, role, session, cache,
                                          result, config.force)
        result.videos.append(video_result)
        if data is not None:
            per_video[name] = data
    # The episodes depend on every video step, the episode marks, the calibration, the
    # tracker streams and the settings: when none changed, the last outputs stand.
    run_key = hashlib.sha1(json.dumps({
        "videos": [asdict(v) for v in result.videos],
        "episodes": [asdict(e) for e in session.episodes],
        "calibration": calib_data,
        "trackers": {r: [len(st.time), float(st.time[-1]) if len(st.time) else 0.0]
                     for r, st in session.streams.items()},
        "config": {k: v for k, v in asdict(config).items() if k != "force"},
    }, sort_keys=True, default=str).encode()).hexdigest()
    manifest = cache / "manifest.json"
    if not config.force and manifest.exists() and (out / "highlevel.zarr").exists():
        previous = json.loads(manifest.read_text())
        if previous.get("key") == run_key:
            result.kept, result.rejected = previous["kept"], previous["rejected"]
            return result
    robot = default_robot()
    writer = HighLevelDatasetWriter(out / "highlevel.zarr", robot.joint_names, fps=config.fps,
                                    image_size=config.image_size, overwrite=True)
    (out / "motions").mkdir(exist_ok=True)
    for episode in session.episodes:
        reason = None
        if not episode.complete:
            reason = "incomplete (the recorder stopped before the episode's end)"
        elif episode.accepted is False:
            reason = "discarded by the demonstrator"
        failed = [v for v in result.videos if v.error]
        if reason is None and failed:
            reason = "; ".join(f"{v.name}: {v.error}" for v in failed)
        entry = {"episode": episode.index, "label": episode.label}
        if reason is None:
            lo = max([episode.start] + [v.span[0] for v in result.videos])
            hi = min([episode.stop] + [v.span[1] for v in result.videos])
            if hi - lo < 1.0:
                reason = "the videos cover less than 1 s of the episode"
        if reason is None:
            times = np.arange(lo, hi, 1.0 / config.fps)
            keypoints = _keypoints_at(session, times, calibration)
            motion_targets = _keypoints_at(session, np.arange(lo, hi, 1.0 / config.motion_fps),
                                           calibration)
            ik = WholeBodyIK(robot, IKConfig(pelvis_height_scale=scale))
            solved = ik.solve_batch(motion_targets)
            feasible = solved.report.feasible_fraction
            if feasible < config.min_feasible_fraction:
                reason = (f"mostly unreachable for the robot: feasible {100 * feasible:.0f}% "
                          f"< {100 * config.min_feasible_fraction:.0f}%")
        if reason is not None:
            result.rejected.append({**entry, "reason": reason})
            continue
        motion = motion_from_ik(robot, solved, config.motion_fps)
        motion_path = out / "motions" / f"episode_{episode.index:04d}.npz"
        motion.save(motion_path)
        joint_pos = np.stack([np.interp(times, solved.time, motion.joint_pos[:, j])
                              for j in range(motion.joint_pos.shape[1])], axis=1)
        images, widths = {}, np.zeros((len(times), 2))
        for cam, (name, role) in zip(CAMERAS, sorted(videos.items()), strict=False):
            data = per_video[name]
            images[cam] = _frames_at(session.path / "videos" / name, data["frame_times"],
                                     times, config.image_size)
            good = data["valid"]
            column = 0 if role == "left_gripper" else 1
            widths[:, column] = np.interp(times, data["frame_times"][good], data["width"][good])
        writer.add_episode(times, images, keypoints.pos, keypoints.quat, widths, joint_pos,
                           source=f"{session.path}#{episode.index}")
        result.kept.append({**entry, "steps": len(times), "motion": motion_path.name,
                            "feasible_fraction": feasible})
    manifest.write_text(json.dumps({"key": run_key, "kept": result.kept,
                                    "rejected": result.rejected}, default=float) + "\n")
    report = {"session": str(session.path), "videos": [asdict(v) for v in result.videos],
              "kept": result.kept, "rejected": result.rejected}
    (out / "report").mkdir(exist_ok=True)
    (out / "report" / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    _write_html(out / "report" / "index.html", report)
    return result


def _write_html(path: Path, report: dict) -> None:
    import html

    def offset(v: dict) -> str:
        return "" if v["offset_s"] is None else f"{v['offset_s']:+.4f} s"

    rows = "".join(
        f"<tr><td>{html.escape(v['name'])}</td><td>{v['role']}</td><td>{offset(v)}</td>"
        f"<td>{html.escape(v['error'] or 'ok')}</td></tr>" for v in report["videos"])
    kept = "".join(f"<tr><td>{e['episode']}</td><td>kept</td><td>{e['steps']} steps, feasible "
                   f"{100 * e['feasible_fraction']:.0f}%</td></tr>" for e in report["kept"])
    rejected = "".join(f"<tr><td>{e['episode']}</td><td>rejected</td>"
                       f"<td>{html.escape(e['reason'])}</td></tr>" for e in report["rejected"])
    path.write_text(
        "<!doctype html><meta charset=utf-8><title>humi process report</title>"
        f"<h1>{html.escape(report['session'])}</h1>"
        "<h2>Videos</h2><table border=1><tr><th>video</th><th>role</th><th>offset</th>"
        f"<th>status</th></tr>{rows}</table>"
        "<h2>Episodes</h2><table border=1><tr><th>episode</th><th>kept?</th><th>details</th>"
        f"</tr>{kept}{rejected}</table>\n")
