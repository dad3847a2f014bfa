"""Running a trained high-level policy: ``Policy.load(CKPT).predict(obs) -> Chunk``.

``obs`` holds both camera images (``camera0_rgb``, ``camera1_rgb``: (224, 224, 3) uint8, the
latest frame), ``joint_pos`` (the last 3 steps at 20 Hz of the 29 joint angles, or of the 15
lower-body ones), ``time`` (the shared clock, s) and the chunk reference: ``reference_pos``
(K, 3) and ``reference_quat`` (K, 4) for the policy's keypoints. Keep the reference right
with :class:`humi.highlevel.actions.ChunkReference` (the previous chunk's scheduled target at
``time``; the executed pose only before the first chunk).
"""

from __future__ import annotations

import time as _time
from pathlib import Path

import numpy as np
import torch

from humi.camera import PinholeView
from humi.devices import pick_device
from humi.errors import ConfigError, InputError
from humi.highlevel.actions import ActionConfig, Chunk, chunk_times, decode_chunk
from humi.highlevel.config import HighLevelEvalConfig
from humi.highlevel.flow_policy import FlowMatchingPolicy, PolicyConfig
from humi.highlevel.samples import LOWER_BODY, Normalizer
from humi.highlevel.training import configs_from_state, load_checkpoint, prepare_images
from humi.stats import mean_p95


class Policy:
    """A trained policy (its EMA weights) with its normalisers and action layout."""

    def __init__(self, model: FlowMatchingPolicy, policy_config: PolicyConfig,
                 action_config: ActionConfig, action_norm: Normalizer,
                 proprio_norm: Normalizer, device: torch.device, dtype: torch.dtype) -> None:
        self.model = model.eval()
        self.policy_config, self.action_config = policy_config, action_config
        self.action_norm, self.proprio_norm = action_norm, proprio_norm
        self.device, self.dtype = device, dtype
        self.val_episodes: list[int] = []
        self.image_view = PinholeView()
        """The training data's camera view: what the deployment's cameras must deliver."""
        self.keypoints_convention: dict | None = None
        """The training data's keypoint convention (``highlevel.zarr``'s attribute)."""

    @classmethod
    def load(cls, checkpoint: str | Path, device: str = "auto", bf16: bool = False,
             ema: bool = True) -> Policy:
        state = load_checkpoint(checkpoint)
        pconf, aconf = configs_from_state(state)
        model = FlowMatchingPolicy(pconf)
        model.load_state_dict(state["ema" if ema else "model"])
        dev = pick_device(device)
        dtype = torch.bfloat16 if bf16 else torch.float32
        policy = cls(model.to(dev, dtype), pconf, aconf,
                     Normalizer.from_state(state["action_norm"]),
                     Normalizer.from_state(state["proprio_norm"]), dev, dtype)
        policy.val_episodes = list(state.get("val_episodes", []))
        view = state.get("image_view") or {}
        if view.get("model", "pinhole") != "pinhole":
            raise InputError(f"{checkpoint}: trained on {view.get('model')} images; the "
                            "deployment's cameras deliver the pinhole view")
        policy.image_view = PinholeView(int(view.get("size", 224)),
                                        float(view.get("fov_deg", 90.0)))
        policy.keypoints_convention = state.get("keypoints_convention")
        return policy

    def _inputs(self, obs: list[dict]) -> tuple[torch.Tensor, torch.Tensor]:
        images, proprio = [], []
        horizon = self.policy_config.proprio_horizon
        for o in obs:
            cams = []
            for key in ("camera0_rgb", "camera1_rgb"):
                img = np.asarray(o[key])
                img = img[-1] if img.ndim == 4 else img
                if img.dtype != np.uint8 or img.ndim != 3 or img.shape[-1] != 3:
                    raise InputError(f"obs[{key!r}] must be an (S, S, 3) uint8 image, got "
                                    f"{img.dtype} {img.shape}")
                cams.append(img)
            images.append(np.stack(cams))
            joints = np.asarray(o["joint_pos"], dtype=float)
            if joints.ndim != 2 or len(joints) != horizon:
                raise InputError(f"obs['joint_pos'] must hold the last {horizon} steps, got "
                                f"shape {joints.shape}")
            lower = joints[:, LOWER_BODY] if joints.shape[1] > 15 else joints
            proprio.append(self.proprio_norm.normalize(lower))
        x = torch.from_numpy(np.stack(images)).to(self.device)
        return (prepare_images(x, train=False).to(self.dtype),
                torch.as_tensor(np.stack(proprio), device=self.device, dtype=self.dtype))

    def predict_actions(self, obs: list[dict], generator: torch.Generator | None = None
                        ) -> np.ndarray:
        """Unnormalised ``(B, H, D)`` relative chunks for a batch of observations."""
        images, proprio = self._inputs(obs)
        with torch.no_grad():
            x = self.model.sample(images, proprio, generator=generator)
        return self.action_norm.unnormalize(x.float().cpu().numpy().astype(np.float64))

    def predict(self, obs: dict, generator: torch.Generator | None = None) -> Chunk:
        """One chunk of absolute keypoint targets and widths, with their due times."""
        ref_pos = np.asarray(obs["reference_pos"], dtype=float)
        ref_quat = np.asarray(obs["reference_quat"], dtype=float)
        k = len(self.action_config.keypoints)
        if ref_pos.shape != (k, 3) or ref_quat.shape != (k, 4):
            raise ConfigError(f"the reference must be ({k}, 3) and ({k}, 4) for "
                            f"{list(self.action_config.keypoints)}")
        actions = self.predict_actions([obs], generator)[0]
        pos, quat, widths = decode_chunk(actions, ref_pos, ref_quat)
        now = float(obs["time"])
        return Chunk(chunk_times(now, self.action_config), self.action_config.keypoints, pos,
                     quat, widths, ref_pos, ref_quat, self.action_config.blind, start=now)

    def time_chunk(self, repeats: int = 20, warmup: int = 3) -> dict:
        """Latency of one chunk (both cameras, all denoising steps), in ms."""
        s = self.policy_config.image_size
        obs = {"camera0_rgb": np.zeros((s, s, 3), np.uint8),
               "camera1_rgb": np.zeros((s, s, 3), np.uint8),
               "joint_pos": np.zeros((self.policy_config.proprio_horizon, 15)), "time": 0.0}
        times = []
        for i in range(warmup + repeats):
            if self.device.type == "cuda":
                torch.cuda.synchronize()
            start = _time.perf_counter()
            self.predict_actions([obs])
            if self.device.type == "cuda":
                torch.cuda.synchronize()
            if i >= warmup:
                times.append(1000 * (_time.perf_counter() - start))
        return {"mean_ms": float(np.mean(times)), "p50_ms": float(np.median(times)),
                "p95_ms": float(np.percentile(times, 95)), "repeats": repeats}


