r"""humi's processed dataset as the public HuMI pipeline's ``final_data``: what its
``processing_pipeline/generate_final.py`` (``_process_episode``) writes for the same
demonstration, field by field, and its openpi conversion reads: ``humi export openhlm
DATASET_DIR --out DIR``.

``DIR/episode_NNNN/`` (from 0, in the dataset's order):

* ``videos/wrist_rgb_left.mp4``, ``videos/wrist_rgb_right.mp4``: the two wrist cameras
  (the dataset's pinhole view, 224 × 224 by default, as theirs: fisheye rectified to 90°),
  OpenCV ``mp4v``;
* ``data.json``: ``info`` (date; ``wrist_image`` height, width, fps; ``video`` format, codec,
  fps and per camera height, width, channels, frames, path), ``text`` (``goal`` and ``desc``:
  the episode's prompt), ``data``: one entry a step, ``idx``, per camera ``{video_path,
  frame_index}``, ``state_body``, ``action_body``, ``state_hand_*``, ``action_hand_*``.

**Rate.** Theirs is half the GoPro's frame rate (``downsample_stride=2`` of 60 fps: 30 Hz),
and their converter takes 30 fps as given. The steps are
:math:`t_k = t_0 + k / f` (:math:`f` = ``--fps``, 30) over the episode. The body comes from
the episode's motion file (``DATASET_DIR/motions``, the IK at 50 Hz): joints linear, pelvis
slerp. Widths are the dataset's, linear. Each image is the dataset's latest frame at or
before :math:`t_k` (a 20 Hz dataset repeats every second frame; ``humi process --fps 30``
gives every step its own frame).

**Values** (their ``_process_episode``):

* ``state_body`` = [root roll, root pitch, root yaw rate, the 29 joint angles]: roll, pitch,
  yaw are scipy's extrinsic ``xyz`` angles of the pelvis orientation **the IK realised** (their
  root ``tcp_pose``), the yaw rate ``np.gradient(yaw, t, edge_order=1)`` of the yaw as it
  comes, **not unwrapped** (theirs: a ±π crossing gives a spike there too);
* ``state_hand_*`` = :math:`\mathrm{clip}(w / (w_{max} - w_{min}), 0, 1)`, with the gripper's
  calibrated width range (their ``gripper_range.json``; humi's: the range of the camera's
  calibrated widths, ``width_range`` in the episode's metadata). A dataset without it is
  refused, as theirs refuses a missing ``gripper_range.json``;
* ``action_body`` = ``state_body`` ``delay`` s later; ``action_hand_*`` = 1.0 where the hand
  fraction then exceeds ``hand_threshold`` (0.7), else 0.0; ``delay`` is
  ``round(delay · f)`` steps, and the last that many steps have no action and are not
  written (their ``teleop_delay_sec``).

The wrist-yaw joints are written as humi's IK holds them (0: humi's G1 drives the gripper
with that motor), where theirs is their IK's wrist angle (docs/formats.md).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np

from humi.errors import ConfigError, InputError, OutputError
from humi.interop.config import OpenHLMExportConfig

CAMERAS = {"wrist_rgb_left": "camera0_rgb", "wrist_rgb_right": "camera1_rgb"}
"""Their camera name to humi's (camera0 is the left gripper's)."""
CODEC = "mp4v"
HANDS = {"left": "left_gripper", "right": "right_gripper"}
"""Their hand name to humi's gripper role."""


@dataclass(frozen=True)
class Steps:
    """One episode at the export's rate."""

    times: np.ndarray
    """(N,) Unix seconds."""
    joint_pos: np.ndarray
    """(N, 29) the IK's joints."""
    pelvis_quat: np.ndarray
    """(N, 4) wxyz, the IK's pelvis."""
    widths: dict[str, np.ndarray]
    """Per hand, (N,) metres."""
    frames: np.ndarray
    """(N,) index of each step's image in the episode's dataset frames."""


def export_openhlm(dataset: str | Path, out: str | Path,
                   config: OpenHLMExportConfig | None = None, progress: bool = True) -> dict:
    """Every episode of a ``humi process`` dataset (its folder or ``highlevel.zarr``) into
    ``out``, a new folder. Everything is checked and computed before a file is written; the
    folder is written beside ``out`` and renamed, so a failure leaves nothing."""
    from tqdm import tqdm

    from humi.datasets import HighLevelDataset

    config = config or OpenHLMExportConfig()
    zarr_path, motions = dataset_paths(Path(dataset))
    data = HighLevelDataset(zarr_path)
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise OutputError(f"{out} exists and is not an empty folder: the export writes a new "
                        "final_data folder; choose another --out")
    episodes = [checked_episode(data, e, motions, config) for e in range(data.num_episodes)]
    staging = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        written = [_write_episode(data, e, steps, staging / f"episode_{e:04d}", config)
                   for e, steps in tqdm(list(enumerate(episodes)), desc="export openhlm",
                                        unit="episode", disable=not progress)]
        if out.exists():
            out.rmdir()
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return {"out": str(out), "fps": config.fps, "dataset_fps": data.fps,
            "episodes": written}


