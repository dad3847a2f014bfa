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
complete, accepted episode is planned in small steps
(:func:`humi.process.episode_plan.plan_episode`): for each gripper the usable recording
covering most of it; the intersection of the marks with those recordings' spans; keypoint
poses (calibrated tracker poses, interpolated); both widths. Then the batch IK at 50 Hz (one
low-level motion file per episode, cached per episode: :mod:`humi.process.episode_ik`). An
episode that cannot be made is rejected with its reason and the rest goes on.

The modules, one job each: :mod:`~humi.process.results` (what a run hands on),
:mod:`~humi.process.recording_step` (the per-recording worker and its cache),
:mod:`~humi.process.gripper_calibration`, :mod:`~humi.process.episode_plan`,
:mod:`~humi.process.episode_ik` and :mod:`~humi.process.dataset_writer` (the staged outputs
and the swap); this module runs them in that order.

**Outputs** are written beside the dataset and swapped in when complete; a run that keeps no
episode never replaces a dataset that has some (unless ``force``). ``DATASET/report/index.html``
(:mod:`humi.process.report`) shows it all.
"""

from __future__ import annotations

import json
import os
import shutil
import time as _time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict
from multiprocessing import get_context
from pathlib import Path

from humi.capture.session import Session, VideoRecording
from humi.errors import ConfigError, InputError, OutputError
from humi.io import load_npz
from humi.process.config import ProcessConfig
from humi.process.dataset_writer import check_output, existing_episodes, swap_in, write_outputs
from humi.process.episode_ik import InlineExecutor, solve_episodes
from humi.process.episode_plan import (
    EpisodeContext,
    Rejection,
    calibration_key,
    plan_episode,
    robot_key,
)
from humi.process.gripper_calibration import gripper_calibrations
from humi.process.gripper_layout import GRIPPER_ROLES, GripperLayout, recorded_layout
from humi.process.recording_step import recording_tasks, run_recordings
from humi.process.results import DATASET_SCHEMA, SCHEMA, ProcessResult, digest, stream_digest
from humi.robot import KEYPOINT_NAMES


def _check_session(session: Session, config: ProcessConfig) -> list[VideoRecording]:
    recordings = session.recordings
    if not recordings:
        raise InputError(f"{session.path}: no videos in the session; add a GoPro card's files "
                        f"with `humi session add-videos {session.path} CARD_DIR`")
    for r in recordings:
        if r.role not in GRIPPER_ROLES:
            raise InputError(f"{session.path}: recording {r.name} has role {r.role!r}; use one "
                            f"of {list(GRIPPER_ROLES)}")
    if session.calibration is None and not config.uncalibrated:
        raise ConfigError(f"{session.path}: no tracker calibration; run `humi calibrate "
                        f"{session.path}` first, or pass --uncalibrated to process the raw "
                        "tracker poses (the dataset then records that it is uncalibrated)")
    return recordings



def process_session(session_path: str | Path, out: str | Path,
                    config: ProcessConfig | None = None,
                    check_owner: bool = True) -> ProcessResult:
    """Process one session into ``out`` (see the module docstring). ``out`` must be missing,
    empty or this session's dataset unless ``config.force``
    (:func:`humi.process.dataset_writer.check_output`; ``check_owner=False``: the caller
    owns ``out``, as a dataset of several sessions owns its parts)."""
    config = config or ProcessConfig()
    config.check()
    started = _time.perf_counter()
    session = Session.open(session_path)
    recordings = _check_session(session, config)
    layout = recorded_layout(session)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder; --out names the dataset folder")
    if out.resolve() == session.path.resolve() or session.path.resolve() in out.resolve(
            ).parents:
        raise OutputError(f"{out}: inside the session; write the dataset elsewhere")
    if check_owner:
        check_output(session, out, config.force)
    cache = out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    result = ProcessResult(tracker_calibrated=session.calibration is not None,
                           skipped_videos=list(session.meta.get("skipped_videos", [])))
    workers = config.workers or os.cpu_count() or 1
    tasks = recording_tasks(session, recordings, layout, config, cache, result)
    pool: Executor = (InlineExecutor() if workers == 1 else
                      ProcessPoolExecutor(workers, mp_context=get_context("spawn")))
    try:
        run_recordings(tasks, pool, config, result)
        _run_episodes(session, out, config, result, layout, pool)
    finally:
        pool.shutdown()
    result.seconds = _time.perf_counter() - started
    return result



def _run_episodes(session: Session, out: Path, config: ProcessConfig, result: ProcessResult,
                  layout: GripperLayout, pool: Executor) -> None:
    from humi.process.report import write_report

    cache = out / "cache"
    trackers = {r: stream_digest(session, r) for r in KEYPOINT_NAMES}
    run_key = digest({"schema": SCHEMA, "dataset": DATASET_SCHEMA,
                       "recordings": [asdict(r) for r in result.recordings],
                       "episodes": [asdict(e) for e in session.episodes],
                       "calibration": calibration_key(session),
                       "trackers": trackers, "settings": config.settings(),
                       "robot": robot_key()})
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
    calibrations = gripper_calibrations(result.recordings, data, layout, config)
    result.gripper_calibrations = list(calibrations.values())
    ctx = EpisodeContext(session, config, result.recordings, data, calibrations, layout, cache,
                   trackers, session.calibration.pelvis_height_scale
                   if session.calibration is not None else 1.0)
    plans = []
    for episode in session.episodes:
        plan = plan_episode(episode, ctx)
        if isinstance(plan, Rejection):
            result.rejected.append({**plan.entry, "reason": plan.reason})
        else:
            plans.append(plan)
    errors = solve_episodes(plans, ctx, pool, result)
    staging = out / f".staging-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    write_outputs(plans, errors, ctx, result, staging)
    write_report(staging / "report", session, result)
    previous = existing_episodes(out)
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
    manifest.write_text(json.dumps({"schema": DATASET_SCHEMA, "key": run_key,
                                    "session": str(session.path),
                                    "session_created": session.meta.get("created"),
                                    "kept": result.kept,
                                    "rejected": result.rejected,
                                    "gripper_calibrations": result.gripper_calibrations})
                        + "\n")
