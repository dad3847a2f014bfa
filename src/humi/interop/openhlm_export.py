r"""humi's high-level dataset as the public HuMI pipeline's ``final_data`` (what its
``processing_pipeline/generate_final.py`` writes and its openpi conversion reads):
``humi export openhlm DATASET_DIR --out DIR``.

``DIR/episode_NNNN/`` (from 0, in the dataset's order):

* ``videos/wrist_rgb_left.mp4``, ``videos/wrist_rgb_right.mp4``: the two wrist cameras
  (already the pinhole view, 224 × 224 by default, as theirs: fisheye rectified to 90°), OpenCV
  ``mp4v`` at the dataset's rate;
* ``data.json``: ``info`` (date; ``wrist_image`` height, width, fps; ``video`` format, codec,
  fps and per camera height, width, channels, frames, path), ``text`` (``goal`` and ``desc``:
  the episode's prompt), ``data``: one entry a step, ``idx``, per camera ``{video_path,
  frame_index}``, ``state_body`` = [root roll, root pitch, root yaw rate, the 29 joint
  angles], ``state_hand_left`` / ``_right`` = the gripper opening over its full opening,
  clipped to [0, 1], ``action_body`` = ``state_body`` ``delay`` seconds later,
  ``action_hand_*`` = 1.0 where the opening then exceeds ``hand_threshold``, else 0.0; the
  last ``delay`` seconds have no action and are not written (their ``teleop_delay_sec``).

Their root is the waist tracker's pose; humi exports its calibrated pelvis (the same body,
without the tracker's mount tilt). Roll and pitch are scipy's extrinsic ``xyz`` angles of
that orientation, the yaw rate the time derivative of its yaw, as there.
"""

from __future__ import annotations

import json
from datetime import date
from pathlib import Path

import numpy as np

from humi.errors import HumiError
from humi.interop.config import OpenHLMExportConfig
from humi.robot import GRIPPER_MAX_WIDTH_M

CAMERAS = {"wrist_rgb_left": "camera0_rgb", "wrist_rgb_right": "camera1_rgb"}
"""Their camera name to humi's (camera0 is the left gripper's)."""
CODEC = "mp4v"


def export_openhlm(dataset: str | Path, out: str | Path,
                   config: OpenHLMExportConfig | None = None, progress: bool = True) -> dict:
    """Every episode of a ``humi process`` dataset (its folder or ``highlevel.zarr``)."""
    from tqdm import tqdm

    from humi.datasets import HighLevelDataset

    config = config or OpenHLMExportConfig()
    full_opening = config.full_opening or GRIPPER_MAX_WIDTH_M

    path = Path(dataset)
    if (path / "highlevel.zarr").exists():
        path = path / "highlevel.zarr"
    data = HighLevelDataset(path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for e in tqdm(range(data.num_episodes), desc="export openhlm", unit="episode",
                  disable=not progress):
        written.append(_episode(data, e, out / f"episode_{e:04d}", config.delay,
                                config.hand_threshold, full_opening))
    return {"out": str(out), "episodes": written}


def body_state(timestamps: np.ndarray, pelvis_quat: np.ndarray, joint_pos: np.ndarray
               ) -> np.ndarray:
    """``(T, 32)``: root roll, pitch (extrinsic xyz), yaw rate, then the 29 joints."""
    from scipy.spatial.transform import Rotation

    from humi.geometry import wxyz_to_xyzw

    rpy = Rotation.from_quat(wxyz_to_xyzw(pelvis_quat)).as_euler("xyz")
    yaw = np.unwrap(rpy[:, 2])
    yaw_rate = (np.gradient(yaw, timestamps, edge_order=1) if len(timestamps) >= 2
                else np.zeros_like(yaw))
    return np.concatenate([rpy[:, :2], yaw_rate[:, None], joint_pos], axis=1)


def _episode(data, e: int, directory: Path, delay: float, hand_threshold: float,
             full_opening: float) -> dict:
    t = data.episode(e, "timestamp")
    fps = float(data.fps)
    delay_steps = round(max(0.0, delay) * fps)
    count = max(0, len(t) - delay_steps)
    if count == 0:
        raise HumiError(f"episode {e}: {len(t)} steps, not more than the {delay} s delay")
    body = body_state(t, data.episode(e, "pelvis_quat"), data.episode(e, "joint_pos"))
    hands = {side: np.clip(data.episode(e, f"{side}_gripper_width")[:, 0] / full_opening,
                           0.0, 1.0) for side in ("left", "right")}
    (directory / "videos").mkdir(parents=True, exist_ok=True)
    size = None
    for name, key in CAMERAS.items():
        frames = data.episode(e, key)[:count]
        size = frames.shape[1:3]
        _write_video(directory / "videos" / f"{name}.mp4", frames, fps)
    prompt = data.prompt(e)
    cameras = {name: {"height": int(size[0]), "width": int(size[1]), "channels": 3,
                      "frames": count, "path": f"videos/{name}.mp4"} for name in CAMERAS}
    entries = []
    for k in range(count):
        a = k + delay_steps
        entries.append({
            "idx": k,
            **{name: {"video_path": f"videos/{name}.mp4", "frame_index": k}
               for name in CAMERAS},
            "state_body": body[k].tolist(), "action_body": body[a].tolist(),
            "state_hand_left": float(hands["left"][k]),
            "state_hand_right": float(hands["right"][k]),
            "action_hand_left": float(hands["left"][a] > hand_threshold),
            "action_hand_right": float(hands["right"][a] > hand_threshold)})
    document = {
        "info": {"date": date.today().isoformat(),
                 "wrist_image": {"height": int(size[0]), "width": int(size[1]),
                                 "fps": round(fps)},
                 "video": {"format": "mp4", "codec": CODEC, "fps": round(fps),
                           "cameras": cameras}},
        "text": {"goal": prompt, "desc": prompt},
        "data": entries}
    (directory / "data.json").write_text(json.dumps(document, indent=2) + "\n")
    return {"episode": directory.name, "frames": count, "prompt": prompt}


def _write_video(path: Path, rgb: np.ndarray, fps: float) -> None:
    import cv2

    height, width = rgb.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*CODEC), max(fps, 1.0),
                             (int(width), int(height)))
    if not writer.isOpened():
        raise HumiError(f"{path}: OpenCV cannot write {CODEC} video here")
    try:
        for frame in rgb:
            writer.write(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