def episode_origin(data, e: int) -> dict:
    """Where episode ``e`` of a dataset came from: its ``source`` (``SESSION#N``) and, in a
    dataset of several sessions, the ``session`` and ``session_episode``."""
    info = data.episode_info(e)
    origin = {"source": str(data.group.attrs["sources"][e])}
    origin.update({k: info[k] for k in ("session", "session_episode") if k in info})
    return origin


def dataset_paths(path: Path) -> tuple[Path, Path]:
    """The zarr and the motion folder of a processed dataset (its folder or its zarr)."""
    if (path / "highlevel.zarr").exists():
        path = path / "highlevel.zarr"
    motions = path.parent / "motions"
    if not motions.is_dir():
        raise InputError(f"{path}: no motions folder beside it ({motions}); the export takes "
                        "the body from the IK's motion files: give the folder humi process "
                        "wrote")
    return path, motions


def checked_episode(data, e: int, motions: Path, config: OpenHLMExportConfig) -> Steps:
    """Episode ``e`` resampled, after checking what the export needs."""
    from humi.datasets.motion import Motion

    info = data.episode_info(e)
    ranges = info.get("width_range")
    missing = [role for role in HANDS.values() if not (ranges or {}).get(role)]
    if missing:
        raise InputError(
            f"episode {e}: no gripper calibration for {', '.join(missing)} (the widths are "
            "raw tag separations): their generate_final.py needs each gripper's calibrated "
            "range, so neither writes final_data without it; process the session with "
            "gripper calibration on (a dataset from before humi recorded width_range: rerun "
            "humi process, its cache makes this quick)")
    source = str(data.group.attrs["sources"][e])
    index = source.rpartition("#")[2]
    motion_path = (motions / info["motion"] if info.get("motion") else  # older: by number
                   motions / f"episode_{int(index):04d}.npz" if index.isdigit() else None)
    if motion_path is None or not motion_path.exists():
        raise InputError(f"episode {e} ({source}): its motion file {motion_path} is missing")
    motion = Motion.load(motion_path)
    steps = resample_episode(data.episode(e, "timestamp"), motion.time, motion.joint_pos,
                             motion.body_quat_w[:, 0],
                             {hand: data.episode(e, f"{role}_width")[:, 0]
                              for hand, role in HANDS.items()}, config.fps)
    delay_steps = round(max(0.0, config.delay) * config.fps)
    if len(steps.times) <= delay_steps:
        raise ConfigError(f"episode {e}: {len(steps.times)} steps at {config.fps:g} Hz, not "
                        f"more than the {config.delay:g} s delay; lower --delay")
    return Steps(steps.times, steps.joint_pos, steps.pelvis_quat,
                 {hand: _hand_fraction(w, ranges[HANDS[hand]])
                  for hand, w in steps.widths.items()}, steps.frames)


def resample_episode(times: np.ndarray, motion_time: np.ndarray, joint_pos: np.ndarray,
                     pelvis_quat: np.ndarray, widths: dict[str, np.ndarray], fps: float
                     ) -> Steps:
    """The episode at ``fps`` from its start: :math:`t_k = t_0 + k / f` while both the
    dataset (``times``, Unix s) and the motion (``motion_time``, s from :math:`t_0`) cover
    it; joints linear, pelvis slerp, widths linear, images the latest at or before."""
    from humi.geometry import interpolate_poses

    t0 = float(times[0])
    end = min(float(times[-1]) - t0, float(motion_time[-1]))
    rel = np.arange(int(np.floor(end * fps + 1e-6)) + 1) / fps
    joints = np.stack([np.interp(rel, motion_time, joint_pos[:, j])
                       for j in range(joint_pos.shape[1])], axis=1)
    _, quat, _ = interpolate_poses(motion_time, np.zeros((len(motion_time), 3)), pelvis_quat,
                                   np.ones(len(motion_time), bool), rel, max_gap=np.inf)
    at = t0 + rel
    frames = np.clip(np.searchsorted(times, at + 1e-6, side="right") - 1, 0, len(times) - 1)
    return Steps(at, joints, quat, {hand: np.interp(at, times, w) for hand, w in widths.items()},
                 frames)


def _hand_fraction(widths: np.ndarray, width_range: list[float]) -> np.ndarray:
    """Their ``clip(width / (max_width - min_width), 0, 1)``."""
    low, high = float(width_range[0]), float(width_range[1])
    if not high > low:
        raise InputError(f"gripper width range {width_range}: max must exceed min")
    return np.clip(widths / (high - low), 0.0, 1.0)


