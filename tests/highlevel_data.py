"""Small high-level datasets in the DESIGN §3 schema, made by the tests themselves."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from humi.datasets import HighLevelDatasetWriter
from humi.geometry import so3_exp
from humi.robot import KEYPOINT_NAMES

JOINTS = tuple(f"joint_{i}" for i in range(29))


def write_dataset(path: Path, episodes: int = 3, steps: int = 40, image_size: int = 32,
                  seed: int = 0, modes: tuple[float, ...] | None = None) -> dict:
    """Smooth keypoint motions; each image shows the episode's colour and the step as a bar,
    and the joint angles follow the episode's phase (so both observations tell the episodes
    apart).

    With ``modes``, every episode starts from the same pose and shows the same pictures, but
    its left gripper moves along x at the speed modes[e % len(modes)] (a multimodal task).
    """
    rng = np.random.default_rng(seed)
    writer = HighLevelDatasetWriter(path, JOINTS, fps=20.0, image_size=image_size)
    t = np.arange(steps) / 20.0
    speeds = []
    for e in range(episodes):
        pos = np.zeros((steps, 5, 3))
        quat = np.zeros((steps, 5, 4))
        base = np.array([[0, 0, 0.78], [0.3, 0.2, 0.9], [0.3, -0.2, 0.9], [0, 0.1, 0.05],
                         [0, -0.1, 0.05]])
        if modes is None:
            speed = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.5)
            phase = rng.uniform(0, 2 * np.pi)
        else:
            speed, phase = modes[e % len(modes)], 0.0
        speeds.append(speed)
        for k in range(5):
            pos[:, k] = base[k]
            quat[:, k] = so3_exp(np.outer(0.3 * np.sin(2 * t + phase + k), [0, 0, 1]))
        pos[:, 1, 0] += speed * t
        if modes is None:
            pos[:, 2, 1] += 0.15 * np.sin(3 * t + phase)
            pos[:, 0, 2] -= 0.05 * (1 - np.cos(t))
        widths = np.stack([0.04 + 0.02 * np.sin(t + phase), 0.05 + 0.01 * np.cos(t)], 1)
        images = {}
        for c, cam in enumerate(("camera0", "camera1")):
            img = np.zeros((steps, image_size, image_size, 3), np.uint8)
            colour = (np.array([60, 120, 200]) if modes is not None
                      else rng.integers(40, 220, 3))
            img[:] = colour
            for i in range(steps):
                bar = int((image_size - 1) * i / max(steps - 1, 1))
                img[i, :, bar] = 255 if c == 0 else 0
            images[cam] = img
        joints = np.zeros((steps, 29))
        joints[:, :15] = 0.1 * np.sin(t[:, None] + np.arange(15) + phase)
        writer.add_episode(t + 100 * e, images, pos, quat, widths, joints, source=f"test#{e}")
    return {"speeds": speeds, "keypoints": KEYPOINT_NAMES}


class RecordedCameras:
    """A recorded episode's two camera streams (a high-level dataset) in the place of the
    live cameras (``humi.deploy.cameras``' ``read``) for the policy source's tests: ``read(t)``
    gives the frames of the step nearest the time elapsed since the first read, held at the
    episode's end."""

    def __init__(self, dataset: str, episode: int) -> None:
        from humi.datasets import HighLevelDataset

        data = HighLevelDataset(dataset)
        if not 0 <= episode < data.num_episodes:
            raise ValueError(f"{dataset}: no episode {episode} (it has {data.num_episodes})")
        self.frames = [data.episode(episode, "camera0_rgb"), data.episode(episode, "camera1_rgb")]
        self.fps = data.fps
        self._t0: float | None = None

    def read(self, t: float | None = None) -> list[np.ndarray]:
        import time

        now = time.monotonic() if t is None else t
        if self._t0 is None:
            self._t0 = now
        i = min(round((now - self._t0) * self.fps), len(self.frames[0]) - 1)
        return [self.frames[0][i], self.frames[1][i]]
