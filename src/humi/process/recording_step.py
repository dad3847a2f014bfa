"""One recording's work (a worker process): GPMF telemetry of its chapters joined on one
clock, the gyro-to-tracker sync, then one decode per chapter that measures the raw finger-tag
separation in every frame and keeps the frames the dataset needs. Results are cached under
``DATASET/cache`` keyed by the files' sizes and modification times, the tracker stream, the
episode marks and the settings; a failure is cached too, with its reason."""

from __future__ import annotations

import json
import os
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from humi.camera import PinholeView
from humi.capture.session import Session, VideoRecording
from humi.errors import HumiError, InputError
from humi.io import load_npz, save_npz_atomic
from humi.process.config import ProcessConfig
from humi.process.episode_plan import episode_grid
from humi.process.gripper_layout import GripperLayout
from humi.process.results import SCHEMA, ProcessResult, RecordingResult, digest, stream_digest


@dataclass(frozen=True)
class RecordingTask:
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



def recording_step(task: RecordingTask) -> RecordingResult:
    """Telemetry, sync, raw widths and thumbnails of one recording (a worker process). A
    recording that fails keeps its reason (``error``) and is cached with it."""
    from humi.process.plots import plot_sync

    r = task.recording
    out = RecordingResult(r.name, r.role, r.camera, list(r.chapters), r.role_source)
    t_time, t_quat, t_valid = task.tracker
    arrays: dict[str, np.ndarray] = {}
    try:
        if not len(t_time):
            raise InputError(f"no {r.role} tracker stream in the session")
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



def _sync_recording(task: RecordingTask, out: RecordingResult):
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
        raise InputError(outside)
    sync = synchronize(tel.gyro.time, tel.gyro.data, t_time, t_quat, t_valid, prior=prior)
    return parts, tel, chapter_starts, sync



def _raw_widths(task: RecordingTask, parts: list, frames: np.ndarray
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
            raise InputError(f"{path.name}: {len(widths.time)} frames decoded, the container "
                            f"lists {counts[c]} (truncated or corrupt)")
        raw.append(widths.width)
        valid.append(widths.valid)
    raw_width, width_valid = np.concatenate(raw), np.concatenate(valid)
    if not width_valid.any():
        left, right = config.tag_ids
        raise InputError(f"gripper {config.gripper_id}'s finger tags (ids {left}, {right}) "
                        "never seen at the depth gate")
    return raw_width, width_valid



def load_recording(cache: Path) -> RecordingResult | None:
    path = cache.with_suffix(".npz")
    if not path.exists():
        return None
    try:
        info = json.loads(str(load_npz(path, ("info",))["info"]))
        info["span"] = tuple(info["span"]) if info.get("span") else None
        return RecordingResult(**info)
    except (HumiError, json.JSONDecodeError, TypeError):
        return None  # an unreadable or older cache entry is recomputed



def recording_tasks(session: Session, recordings: list[VideoRecording], layout: GripperLayout,
                     config: ProcessConfig, cache: Path, result: ProcessResult
                     ) -> list[RecordingTask]:
    """A task per recording not in the cache (cached ones go straight into ``result``)."""
    grid = episode_grid(session.episodes, config)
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
        key = digest({"schema": SCHEMA, "files": stats, "recording": rec.to_dict(),
                       "tracker": stream_digest(session, rec.role), "marks": marks,
                       "layout": layout.to_dict(), "settings": config.settings()})
        stem = cache / f"{rec.name.replace('/', '_')}-{key}"
        cached = None if config.force else load_recording(stem)
        if cached is not None:
            result.cached_steps += 1
            cached.key = stem.name
            result.recordings.append(cached)
            continue
        s = session.streams.get(rec.role)
        tracker = ((s.time, s.quat, s.valid) if s is not None else
                   (np.zeros(0), np.zeros((0, 4)), np.zeros(0, bool)))
        tasks.append(RecordingTask(rec, files, layout, tracker, grid, config.fps, config.view,
                                    config.camera_utc_offset, stem,
                                    workers if len(recordings) == 1 else 1))
    return tasks



def run_recordings(tasks: list[RecordingTask], pool: Executor, config: ProcessConfig,
                    result: ProcessResult) -> None:
    from tqdm import tqdm

    result.computed_steps = len(tasks)
    futures = {pool.submit(recording_step, t): t for t in tasks}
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