def body_state(timestamps: np.ndarray, pelvis_quat: np.ndarray, joint_pos: np.ndarray
               ) -> np.ndarray:
    """``(T, 32)``: root roll, pitch (extrinsic xyz), yaw rate (the yaw as it comes, not
    unwrapped, as theirs), then the 29 joints."""
    from scipy.spatial.transform import Rotation

    from humi.geometry import wxyz_to_xyzw

    rpy = Rotation.from_quat(wxyz_to_xyzw(pelvis_quat)).as_euler("xyz")
    yaw_rate = (np.gradient(rpy[:, 2], timestamps, edge_order=1) if len(timestamps) >= 2
                else np.zeros(len(timestamps)))
    return np.concatenate([rpy[:, :2], yaw_rate[:, None], joint_pos], axis=1)


@dataclass(frozen=True)
class Rows:
    """One episode's ``data`` entries, as arrays: step :math:`k`'s state and the action
    ``delay`` later (the last ``round(delay f)`` steps have no action and are dropped)."""

    state_body: np.ndarray
    """(N, 32) root roll, pitch, yaw rate, then the 29 joints."""
    action_body: np.ndarray
    """(N, 32) ``state_body`` ``delay`` later."""
    state_hand: dict[str, np.ndarray]
    """Per hand, (N,) the opening fraction."""
    action_hand: dict[str, np.ndarray]
    """Per hand, (N,) 1.0 where the fraction ``delay`` later exceeds the threshold."""
    frames: np.ndarray
    """(N,) each step's image, an index into the episode's dataset frames."""


def episode_rows(steps: Steps, config: OpenHLMExportConfig) -> Rows:
    """What their ``_process_episode`` writes for ``steps`` (its ``teleop_delay_sec``,
    ``hand_action_threshold``)."""
    delay_steps = round(max(0.0, config.delay) * config.fps)
    count = len(steps.times) - delay_steps
    body = body_state(steps.times, steps.pelvis_quat, steps.joint_pos)
    later = np.arange(count) + delay_steps
    return Rows(body[:count], body[later],
                {hand: w[:count] for hand, w in steps.widths.items()},
                {hand: (w[later] > config.hand_threshold).astype(np.float64)
                 for hand, w in steps.widths.items()},
                steps.frames[:count])


def _write_episode(data, e: int, steps: Steps, directory: Path,
                   config: OpenHLMExportConfig) -> dict:
    fps = config.fps
    rows = episode_rows(steps, config)
    count = len(rows.frames)
    (directory / "videos").mkdir(parents=True)
    size = None
    for name, key in CAMERAS.items():
        frames = data.episode(e, key)
        size = frames.shape[1:3]
        _write_video(directory / "videos" / f"{name}.mp4", frames, rows.frames, fps)
    prompt = data.prompt(e)
    cameras = {name: {"height": int(size[0]), "width": int(size[1]), "channels": 3,
                      "frames": count, "path": f"videos/{name}.mp4"} for name in CAMERAS}
    entries = []
    for k in range(count):
        entries.append({
            "idx": k,
            **{name: {"video_path": f"videos/{name}.mp4", "frame_index": k}
               for name in CAMERAS},
            "state_body": rows.state_body[k].tolist(),
            "action_body": rows.action_body[k].tolist(),
            **{f"state_hand_{hand}": float(rows.state_hand[hand][k]) for hand in HANDS},
            **{f"action_hand_{hand}": float(rows.action_hand[hand][k]) for hand in HANDS}})
    document = {
        "info": {"date": date.today().isoformat(),
                 "wrist_image": {"height": int(size[0]), "width": int(size[1]),
                                 "fps": round(fps)},
                 "video": {"format": "mp4", "codec": CODEC, "fps": round(fps),
                           "cameras": cameras}},
        "text": {"goal": prompt, "desc": prompt},
        "data": entries}
    (directory / "data.json").write_text(json.dumps(document, indent=2) + "\n")
    info = data.episode_info(e)
    return {"episode": directory.name, "frames": count, "prompt": prompt,
            **episode_origin(data, e), "label": info.get("label", ""),
            "seconds": count / fps,
            "repeated_images": int(count - len(np.unique(rows.frames)))}


def _write_video(path: Path, rgb: np.ndarray, rows: np.ndarray, fps: float) -> None:
    """``rgb[rows]`` (the dataset's frames, by index: a frame may repeat) as ``mp4v``."""
    import cv2

    height, width = rgb.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*CODEC), max(fps, 1.0),
                             (int(width), int(height)))
    if not writer.isOpened():
        raise OutputError(f"{path}: OpenCV cannot write {CODEC} video here")
    try:
        for row in rows:
            writer.write(cv2.cvtColor(np.ascontiguousarray(rgb[int(row)]), cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
