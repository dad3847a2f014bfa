"""``humi process``: a recorded session to the two training datasets.

**Videos.** The session's ``videos`` map names each file's gripper role (a gripper usually
has one file per episode, GoPro style). Per video, in one worker: GPMF telemetry, sync to
that gripper's tracker, then **one decode** that measures the gripper width in every frame
and keeps the frames the dataset needs (the 20 Hz grid points inside the episode marks,
resized to 224 × 224, into a memory-mapped ``.npy``). Results are cached under
``DATASET/cache`` keyed by the video's size and modification time, its tracker stream, the
episode marks and the settings; a failure (no telemetry, a failed sync, no finger tags) is
cached too, with its reason.

**Episodes.** The dataset clock is the tracker clock, on a global grid ``k / fps``. For each
complete, accepted episode and each gripper, the usable video that covers most of the
episode is chosen; the episode is the intersection of its marks with the chosen videos'
spans. On it: keypoint poses (calibrated tracker poses, interpolated), both widths, both
cameras' thumbnails (20 Hz, the high-level dataset) and the batch IK at 50 Hz (one low-level
motion file per episode). IK results are cached per episode. An episode that cannot be made
(no usable video of a gripper, under ``min_covered`` seconds, a robot that cannot follow
most of it) is rejected with its reason and the rest goes on.

**Parallelism.** Videos and IK episodes are tasks for one pool of ``workers`` spawned
processes (spawn, not fork: see :mod:`humi.process.gripper`); a session with a single video
lets that video's width step use the cores instead.

``DATASET/report/index.html`` (with ``report.json`` and PNG plots) shows it all.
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

from humi.capture.session import Episode, Session
from humi.capture.sources import session_targets
from humi.datasets.highlevel import HighLevelDatasetWriter
from humi.errors import HumiError
from humi.ik.targets import KeypointTargets
from humi.io import load_npz, save_npz_atomic
from humi.process.sample import GRIPPER_IDS
from humi.robot import KEYPOINT_NAMES

SCHEMA = "humi.process/3"
GRIPPER_ROLES = tuple(GRIPPER_IDS)


@dataclass
class ProcessConfig:
    fps: float = 20.0
    """Rate of the high-level dataset (the policy's)."""
    motion_fps: float = 50.0
    """Rate of the low-level motion files (the controller's)."""
    image_size: int = 224
    min_feasible_fraction: float = 0.5
    """Episodes the robot can follow for less than this fraction are rejected."""
    min_covered: float = 1.0
    """Episodes whose videos cover less than this many seconds are rejected."""
    workers: int = 0
    """Worker processes (0: one per core)."""
    force: bool = False
    """Recompute everything, ignoring the cache."""
    progress: bool = False

    def settings(self) -> dict:
        """What the outputs depend on (not how they are computed)."""
        return {k: v for k, v in asdict(self).items()
                if k not in ("force", "progress", "workers")}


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
    key: str = ""


@dataclass
class ProcessResult:
    videos: list[VideoResult] = field(default_factory=list)
    kept: list[dict] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    cached_steps: int = 0
    computed_steps: int = 0
    """Video steps read from the cache and computed."""
    cached_episodes: int = 0
    computed_episodes: int = 0
    seconds: float = 0.0


def _digest(obj: object) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _stream_digest(session: Session, role: str) -> list:
    s = session.streams.get(role)
    if s is None or not len(s.time):
        return [0]
    return [len(s.time), float(s.time[0]), float(s.time[-1]),
            hashlib.sha1(s.quat.tobytes()).hexdigest()[:12]]


# ------------------------------------------------------------------------------ videos


@dataclass(frozen=True)
class _VideoTask:
    video: Path
    role: str
    tracker: tuple[np.ndarray, np.ndarray, np.ndarray]
    """(time, quat, valid) of the role's tracker."""
    grid: np.ndarray
    """Grid indices k (times k / fps) the dataset may need from this video."""
    fps: float
    image_size: int
    cache: Path
    """Cache file stem: ``.npz`` results, ``.npy`` thumbnails, ``-sync.png``."""
    workers: int


def _video_step(task: _VideoTask) -> VideoResult:
    """Telemetry, sync, width and thumbnails of one video (a worker process)."""
    from humi.process.gripper import GripperWidthConfig, Thumbnails, measure_gripper_widths
    from humi.process.plots import plot_sync
    from humi.process.sync import synchronize
    from humi.process.telemetry import read_telemetry

    out = VideoResult(task.video.name, task.role)
    t_time, t_quat, t_valid = task.tracker

    def done(**arrays: np.ndarray) -> VideoResult:
        save_npz_atomic(task.cache.with_suffix(".npz"), info=np.array(json.dumps(asdict(out))),
                        **arrays)
        return out

    if not len(t_time):
        out.error = f"no {task.role} tracker stream in the session"
        return done()
    try:
        tel = read_telemetry(task.video)
        sync = synchronize(tel.gyro.time, tel.gyro.data, t_time, t_quat, t_valid)
    except HumiError as exc:
        out.error = str(exc)
        return done()
    frame_times = sync.video_to_tracker(tel.frame_times)
    out.offset_s, out.drift_ppm = sync.offset_s, sync.drift_ppm
    out.confidence = sync.confidence
    out.span = (float(frame_times[0]), float(frame_times[-1]))
    times = task.grid / task.fps
    inside = (times >= frame_times[0]) & (times <= frame_times[-1])
    grid, times = task.grid[inside], times[inside]
    nearest = np.clip(np.searchsorted(frame_times, times), 0, len(frame_times) - 1)
    earlier = np.clip(nearest - 1, 0, None)
    nearest = np.where(np.abs(frame_times[earlier] - times) < np.abs(frame_times[nearest] - times),
                       earlier, nearest)
    frames = np.unique(nearest)
    thumbs = Thumbnails(frames, task.cache.with_suffix(".npy"), task.image_size)
    try:
        widths = measure_gripper_widths(
            task.video, config=GripperWidthConfig(gripper_id=GRIPPER_IDS[task.role],
                                                  workers=task.workers), thumbnails=thumbs)
    except HumiError as exc:
        out.error = str(exc)
        return done()
    if not widths.valid.any():
        out.error = (f"gripper {GRIPPER_IDS[task.role]}'s finger tags never seen "
                     f"(ids {6 * GRIPPER_IDS[task.role]}, {6 * GRIPPER_IDS[task.role] + 1})")
        return done()
    out.valid_width_fraction = widths.valid_fraction
    plot_sync(str(task.cache) + "-sync.png", sync, tel.gyro.time, tel.gyro.data, t_time,
              t_quat, t_valid, title=f"{task.video.name} -> {task.role} tracker")
    # Row of each grid index in the thumbnail file.
    rows = np.searchsorted(frames, nearest)
    return done(frame_times=frame_times, width=widths.width, valid=widths.valid,
                grid=grid, grid_rows=rows)


def _load_video(cache: Path) -> VideoResult | None:
    path = cache.with_suffix(".npz")
    if not path.exists():
        return None
    try:
        info = json.loads(str(load_npz(path, ("info",))["info"]))
    except (HumiError, json.JSONDecodeError):
        return None  # an unreadable cache entry is recomputed
    info["span"] = tuple(info["span"]) if info.get("span") else None
    return VideoResult(**info)


# ------------------------------------------------------------------------------ episodes


@dataclass(frozen=True)
class _EpisodeTask:
    targets: KeypointTargets
    """The 50 Hz keypoint targets of the episode."""
    pelvis_height_scale: float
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
    from humi.ik import IKConfig, WholeBodyIK
    from humi.process.plots import plot_episode
    from humi.retarget import motion_from_ik
    from humi.robot import default_robot

    robot = default_robot()
    ik = WholeBodyIK(robot, IKConfig(pelvis_height_scale=task.pelvis_height_scale))
    solved = ik.solve_batch(task.targets)
    motion = motion_from_ik(robot, solved, task.motion_fps)
    # The gripper command at the motion's rate, for the low-level controller's grippers.
    motion.gripper_width = np.stack([np.interp(solved.targets.time, task.times,
                                               task.widths[:, c]) for c in (0, 1)], 1)
    motion.save(task.motion_path)
    report = solved.report
    plot_episode(task.plot_path, task.times, task.keypoint_pos, task.widths,
                 solved.targets.time, report.position_error, report.unreachable,
                 ik.config.feasibility.max_position_error, title=task.title)
    summary = {"feasible_fraction": report.feasible_fraction,
               "mean_position_error_mm": float(1000 * np.nanmean(report.position_error)),
               "min_collision_distance_mm": float(1000 * np.min(
                   report.min_collision_distance)),
               "joint_limit_violations": int(report.joint_limit_violations)}
    save_npz_atomic(task.cache, time=solved.targets.time, joint_pos=motion.joint_pos,
                    summary=np.array(json.dumps(summary)))
    return summary


# ------------------------------------------------------------------------------ the run


class _Inline(Executor):
    """An executor that runs each task at once in this process (``workers=1``)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            future.set_exception(exc)
        return future


def _episode_grid(episodes: list[Episode], fps: float) -> np.ndarray:
    """Global grid indices inside any usable episode's marks."""
    ks = [np.arange(np.ceil(e.start * fps), np.floor(e.stop * fps) + 1, dtype=np.int64)
          for e in episodes if e.complete and e.accepted is not False]
    return np.unique(np.concatenate(ks)) if ks else np.zeros(0, dtype=np.int64)


def process_session(session_path: str | Path, out: str | Path,
                    config: ProcessConfig | None = None) -> ProcessResult:
    """Process one session into ``out`` (see the module docstring)."""
    from tqdm import tqdm

    config = config or ProcessConfig()
    started = _time.perf_counter()
    session = Session.open(session_path)
    out = Path(out)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    videos = dict(session.meta.get("videos", {}))
    if not videos:
        raise HumiError(f"{session.path}: session.json names no videos (\"videos\": {{file: "
                        "role}})")
    for name, role in videos.items():
        if role not in GRIPPER_ROLES:
            raise HumiError(f"{session.path}: video {name} has role {role!r}; use one of "
                            f"{list(GRIPPER_ROLES)}")
    calib = session.meta.get("calibration", {})
    scale = float(calib.get("pelvis_height_scale", 1.0))
    grid = _episode_grid(session.episodes, config.fps)
    marks = [asdict(e) for e in session.episodes]
    result = ProcessResult()
    workers = config.workers or os.cpu_count() or 1

    # --- per video: cached, or a task -------------------------------------------------------
    tasks: list[_VideoTask] = []
    for name, role in sorted(videos.items()):
        path = session.path / "videos" / name
        if not path.is_file():
            result.videos.append(VideoResult(name, role, error="file missing from videos/"))
            continue
        stat = path.stat()
        key = _digest({"schema": SCHEMA, "size": stat.st_size, "mtime": stat.st_mtime_ns,
                       "role": role, "tracker": _stream_digest(session, role),
                       "marks": marks, "settings": config.settings()})
        stem = cache / f"{path.stem}-{key}"
        cached = None if config.force else _load_video(stem)
        if cached is not None:
            result.cached_steps += 1
            cached.key = stem.name
            result.videos.append(cached)
            continue
        s = session.streams.get(role)
        tracker = ((s.time, s.quat, s.valid) if s is not None else
                   (np.zeros(0), np.zeros((0, 4)), np.zeros(0, bool)))
        tasks.append(_VideoTask(path, role, tracker, grid, config.fps, config.image_size, stem,
                                workers if len(videos) == 1 else 1))
    result.computed_steps = len(tasks)
    by_name = {v.name: v for v in result.videos}
    pool: Executor = (_Inline() if workers == 1 else
                      ProcessPoolExecutor(workers, mp_context=get_context("spawn")))
    try:
        futures = {pool.submit(_video_step, t): t for t in tasks}
        bar = tqdm(total=len(futures), desc="videos", unit="video",
                   disable=not config.progress or not futures)
        for future in futures:
            t = futures[future]
            try:
                video = future.result()
            except Exception as exc:
                video = VideoResult(t.video.name, t.role, error=f"failed: {exc!r}")
            video.key = t.cache.name
            by_name[video.name] = video
            bar.update()
        bar.close()
        result.videos = [by_name[n] for n in sorted(by_name)]
        _run_episodes(session, out, config, result, scale, pool)
    finally:
        pool.shutdown()
    result.seconds = _time.perf_counter() - started
    return result


def _choose_videos(episode: Episode, videos: list[VideoResult]
                   ) -> tuple[dict[str, VideoResult], str | None]:
    """Per gripper, the usable video covering most of the episode; or why there is none."""
    chosen: dict[str, VideoResult] = {}
    for role in GRIPPER_ROLES:
        best, overlap = None, 0.0
        for v in videos:
            if v.role == role and v.error is None and v.span is not None:
                o = min(episode.stop, v.span[1]) - max(episode.start, v.span[0])
                if o > overlap:
                    best, overlap = v, o
        if best is None:
            bad = [f"{v.name}: {v.error}" for v in videos if v.role == role and v.error]
            return chosen, (f"no usable {role} video covers it"
                            + (f" ({'; '.join(bad)})" if bad else ""))
        chosen[role] = best
    return chosen, None


def _run_episodes(session: Session, out: Path, config: ProcessConfig, result: ProcessResult,
                  scale: float, pool: Executor) -> None:
    from tqdm import tqdm

    from humi.ik.config import FeasibilityConfig
    from humi.robot import default_robot

    cache = out / "cache"
    calib = session.meta.get("calibration", {})
    trackers = {r: _stream_digest(session, r) for r in KEYPOINT_NAMES}
    run_key = _digest({"schema": SCHEMA, "videos": [asdict(v) for v in result.videos],
                       "episodes": [asdict(e) for e in session.episodes], "calibration": calib,
                       "trackers": trackers, "settings": config.settings()})
    manifest = cache / "manifest.json"
    if not config.force and manifest.exists() and (out / "highlevel.zarr").exists():
        previous = json.loads(manifest.read_text())
        if previous.get("key") == run_key:
            result.kept, result.rejected = previous["kept"], previous["rejected"]
            result.cached_episodes = len(result.kept)
            return
    video_data = {}
    plans = []
    for episode in session.episodes:
        entry: dict = {"episode": episode.index, "label": episode.label}
        reason = None
        if not episode.complete:
            reason = "incomplete (the recorder stopped before the episode's end)"
        elif episode.accepted is False:
            reason = "discarded by the demonstrator"
        else:
            chosen, reason = _choose_videos(episode, result.videos)
        if reason is None:
            lo = max([episode.start] + [v.span[0] for v in chosen.values()])
            hi = min([episode.stop] + [v.span[1] for v in chosen.values()])
            ks = np.arange(np.ceil(lo * config.fps), np.floor(hi * config.fps) + 1,
                           dtype=np.int64)
            for v in chosen.values():
                if v.name not in video_data:
                    video_data[v.name] = load_npz(cache / f"{v.key}.npz")
                ks = ks[np.isin(ks, video_data[v.name]["grid"])]
            covered = (ks[-1] - ks[0]) / config.fps if len(ks) > 1 else 0.0
            if covered < config.min_covered:
                reason = (f"the videos cover {covered:.2f} s of it (fewer than "
                          f"{config.min_covered:g} s)")
        if reason is None:
            times = ks / config.fps
            keypoints = session_targets(session, times)
            lost = [r for k, r in enumerate(KEYPOINT_NAMES) if not keypoints.valid[:, k].all()]
            if lost:
                reason = f"tracker lost during it: {', '.join(lost)}"
        if reason is None:
            widths = np.zeros((len(times), 2))
            for column, role in enumerate(GRIPPER_ROLES):
                d = video_data[chosen[role].name]
                inside = (d["frame_times"] >= times[0]) & (d["frame_times"] <= times[-1])
                good = d["valid"]
                if not good[inside].mean() >= 0.5:
                    reason = (f"{chosen[role].name}: the finger tags are seen in only "
                              f"{100 * good[inside].mean():.0f}% of its frames")
                    break
                widths[:, column] = np.interp(times, d["frame_times"][good], d["width"][good])
        if reason is not None:
            result.rejected.append({**entry, "reason": reason})
            continue
        entry["videos"] = {r: v.name for r, v in chosen.items()}
        key = _digest({"schema": SCHEMA, "episode": asdict(episode), "span": [lo, hi],
                       "videos": [v.key for v in chosen.values()], "calibration": calib,
                       "trackers": trackers, "settings": config.settings()})
        plans.append((episode, entry, chosen, ks, keypoints, widths, cache / f"episode_"
                      f"{episode.index:04d}-{key}"))
    # --- IK per episode, cached --------------------------------------------------------------
    futures = {}
    for episode, _, _, ks, keypoints, widths, stem in plans:
        if not config.force and stem.with_suffix(".npz").exists() and (
                stem.parent / (stem.name + "-motion.npz")).exists():
            result.cached_episodes += 1
            continue
        lo, hi = ks[0] / config.fps, ks[-1] / config.fps
        targets = session_targets(session, np.arange(lo, hi + 1e-9, 1.0 / config.motion_fps))
        task = _EpisodeTask(targets, scale, config.motion_fps,
                            stem.parent / (stem.name + "-motion.npz"), stem.with_suffix(".npz"),
                            ks / config.fps, keypoints.pos, widths,
                            stem.parent / (stem.name + ".png"),
                            f"episode {episode.index} {episode.label}".strip())
        futures[pool.submit(_episode_step, task)] = episode.index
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
    # --- outputs -----------------------------------------------------------------------------
    robot = default_robot()
    writer = HighLevelDatasetWriter(out / "highlevel.zarr", robot.joint_names, fps=config.fps,
                                    image_size=config.image_size, overwrite=True)
    motions = out / "motions"
    report_dir = out / "report"
    for stale in (motions, report_dir):
        shutil.rmtree(stale, ignore_errors=True)
        stale.mkdir(parents=True)
    for episode, entry, chosen, ks, keypoints, widths, stem in plans:
        if episode.index in errors:
            result.rejected.append({**entry, "reason": errors[episode.index]})
            continue
        ik = load_npz(stem.with_suffix(".npz"), ("joint_pos", "time", "summary"))
        summary = json.loads(str(ik["summary"]))
        feasible = summary["feasible_fraction"]
        if feasible < config.min_feasible_fraction:
            result.rejected.append({**entry, "reason": (
                f"mostly unreachable for the robot: feasible {100 * feasible:.0f}% < "
                f"{100 * config.min_feasible_fraction:.0f}%"), **summary})
            continue
        times = ks / config.fps
        joint_pos = np.stack([np.interp(times, ik["time"], ik["joint_pos"][:, j])
                              for j in range(ik["joint_pos"].shape[1])], axis=1)
        images = {}
        for cam, role in zip(("camera0", "camera1"), GRIPPER_ROLES, strict=True):
            d = video_data[chosen[role].name]
            rows = d["grid_rows"][np.searchsorted(d["grid"], ks)]
            images[cam] = np.load(cache / f"{chosen[role].key}.npy", mmap_mode="r")[rows]
        writer.add_episode(times, images, keypoints.pos, keypoints.quat, widths, joint_pos,
                           source=f"{session.path}#{episode.index}")
        motion_name = f"episode_{episode.index:04d}.npz"
        shutil.copyfile(stem.parent / (stem.name + "-motion.npz"), motions / motion_name)
        plot_name = f"episode_{episode.index:04d}.png"
        shutil.copyfile(stem.parent / (stem.name + ".png"), report_dir / plot_name)
        result.kept.append({**entry, "steps": len(ks), "seconds": float(times[-1] - times[0]),
                            "motion": motion_name, "plot": plot_name, **summary})
    result.rejected.sort(key=lambda e: e["episode"])
    for v in result.videos:
        png = cache / f"{v.key}-sync.png"
        if png.exists():
            shutil.copyfile(png, report_dir / f"sync_{Path(v.name).stem}.png")
    report = {"schema": SCHEMA, "session": str(session.path),
              "videos": [asdict(v) for v in result.videos], "kept": result.kept,
              "rejected": result.rejected,
              "reach_threshold_m": FeasibilityConfig().max_position_error}
    (report_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    _write_html(report_dir / "index.html", report)
    manifest.write_text(json.dumps({"key": run_key, "kept": result.kept,
                                    "rejected": result.rejected}) + "\n")


def _write_html(path: Path, report: dict) -> None:
    import html

    def num(value: float | None, fmt: str) -> str:
        return "" if value is None else format(value, fmt)

    videos = "".join(
        f"<tr><td>{html.escape(v['name'])}</td><td>{v['role']}</td>"
        f"<td>{num(v['offset_s'], '+.4f')}</td><td>{num(v['drift_ppm'], '+.1f')}</td>"
        f"<td>{num(v['confidence'], '.2f')}</td>"
        f"<td>{num(v['valid_width_fraction'] and 100 * v['valid_width_fraction'], '.0f')}</td>"
        f"<td>{html.escape(v['error'] or 'ok')}</td></tr>" for v in report["videos"])
    episodes = "".join(
        f"<tr><td>{e['episode']}</td><td>{html.escape(e['label'])}</td><td>kept</td>"
        f"<td>{e['seconds']:.1f} s, {e['steps']} steps, feasible "
        f"{100 * e['feasible_fraction']:.0f}%, mean IK residual "
        f"{e['mean_position_error_mm']:.0f} mm; {html.escape(', '.join(e['videos'].values()))}"
        f"</td></tr>" for e in report["kept"])
    episodes += "".join(
        f"<tr><td>{e['episode']}</td><td>{html.escape(e['label'])}</td><td><b>rejected</b></td>"
        f"<td>{html.escape(e['reason'])}</td></tr>" for e in report["rejected"])
    sync_plots = "".join(
        f"<h3>{html.escape(v['name'])}</h3><img src=\"sync_{html.escape(Path(v['name']).stem)}"
        f".png\" width=800>" for v in report["videos"] if v["error"] is None)
    episode_plots = "".join(
        f"<h3>episode {e['episode']} {html.escape(e['label'])}</h3>"
        f"<img src=\"{e['plot']}\" width=800>" for e in report["kept"])
    style = ("<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:3px 8px}</style>")
    path.write_text(
        f"<!doctype html><meta charset=utf-8><title>humi process report</title>{style}"
        f"<h1>humi process: {html.escape(report['session'])}</h1>"
        f"<p>{len(report['kept'])} episode(s) kept, {len(report['rejected'])} rejected.</p>"
        "<h2>Episodes</h2><table><tr><th>episode</th><th>label</th><th></th><th>details</th>"
        f"</tr>{episodes}</table>"
        "<h2>Videos</h2><table><tr><th>video</th><th>gripper</th><th>offset (s)</th>"
        "<th>drift (ppm)</th><th>sync confidence</th><th>widths valid (%)</th><th>status</th>"
        f"</tr>{videos}</table>"
        f"<h2>Episode plots</h2>{episode_plots}<h2>Sync</h2>{sync_plots}\n")
