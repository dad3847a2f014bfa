"""Training samples for the high-level policy from the high-level zarr dataset.

A sample at step ``t`` of an episode: both cameras at ``t`` (horizon 1), the lower-body joint
angles at ``t-2 .. t`` (horizon 3) and the chunk of the next 48 steps' keypoint poses and
widths relative to the demonstration pose at ``t`` (:mod:`humi.highlevel.actions`), all at
20 Hz. Normalisation: every action dimension (positions, 6-D rotations, widths) and joint
angle is mapped to [-1, 1] from the dataset's range (Diffusion Policy's "limits" normaliser).
The 6-D rotations are normalised too, unlike UMI (which leaves them as they are): relative
rotations within a chunk span a small part of [-1, 1], and left unscaled the network's
residual error there decoded to tens of degrees on the tests' data; a (nearly) constant
dimension gets a tiny scale (:data:`MIN_SCALE`) so it decodes to its constant.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.datasets.highlevel import HighLevelDataset, HighLevelDatasets, Window
from humi.errors import ConfigError, InputError
from humi.highlevel.actions import GRIPPERS, ActionConfig, encode_chunk

MIN_SCALE = 1e-4
"""Smallest normalisation half-range (m, rad or 6-D units): below it a dimension is constant."""
LOWER_BODY = slice(0, 15)
"""Legs (0-11) and waist (12-14) in the G1's joint order: the proprioception the paper uses."""


@dataclass
class Normalizer:
    """Per-dimension affine map to [-1, 1]: ``(x - offset) / scale``."""

    offset: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> Normalizer:
        """From the range of ``(..., D)`` data."""
        flat = np.asarray(data, dtype=np.float64).reshape(-1, data.shape[-1])
        lo, hi = flat.min(axis=0), flat.max(axis=0)
        # A dimension that (nearly) never varies gets a tiny scale, not 1: the network's
        # residual error there then decodes to (nearly) the constant instead of to noise.
        scale = np.maximum((hi - lo) / 2, MIN_SCALE)
        return cls((hi + lo) / 2, scale)

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return (x - self.offset) / self.scale

    def unnormalize(self, x: np.ndarray) -> np.ndarray:
        return x * self.scale + self.offset

    def state(self) -> dict:
        return {"offset": self.offset.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_state(cls, state: dict) -> Normalizer:
        return cls(np.asarray(state["offset"]), np.asarray(state["scale"]))


def windows(config: ActionConfig, proprio_horizon: int = 3) -> dict[str, Window]:
    n = config.horizon + 1
    out = {"camera0_rgb": Window(0, 1), "camera1_rgb": Window(0, 1),
           "joint_pos": Window(1 - proprio_horizon, proprio_horizon)}
    for k in config.keypoints:
        out[f"{k}_pos"] = Window(0, n)
        out[f"{k}_quat"] = Window(0, n)
    for g in GRIPPERS:
        out[f"{g}_width"] = Window(0, n)
    return out


def chunk_from_window(sample: dict[str, np.ndarray], config: ActionConfig) -> np.ndarray:
    """The ``(H, D)`` relative action chunk of a dataset window (reference: its first step)."""
    pos = np.stack([sample[f"{k}_pos"] for k in config.keypoints], axis=1)  # (H+1, K, 3)
    quat = np.stack([sample[f"{k}_quat"] for k in config.keypoints], axis=1)
    widths = np.concatenate([sample[f"{g}_width"] for g in GRIPPERS], axis=1)
    return encode_chunk(pos[1:], quat[1:], widths[1:], pos[0], quat[0])


def episode_chunks(ds: HighLevelDataset | HighLevelDatasets, episode: int,
                   config: ActionConfig) -> np.ndarray:
    """Every step's chunk of one episode (for the normaliser), clamped at its end."""
    arrays = {f"{k}_{p}": ds.episode(episode, f"{k}_{p}") for k in config.keypoints
              for p in ("pos", "quat")}
    arrays.update({f"{g}_width": ds.episode(episode, f"{g}_width") for g in GRIPPERS})
    n = len(arrays[f"{config.keypoints[0]}_pos"])
    out = []
    for t in range(n):
        rows = np.clip(np.arange(t, t + config.horizon + 1), 0, n - 1)
        out.append(chunk_from_window({k: v[rows] for k, v in arrays.items()}, config))
    return np.stack(out)


class PolicyDataset:
    """A torch-style dataset of ``(images, proprio, actions)`` over chosen episodes of one
    dataset or several (:class:`~humi.datasets.highlevel.HighLevelDatasets`: episodes
    numbered through them; the normalisers fitted over all the chosen ones)."""

    def __init__(self, path: str | Path | list[str | Path], config: ActionConfig,
                 episodes: list[int] | None = None, proprio_horizon: int = 3,
                 action_norm: Normalizer | None = None,
                 proprio_norm: Normalizer | None = None) -> None:
        self.config = config
        self.data = HighLevelDatasets(path, windows(config, proprio_horizon), episodes)
        if abs(self.data.fps - config.fps) > 1e-6:
            raise ConfigError(f"{path}: dataset at {self.data.fps} Hz, the policy expects "
                            f"{config.fps} Hz")
        chosen = episodes if episodes is not None else list(range(self.data.num_episodes))
        if not chosen:
            raise InputError(f"{path}: no episode to train on (the dataset holds "
                             f"{self.data.num_episodes}); process a session with kept "
                             "episodes first")
        if action_norm is None or proprio_norm is None:
            chunks = np.concatenate([episode_chunks(self.data, e, config) for e in chosen])
            joints = np.concatenate([self.data.episode(e, "joint_pos")[:, LOWER_BODY]
                                     for e in chosen])
            action_norm = action_norm or Normalizer.fit(chunks)
            proprio_norm = proprio_norm or Normalizer.fit(joints)
        self.action_norm, self.proprio_norm = action_norm, proprio_norm

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        sample = self.data[int(i)]
        images = np.stack([sample["camera0_rgb"][0], sample["camera1_rgb"][0]])  # (2, S, S, 3)
        proprio = self.proprio_norm.normalize(sample["joint_pos"][:, LOWER_BODY])
        actions = self.action_norm.normalize(chunk_from_window(sample, self.config))
        return {"images": images, "proprio": proprio.astype(np.float32),
                "actions": actions.astype(np.float32)}
