r"""humi's high-level dataset as a LeRobot v3 dataset, written by lerobot's own
``LeRobotDataset`` writer: ``humi export lerobot DATASET_DIR --out DIR``.

One LeRobot frame per step of the zarr (its rate, 20 Hz), one episode per episode, the
episode's prompt as its task. Features (every vector's ``names`` list its entries):

* ``observation.images.left_wrist``, ``observation.images.right_wrist``: the two wrist
  cameras (``camera0_rgb`` is the left gripper's), already the policy's pinhole view, as
  videos (lerobot's default encoder);
* ``observation.state`` (float32, 66): the 29 joint angles (MJCF order), the two gripper
  openings (m), and the five keypoint poses, position (m) then wxyz quaternion, in the
  world frame of the session and the robot's keypoint convention (docs/formats.md);
* ``action`` (float32, :math:`7 K + 2`): what the high level learns to predict for the next
  step, the pose of each of its :math:`K` keypoints (``--keypoints``, the paper's
  ``ee_pelvis`` by default) and the two openings, at step :math:`t + 1` (the last step of
  an episode repeats itself, as humi's own window reader pads). A LeRobot policy's chunk
  of ``action`` from step :math:`t` is then humi's chunk, before humi expresses it
  relative to the chunk's reference (:mod:`humi.highlevel.actions`).

Nothing touches the network: the hub is switched off (``HF_HUB_OFFLINE``) before lerobot
loads, and nothing is pushed. The dataset is written beside ``DIR`` and moved there when
complete.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from humi.errors import HumiError
from humi.interop.config import LeRobotExportConfig
from humi.robot import INTERFACES, KEYPOINT_NAMES, SIGHTED_KEYPOINTS

CAMERAS = {"observation.images.left_wrist": "camera0_rgb",
           "observation.images.right_wrist": "camera1_rgb"}
"""LeRobot's image feature to humi's camera array."""
POSE_NAMES = ("x", "y", "z", "qw", "qx", "qy", "qz")
ROBOT_TYPE = "unitree_g1"


def state_names(joint_names: list[str]) -> list[str]:
    """``observation.state``'s entries."""
    return [*joint_names, *(f"{g}_width" for g in SIGHTED_KEYPOINTS),
            *(f"{k}.{c}" for k in KEYPOINT_NAMES for c in POSE_NAMES)]


def action_names(keypoints: tuple[str, ...]) -> list[str]:
    """``action``'s entries."""
    return [*(f"{k}.{c}" for k in keypoints for c in POSE_NAMES),
            *(f"{g}_width" for g in SIGHTED_KEYPOINTS)]


def features(joint_names: list[str], keypoints: tuple[str, ...], image_shape: tuple[int, ...]
             ) -> dict:
    """The LeRobot feature specification."""
    video = {"dtype": "video", "shape": tuple(int(s) for s in image_shape),
             "names": ["height", "width", "channels"]}
    state, action = state_names(joint_names), action_names(keypoints)
    return {**{name: dict(video) for name in CAMERAS},
            "observation.state": {"dtype": "float32", "shape": (len(state),), "names": state},
            "action": {"dtype": "float32", "shape": (len(action),), "names": action}}


def export_lerobot(dataset: str | Path, out: str | Path,
                   config: LeRobotExportConfig | None = None, progress: bool = True) -> dict:
    """Every episode of a ``humi process`` dataset (its folder or ``highlevel.zarr``) into a
    new LeRobot dataset at ``out``; returns what was written."""
    from tqdm import tqdm

    from humi.datasets import HighLevelDataset

    config = config or LeRobotExportConfig()
    repo_id, interface = config.repo_id, config.keypoints

    if interface not in INTERFACES:
        raise HumiError(f"unknown keypoints {interface!r}; use one of {sorted(INTERFACES)}")
    keypoints = INTERFACES[interface]
    path = Path(dataset)
    if (path / "highlevel.zarr").exists():
        path = path / "highlevel.zarr"
    data = HighLevelDataset(path)
    fps = float(data.fps)
    if abs(fps - round(fps)) > 1e-9 or fps < 1:
        raise HumiError(f"{path}: {fps} Hz; a LeRobot dataset needs a whole number of frames "
                        "per second")
    joint_names = list(data.group.attrs["joint_names"])
    image_shape = data.group[f"data/{CAMERAS['observation.images.left_wrist']}"].shape[1:]
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise HumiError(f"{out}: not empty; a LeRobot dataset needs a new folder")
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    writer = _create(repo_id, round(fps), features(joint_names, keypoints, image_shape),
                     partial)
    written = []
    try:
        for e in tqdm(range(data.num_episodes), desc="export lerobot", unit="episode",
                      disable=not progress):
            written.append(_episode(writer, data, e, joint_names, keypoints))
        writer.finalize()
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if out.exists():
        out.rmdir()
    partial.rename(out)
    return {"out": str(out), "repo_id": repo_id, "fps": round(fps), "interface": interface,
            "episodes": written}


def _create(repo_id: str, fps: int, spec: dict, root: Path):
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # before huggingface_hub reads it
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ModuleNotFoundError as exc:
        raise HumiError(f"humi export lerobot needs the lerobot package ({exc}): pip install "
                        "'humi[lerobot]' (Python 3.12 or newer)") from None
    return LeRobotDataset.create(repo_id, fps=fps, features=spec, root=root,
                                 robot_type=ROBOT_TYPE, use_videos=True)


def _episode(writer, data, e: int, joint_names: list[str], keypoints: tuple[str, ...]
             ) -> dict:
    steps = len(data.episode(e, "timestamp"))
    if steps == 0:
        raise HumiError(f"episode {e} has no steps")
    widths = np.concatenate([data.episode(e, f"{g}_width") for g in SIGHTED_KEYPOINTS], 1)
    poses = {k: np.concatenate([data.episode(e, f"{k}_pos"), data.episode(e, f"{k}_quat")], 1)
             for k in KEYPOINT_NAMES}
    state = np.concatenate([data.episode(e, "joint_pos"), widths,
                            *(poses[k] for k in KEYPOINT_NAMES)], 1).astype(np.float32)
    target = np.concatenate([*(poses[k] for k in keypoints), widths], 1).astype(np.float32)
    action = target[np.minimum(np.arange(steps) + 1, steps - 1)]
    images = {name: data.episode(e, key) for name, key in CAMERAS.items()}
    prompt = data.prompt(e)
    if not prompt:
        raise HumiError(f"episode {e} has no prompt; LeRobot needs a task per frame")
    for t in range(steps):
        writer.add_frame({**{name: images[name][t] for name in CAMERAS},
                          "observation.state": state[t], "action": action[t], "task": prompt})
    writer.save_episode()
    return {"episode": e, "frames": steps, "task": prompt}
