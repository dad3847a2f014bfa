"""HuMI's motion command: a motion library played at variable speed, with the reset shift.

It extends mjlab's BeyondMimic ``MotionCommand`` (its failure-weighted bin sampling,
relative body poses, metrics, viewer) in three ways:

* **A motion library.** Every motion file of a directory is concatenated into one timeline
  (``motion_starts`` marks where each begins); mjlab's adaptive sampling over bins of that
  timeline then samples across and within motions, weighted by where episodes failed. A
  phase that runs past its motion's end resamples, as mjlab's wrap-around does.
* **Variable speed** (:mod:`humi.lowlevel.speed`): a float phase per environment advancing at
  a speed redrawn every control step (0.02 s) from the truncated normal whose
  :math:`\\sigma` the curriculum sets (:attr:`speed_sigma`); the reference is interpolated
  at the fractional phase (slerp for rotations) and its velocities scaled by the speed.
* **Reset pose shift**: the robot starts at the reference of
  :math:`t_{reset} + U[-0.05, 0.05]` s while the command follows :math:`t_{reset}`.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from mjlab.tasks.tracking.mdp.commands import MotionCommand, MotionCommandCfg
from mjlab.utils.lab_api.math import quat_from_euler_xyz, quat_mul, sample_uniform

from humi.datasets.motion import MJLAB_KEYS, Motion, check_joint_order
from humi.errors import InputError
from humi.lowlevel.metrics import ee_tracking_error
from humi.lowlevel.speed import reference_at, reset_shift, sample_speed
from humi.robot import default_robot

_BODY_KEYS = ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


def concatenate_motions(directory: str | Path, out: Path) -> tuple[np.ndarray, float]:
    """Every motion of ``directory`` into one mjlab motion file ``out``; returns the first
    frame of each motion and the rate."""
    from humi.datasets import MotionLibrary

    library = MotionLibrary(directory)
    joints = default_robot().joint_names
    for path, m in zip(library.files, library.motions, strict=True):
        check_joint_order(m, joints, path)
    starts, arrays = [], {k: [] for k in MJLAB_KEYS if k != "fps"}
    arrays["gripper_width"] = []
    count = 0
    for m in library.motions:
        starts.append(count)
        count += m.num_frames
        for k in arrays:
            value = getattr(m, k)
            if k == "gripper_width" and value is None:
                value = np.zeros((m.num_frames, 2), np.float32)  # no command: held closed
            arrays[k].append(value)
    np.savez(out, fps=np.array([library.fps]), **{k: np.concatenate(v) for k, v in
                                                  arrays.items()})
    return np.asarray([*starts, count]), library.fps


@dataclass(kw_only=True)
class HumiMotionCommandCfg(MotionCommandCfg):
    motion_file: str = ""
    motions: str = ""
    """Directory of low-level motion files (``humi process``'s ``motions/``), or one file."""
    speed_sigma: float = 1e-4
    """Initial sigma of the speed augmentation (the curriculum raises it)."""
    reset_shift: bool = True

    def build(self, env) -> HumiMotionCommand:
        return HumiMotionCommand(self, env)


class HumiMotionCommand(MotionCommand):
    cfg: HumiMotionCommandCfg

    def __init__(self, cfg: HumiMotionCommandCfg, env) -> None:
        source = Path(cfg.motions or cfg.motion_file)
        if not source.exists():
            raise InputError(f"{source}: no motions (pass a directory of motion files)")
        self._tmp = tempfile.TemporaryDirectory(prefix="humi-motions-")
        merged = Path(self._tmp.name) / "library.npz"
        if source.is_dir():
            starts, fps = concatenate_motions(source, merged)
        else:
            m = Motion.load(source)
            check_joint_order(m, default_robot().joint_names, source)
            if m.gripper_width is None:
                m.gripper_width = np.zeros((m.num_frames, 2), np.float32)
            m.save(merged)
            starts, fps = np.array([0, m.num_frames]), m.fps
        if abs(fps * env.step_dt - 1.0) > 1e-6:
            raise InputError(f"motions at {fps} Hz; the controller steps at {1 / env.step_dt} Hz")
        cfg.motion_file = str(merged)
        super().__init__(cfg, env)
        self.fps = fps
        self.motion_starts = torch.as_tensor(starts, device=self.device, dtype=torch.long)
        self.phase = torch.zeros(self.num_envs, device=self.device)
        """Seconds into the concatenated timeline."""
        self.speed = torch.ones(self.num_envs, device=self.device)
        self.speed_sigma = cfg.speed_sigma
        self._frames = {k: getattr(self.motion, k) for k in ("joint_pos", "joint_vel")}
        self._frames.update({k: getattr(self.motion, k) for k in _BODY_KEYS})
        with np.load(merged) as data:
            widths = data["gripper_width"] if "gripper_width" in data else np.zeros(
                (self.motion.time_step_total, 2), np.float32)
        self._frames["gripper_width"] = torch.as_tensor(widths, device=self.device)
        self._ref = reference_at(self._frames, self.phase, self.fps)
        self._keypoint_frames: dict[tuple[int, ...], dict[str, torch.Tensor]] = {}
        self.metrics["speed"] = torch.ones(self.num_envs, device=self.device)
        self.completions = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self._ee_sum = torch.zeros(self.num_envs, 2, device=self.device)
        self._ee_count = torch.zeros(self.num_envs, device=self.device)
        """Motions each environment has tracked to their end."""

    @property
    def gripper_width(self) -> torch.Tensor:
        """(N, 2) the commanded left and right gripper widths, m."""
        return self._ref["gripper_width"]

    # The reference at the fractional phase, computed once per step.
    @property
    def joint_pos(self) -> torch.Tensor:
        return self._ref["joint_pos"]

    @property
    def joint_vel(self) -> torch.Tensor:
        return self._ref["joint_vel"]

    @property
    def body_pos_w(self) -> torch.Tensor:
        return self._ref["body_pos_w"] + self._env.scene.env_origins[:, None, :]

    @property
    def body_quat_w(self) -> torch.Tensor:
        return self._ref["body_quat_w"]

    @property
    def body_lin_vel_w(self) -> torch.Tensor:
        return self._ref["body_lin_vel_w"]

    @property
    def body_ang_vel_w(self) -> torch.Tensor:
        return self._ref["body_ang_vel_w"]

    @property
    def anchor_pos_w(self) -> torch.Tensor:
        return self.body_pos_w[:, self.motion_anchor_body_index]

    @property
    def anchor_quat_w(self) -> torch.Tensor:
        return self._ref["body_quat_w"][:, self.motion_anchor_body_index]

    @property
    def anchor_lin_vel_w(self) -> torch.Tensor:
        return self._ref["body_lin_vel_w"][:, self.motion_anchor_body_index]

    @property
    def anchor_ang_vel_w(self) -> torch.Tensor:
        return self._ref["body_ang_vel_w"][:, self.motion_anchor_body_index]

    def _update_metrics(self) -> None:
        super()._update_metrics()
        if "motion" in getattr(self._env.command_manager, "active_terms", ["motion"]):
            # Running means over the episode (mjlab logs a metric's value at reset, which
            # for an instantaneous error is the moment of the fall).
            pos, rot = ee_tracking_error(self)
            self._ee_count += 1
            self._ee_sum[:, 0] += pos.mean(-1)
            self._ee_sum[:, 1] += rot.mean(-1)
            self.metrics["error_ee_pos"] = self._ee_sum[:, 0] / self._ee_count
            self.metrics["error_ee_rot"] = self._ee_sum[:, 1] / self._ee_count

    def reset(self, env_ids: torch.Tensor | slice | None) -> dict[str, float]:
        extras = super().reset(env_ids)
        self._ee_sum[env_ids] = 0.0
        self._ee_count[env_ids] = 0
        return extras

    def keypoint_reference(self, body_index: tuple[int, ...], offset_pos: torch.Tensor,
                           offset_quat: torch.Tensor, delays_s: torch.Tensor
                           ) -> tuple[torch.Tensor, torch.Tensor]:
        """World poses ``(N, W, M, 3|4)`` of keypoint frames (``offset_*`` on the tracked
        bodies ``body_index``) in the reference ``delays_s`` (W,) seconds of motion time
        ahead, held at the last frame of each environment's motion."""
        from humi.geometry_torch import frame_points

        frames = self._keypoint_frames.get(body_index)
        if frames is None:
            idx = list(body_index)
            frames = {k: self._frames[k][:, idx] for k in ("body_pos_w", "body_quat_w")}
            self._keypoint_frames[body_index] = frames
        end = self.motion_end(self.time_steps).float() / self.fps
        phase = torch.minimum(self.phase[:, None] + delays_s[None, :], end[:, None])
        n, w = phase.shape
        ref = reference_at(frames, phase.reshape(-1), self.fps)
        pos = ref["body_pos_w"].view(n, w, -1, 3) + self._env.scene.env_origins[:, None, None]
        return frame_points(pos, ref["body_quat_w"].view(n, w, -1, 4), offset_pos, offset_quat)

    def motion_end(self, frames: torch.Tensor) -> torch.Tensor:
        """Last frame of the motion each frame index belongs to."""
        k = torch.searchsorted(self.motion_starts, frames, right=True) - 1
        return self.motion_starts[k.clamp(0, len(self.motion_starts) - 2) + 1] - 1

    def _refresh(self) -> None:
        self._ref = reference_at(self._frames, self.phase, self.fps, self.speed)
        self.time_steps = (self.phase * self.fps).long().clamp(
            0, self.motion.time_step_total - 1)

    def _resample_command(self, env_ids: torch.Tensor) -> None:
        if self.cfg.sampling_mode == "start":
            self.time_steps[env_ids] = 0
        elif self.cfg.sampling_mode == "uniform":
            self._uniform_sampling(env_ids)
        else:
            self._adaptive_sampling(env_ids)
        self.start_at(env_ids, self.time_steps[env_ids])

    def start_at(self, env_ids: torch.Tensor, frames: torch.Tensor) -> None:
        """Start these environments' command at ``frames`` of the timeline and put their
        robots at the (shifted, perturbed) reference there."""
        # Never start on a motion's last frame (nothing left to track).
        end = self.motion_end(frames)
        self.time_steps[env_ids] = torch.minimum(frames, end - 1).clamp(0)
        self.phase[env_ids] = self.time_steps[env_ids].float() / self.fps
        self.speed[env_ids] = 1.0
        # The robot starts at the reference of t_reset + U[-0.05, 0.05] s (same motion).
        start_phase = self.phase[env_ids].clone()
        if self.cfg.reset_shift:
            first = self.motion_starts[torch.searchsorted(
                self.motion_starts, self.time_steps[env_ids], right=True) - 1].float()
            lo, hi = first / self.fps, end.float() / self.fps
            start_phase = torch.minimum(torch.maximum(
                start_phase + reset_shift(len(env_ids), device=self.device), lo), hi)
        start = reference_at(self._frames, start_phase, self.fps)
        root_pos = start["body_pos_w"][:, 0] + self._env.scene.env_origins[env_ids]
        root_ori = start["body_quat_w"][:, 0]
        root_lin_vel = start["body_lin_vel_w"][:, 0].clone()
        root_ang_vel = start["body_ang_vel_w"][:, 0].clone()
        ranges = torch.tensor([self.cfg.pose_range.get(k, (0.0, 0.0)) for k in
                               ("x", "y", "z", "roll", "pitch", "yaw")], device=self.device)
        r = sample_uniform(ranges[:, 0], ranges[:, 1], (len(env_ids), 6), device=self.device)
        root_pos = root_pos + r[:, :3]
        root_ori = quat_mul(quat_from_euler_xyz(r[:, 3], r[:, 4], r[:, 5]), root_ori)
        ranges = torch.tensor([self.cfg.velocity_range.get(k, (0.0, 0.0)) for k in
                               ("x", "y", "z", "roll", "pitch", "yaw")], device=self.device)
        r = sample_uniform(ranges[:, 0], ranges[:, 1], (len(env_ids), 6), device=self.device)
        joint_pos = start["joint_pos"] + sample_uniform(
            self.cfg.joint_position_range[0], self.cfg.joint_position_range[1],
            start["joint_pos"].shape, device=self.device)
        self._write_reference_state_to_sim(env_ids, root_pos, root_ori, root_lin_vel + r[:, :3],
                                           root_ang_vel + r[:, 3:], joint_pos,
                                           start["joint_vel"])
        self._refresh()
        self._pending_forward = True

    def _update_command(self, env_ids: torch.Tensor | None = None) -> None:
        if env_ids is not None:  # a manual step of some environments
            self.phase[env_ids] += self.speed[env_ids] * self._env.step_dt
        else:
            self.speed = sample_speed(self.num_envs, self.speed_sigma, device=self.device)
            self.phase += self.speed * self._env.step_dt
        frames = (self.phase * self.fps).long()
        ended = torch.where(frames >= self.motion_end(self.time_steps))[0]
        self._refresh()
        if ended.numel() > 0:
            self.completions[ended] += 1
            self._resample_command(ended)
        if self._pending_forward:
            self._pending_forward = False
            self._env.sim.forward()
        self.update_relative_body_poses()
        self.metrics["speed"] = self.speed.clone()
        if env_ids is None and self.cfg.sampling_mode == "adaptive":
            self.bin_failed_count = (self.cfg.adaptive_alpha * self._current_bin_failed
                                     + (1 - self.cfg.adaptive_alpha) * self.bin_failed_count)
            self._current_bin_failed.zero_()