def evaluate(policy: Policy, dataset: str | Path, episodes: list[int] | None = None,
             max_windows: int = HighLevelEvalConfig.windows, batch_size: int = 32,
             seed: int = 0) -> dict:
    """Action error on dataset windows (by default the checkpoint's held-out episodes, or all
    episodes when it has none): each chunk decoded against its demonstration reference and
    compared with the demonstration's next steps; plus the latency of one chunk."""
    from humi.geometry import quat_distance
    from humi.highlevel.samples import PolicyDataset
    chosen = episodes if episodes is not None else (policy.val_episodes or None)
    data = PolicyDataset(dataset, policy.action_config, chosen,
                         policy.policy_config.proprio_horizon, policy.action_norm,
                         policy.proprio_norm).data
    rng = np.random.default_rng(seed)
    index = np.sort(rng.choice(len(data), size=min(max_windows, len(data)), replace=False))
    keypoints = policy.action_config.keypoints
    pos_err, rot_err, width_err = [], [], []
    generator = torch.Generator(device=policy.device).manual_seed(seed)
    for start in range(0, len(index), batch_size):
        windows = [data[int(i)] for i in index[start:start + batch_size]]
        obs = [{"camera0_rgb": w["camera0_rgb"][0], "camera1_rgb": w["camera1_rgb"][0],
                "joint_pos": w["joint_pos"]} for w in windows]
        actions = policy.predict_actions(obs, generator)
        for w, a in zip(windows, actions, strict=True):
            pos = np.stack([w[f"{k}_pos"] for k in keypoints], axis=1)
            quat = np.stack([w[f"{k}_quat"] for k in keypoints], axis=1)
            widths = np.concatenate([w["left_gripper_width"], w["right_gripper_width"]], 1)
            p, q, wd = decode_chunk(a, pos[0], quat[0])
            pos_err.append(np.linalg.norm(p - pos[1:], axis=-1))
            rot_err.append(np.degrees(quat_distance(q, quat[1:])))
            width_err.append(np.abs(wd - widths[1:]))
    pe, re, we = np.stack(pos_err), np.stack(rot_err), np.stack(width_err)
    return {
        "windows": len(index),
        "episodes": chosen if chosen is not None else "all",
        "keypoints": {k: {**mean_p95(pe[..., i], "position", "mm", 1000.0),
                          **mean_p95(re[..., i], "rotation", "deg")}
                      for i, k in enumerate(keypoints)},
        "gripper_width_mean_mm": float(1000 * we.mean()),
        "latency": policy.time_chunk(),
        "device": str(policy.device),
        "denoising_steps": policy.policy_config.sampling_steps,
    }
