"""``humi eval lowlevel``: a checkpoint's tracking, measured in the simulator it trained in.

The checkpoint's policy (the teacher's, or a distilled student's on its own observation) runs
deterministically in the play variant of ``Humi-Tracking-G1`` (no pushes, no reset noise,
speed 1). Environment :math:`i` tracks motion :math:`i \\bmod M` from its first frame; a step
counts while the environment has neither terminated nor finished its motion. Reported: the
gripper TCP position and rotation errors (mean and 95th percentile over live steps and both
grippers), the whole-body MPJPE over the 14 tracked bodies, and the fraction of motions
tracked to their end without a termination.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from humi.devices import pick_device
from humi.errors import InputError
from humi.lowlevel.checkpoint import load_student, read_checkpoint, student_metadata
from humi.lowlevel.config import LowLevelEvalConfig
from humi.lowlevel.student import StudentObservationConfig
from humi.stats import mean_p95

__all__ = ["evaluate_lowlevel"]


@dataclass
class _Errors:
    """Per-step errors of the live environments."""

    position: list[np.ndarray] = field(default_factory=list)
    rotation: list[np.ndarray] = field(default_factory=list)
    mpjpe: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), rotation (degrees), MPJPE (m); raises when nothing was tracked or
        a figure is not finite."""
        if not self.position:
            raise InputError("no step was tracked: every environment failed at its first step "
                            "(nothing to report)")
        pe, mp = np.concatenate(self.position), np.concatenate(self.mpjpe)
        re = np.degrees(np.concatenate(self.rotation))
        if not (np.isfinite(pe).all() and np.isfinite(re).all() and np.isfinite(mp).all()):
            raise InputError("the tracking errors are not finite (the simulation diverged: a "
                            "motion or the policy produces NaN); no figures reported")
        return pe, re, mp


def evaluate_lowlevel(config: LowLevelEvalConfig, num_envs: int | None = None) -> dict:
    """Track every motion once from its first frame with the deterministic policy (one
    environment per motion unless ``num_envs``)."""
    from mjlab.rl import RslRlVecEnvWrapper

    from humi.datasets import MotionLibrary
    from humi.lowlevel.task import make_env

    checkpoint, motions, max_steps = Path(config.checkpoint), str(config.motions), config.max_steps
    saved = read_checkpoint(checkpoint)  # once: a student's metadata and weights
    meta = student_metadata(saved)
    student = (None if meta is None
               else StudentObservationConfig.from_metadata(meta["observation"]))
    library = MotionLibrary(motions) if Path(motions).is_dir() else None
    count = len(library) if library is not None else 1
    device = str(pick_device(config.device))
    with contextlib.redirect_stdout(sys.stderr):
        env, _ = make_env(motions, num_envs or count, device, play=True, student=student)
    wrapped = RslRlVecEnvWrapper(env, clip_actions=_ppo_cfg().clip_actions)
    policy = _policy(checkpoint, saved if student is not None else None, wrapped, device)
    cmd = env.command_manager.get_term("motion")
    first = _start_every_motion(env, cmd, count)
    horizon = int((cmd.motion_end(first) - first).max()) if max_steps is None else max_steps
    errors, failed = _roll_out(env, wrapped, cmd, policy, horizon)
    tracked = ((cmd.completions > 0) & ~failed)[:count].float().mean().item()
    env.close()
    pe, re, mp = errors.arrays()
    return {"checkpoint": str(checkpoint), "policy": "student" if student else "teacher",
            "motions": count,
            **mean_p95(pe, "ee_position", "mm", 1000.0), **mean_p95(re, "ee_rotation", "deg"),
            "mpjpe_mm": float(1000 * mp.mean()), "tracked_to_end": tracked}


def _ppo_cfg():
    from humi.lowlevel.task import humi_tracking_rl_cfg

    cfg = humi_tracking_rl_cfg()
    cfg.logger = "tensorboard"
    return cfg


def _policy(checkpoint: Path, student_saved: dict | None, wrapped, device: str) -> Callable:
    """The deterministic policy: the student's MLP (from its checkpoint's dict, read
    already), or the teacher's through mjlab's runner."""
    if student_saved is not None:
        model, _ = load_student(checkpoint, student_saved)
        return model.to(device)
    from mjlab.rl import MjlabOnPolicyRunner

    # rsl-rl prints the networks on stdout; keep stdout for the result (--json).
    with contextlib.redirect_stdout(sys.stderr):
        runner = MjlabOnPolicyRunner(wrapped, asdict(_ppo_cfg()), None, device)
        try:
            runner.load(str(checkpoint), map_location=device)
        except Exception as exc:  # torch/rsl-rl raise many types for a wrong file
            raise InputError(f"{checkpoint}: not a Humi-Tracking-G1 checkpoint ({exc})"
                            ) from None
    return runner.get_inference_policy(device=device)


def _start_every_motion(env, cmd, count: int) -> torch.Tensor:
    """Put environment i at the first frame of motion i % count; returns those frames."""
    ids = torch.arange(env.num_envs, device=cmd.device)
    first = cmd.motion_starts[ids % count]
    env.reset()
    cmd.start_at(ids, first)
    env.sim.forward()
    cmd.update_relative_body_poses()
    cmd.completions.zero_()
    return first


def _roll_out(env, wrapped, cmd, policy: Callable, horizon: int
              ) -> tuple[_Errors, torch.Tensor]:
    """Step until every environment has failed or finished (at most ``horizon + 1`` steps);
    returns the live steps' errors and which environments terminated early."""
    from humi.lowlevel import mdp

    errors = _Errors()
    failed = torch.zeros(env.num_envs, dtype=torch.bool, device=cmd.device)
    obs = wrapped.get_observations()
    with torch.inference_mode():
        for _ in range(horizon + 1):
            obs, _, dones, _ = wrapped.step(policy(obs))
            finished = cmd.completions > 0
            failed |= dones.bool() & ~finished
            live = ~failed & ~finished
            if not live.any():
                break
            p, q = mdp.ee_tracking_error(env)
            errors.position.append(p[live].flatten().cpu().numpy())
            errors.rotation.append(q[live].flatten().cpu().numpy())
            errors.mpjpe.append((cmd.body_pos_relative_w - cmd.robot_body_pos_w)
                                .norm(dim=-1).mean(-1)[live].cpu().numpy())
    return errors, failed
