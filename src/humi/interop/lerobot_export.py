r"""humi's high-level dataset as a LeRobot v3 dataset, written by lerobot's own
``LeRobotDataset`` writer: ``humi export lerobot DATASET_DIR --out DIR [--layout L]``.

Two layouts. ``--layout openhlm`` is the public HuMI pipeline's, for co-training with their
data (:mod:`humi.interop.openpi_layout`: 34-D ``state`` and ``actions``, 30 fps). The default,
``--layout humi``, is described here.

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

import contextlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from humi.errors import InputError, MissingDependencyError, UnknownNameError
from humi.interop.config import LeRobotExportConfig
from humi.interop.openhlm_export import episode_origin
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
    new LeRobot dataset at ``out``, in ``config.layout``; returns what was written.
    Everything is checked before lerobot writes a frame."""
    from tqdm import tqdm

    config = config or LeRobotExportConfig()
    if config.layout == "openhlm":
        fps, spec, episodes = _openhlm_plan(Path(dataset))
    elif config.layout == "humi":
        fps, spec, episodes = _humi_plan(Path(dataset), config.interface)
    else:
        raise UnknownNameError("layout", config.layout, ("humi", "openhlm"))
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise InputError(f"{out}: not empty; a LeRobot dataset needs a new folder")
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    writer = _create(config.repo_id, fps, spec, partial)
    written = []
    try:
        for episode in tqdm(episodes, desc="export lerobot", unit="episode",
                            disable=not progress):
            written.append(episode(writer))
        writer.finalize()
        _remove_empty_folders(partial)
        # Where each episode came from (a dataset of several sessions: session and episode
        # there), beside LeRobot's own metadata.
        (partial / "meta" / "humi_episodes.jsonl").write_text("".join(
            json.dumps({"episode_index": i, **w["origin"]}) + "\n" for i, w in enumerate(written)))
    except BaseException:
        # lerobot flushes its metadata when the writer is collected (its __del__): finish it
        # first, so that nothing is written into the folder after it is gone.
        with contextlib.suppress(Exception):
            writer.finalize()
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if out.exists():
        out.rmdir()
    partial.rename(out)
    return {"out": str(out), "repo_id": config.repo_id, "fps": fps, "layout": config.layout,
            "interface": config.interface if config.layout == "humi" else None,
            "episodes": written}


def _humi_plan(path: Path, interface: str) -> tuple[int, dict, list]:
    """humi's layout: the rate, the features and one writer call per episode."""
    from functools import partial

    from humi.datasets import HighLevelDataset

    if interface not in INTERFACES:
        raise UnknownNameError("keypoints", interface, sorted(INTERFACES))
    keypoints = INTERFACES[interface]
    if (path / "highlevel.zarr").exists():
        path = path / "highlevel.zarr"
    data = HighLevelDataset(path)
    fps = float(data.fps)
    if abs(fps - round(fps)) > 1e-9 or fps < 1:
        raise InputError(f"{path}: {fps} Hz; a LeRobot dataset needs a whole number of frames "
                        "per second")
    joint_names = list(data.group.attrs["joint_names"])
    image_shape = data.group[f"data/{CAMERAS['observation.images.left_wrist']}"].shape[1:]
    for e in range(data.num_episodes):
        if not data.prompt(e):
            raise InputError(f"episode {e} has no prompt; LeRobot needs a task per frame")
    return (round(fps), features(joint_names, keypoints, image_shape),
            [partial(_episode, data=data, e=e, joint_names=joint_names, keypoints=keypoints)
             for e in range(data.num_episodes)])


def _openhlm_plan(path: Path) -> tuple[int, dict, list]:
    """The public pipeline's openpi layout (:mod:`humi.interop.openpi_layout`), from the
    values ``humi export openhlm`` writes; every episode resampled and checked first."""
    from functools import partial

    from humi.datasets import HighLevelDataset
    from humi.interop import openpi_layout
    from humi.interop.config import OpenHLMExportConfig
    from humi.interop.openhlm_export import checked_episode, dataset_paths, episode_rows

    config = OpenHLMExportConfig()
    zarr_path, motions = dataset_paths(path)
    data = HighLevelDataset(zarr_path)
    rows = [episode_rows(checked_episode(data, e, motions, config), config)
            for e in range(data.num_episodes)]
    for e in range(data.num_episodes):
        if not data.prompt(e):
            raise InputError(f"episode {e} has no prompt; LeRobot needs a task per frame")
    return (round(config.fps), openpi_layout.features(),
            [partial(_openhlm_episode, data=data, e=e, rows=r) for e, r in enumerate(rows)])


def _openhlm_episode(writer, data, e: int, rows) -> dict:
    from humi.interop.openpi_layout import (
        HEAD_IMAGE,
        IMAGE_SIZE,
        WRIST_IMAGES,
        resize_with_pad,
        state_and_actions,
    )

    state, actions = state_and_actions(rows)
    images = {name: data.episode(e, key) for name, key in WRIST_IMAGES.items()}
    black = np.zeros((*IMAGE_SIZE, 3), np.uint8)
    prompt = data.prompt(e)
    for k, row in enumerate(rows.frames):
        writer.add_frame({HEAD_IMAGE: black,
                          **{name: resize_with_pad(images[name][int(row)])
                             for name in WRIST_IMAGES},
                          "state": state[k], "actions": actions[k], "task": prompt})
    writer.save_episode()
    return {"episode": e, "frames": len(rows.frames), "task": prompt,
            "origin": episode_origin(data, e)}


def _create(repo_id: str, fps: int, spec: dict, root: Path):
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # before huggingface_hub reads it
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ModuleNotFoundError as exc:
        raise MissingDependencyError(f"humi export lerobot needs the lerobot package ({exc}): "
                                     "pip install 'humi[lerobot]' (Python 3.12 or newer)"
                                     ) from None
    return LeRobotDataset.create(repo_id, fps=fps, features=spec, root=root,
                                 robot_type=ROBOT_TYPE, use_videos=True)


def _remove_empty_folders(root: Path) -> None:
    """lerobot's writer leaves its staging folders (``images/``) behind, empty."""
    for folder in sorted((p for p in root.rglob("*") if p.is_dir()), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()


def _episode(writer, data, e: int, joint_names: list[str], keypoints: tuple[str, ...]
             ) -> dict:
    """humi's layout: episode ``e``'s frames."""
    steps = len(data.episode(e, "timestamp"))
    if steps == 0:
        raise InputError(f"episode {e} has no steps")
    widths = np.concatenate([data.episode(e, f"{g}_width") for g in SIGHTED_KEYPOINTS], 1)
    poses = {k: np.concatenate([data.episode(e, f"{k}_pos"), data.episode(e, f"{k}_quat")], 1)
             for k in KEYPOINT_NAMES}
    state = np.concatenate([data.episode(e, "joint_pos"), widths,
                            *(poses[k] for k in KEYPOINT_NAMES)], 1).astype(np.float32)
    target = np.concatenate([*(poses[k] for k in keypoints), widths], 1).astype(np.float32)
    action = target[np.minimum(np.arange(steps) + 1, steps - 1)]
    images = {name: data.episode(e, key) for name, key in CAMERAS.items()}
    prompt = data.prompt(e)
    for t in range(steps):
        writer.add_frame({**{name: images[name][t] for name in CAMERAS},
                          "observation.state": state[t], "action": action[t], "task": prompt})
    writer.save_episode()
    return {"episode": e, "frames": steps, "task": prompt, "origin": episode_origin(data, e)}
