"""Teacher training (rsl-rl PPO through mjlab's runner) and its evaluation.

``humi train lowlevel`` builds ``Humi-Tracking-G1`` on a directory of motion files, wraps it
for rsl-rl (:class:`mjlab.rl.RslRlVecEnvWrapper`) and runs mjlab's on-policy runner (PPO,
512-256-128 ELU actor and critic, 24 steps per environment and iteration: mjlab's G1 tracking
settings). TensorBoard logs and ``model_<iteration>.pt`` checkpoints go to ``RUN_DIR``;
``resume`` continues the latest one, curricula included (the runner restores the environment
step counter). ``gpus > 1`` launches one worker per GPU the way mjlab's own launcher does
(torchrunx; rsl-rl's runner does the all-reduce).

``humi eval lowlevel`` runs a checkpoint's policy (the teacher's, or a distilled student's on
its own observation) deterministically in the play variant
(no pushes, no reset noise, every motion from its first frame, speed 1) and reports the
gripper TCP position and rotation errors, the whole-body MPJPE and the fraction of motions
tracked to their end without a termination.
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from humi.devices import pick_device
from humi.errors import HumiError
from humi.lowlevel.config import LowLevelTrainConfig
from humi.lowlevel.student import StudentObservationConfig
from humi.stats import mean_p95


def make_env(motions: str, num_envs: int, device: str, play: bool = False, seed: int = 42,
             student: StudentObservationConfig | None = None):
    """``Humi-Tracking-G1`` on ``motions``; with ``student``, the distillation variant."""
    from mjlab.envs import ManagerBasedRlEnv

    from humi.lowlevel.task import humi_tracking_env_cfg

    if not Path(motions).exists():
        raise HumiError(f"{motions}: no such motion directory or file")
    cfg = humi_tracking_env_cfg(motions=str(motions), play=play, student=student)
    cfg.scene.num_envs = num_envs
    cfg.seed = seed
    return ManagerBasedRlEnv(cfg=cfg, device=device), cfg


def train_lowlevel(config: LowLevelTrainConfig) -> Path:
    """Train the teacher; returns the last checkpoint."""
    if config.gpus > 1:
        return _launch_multi_gpu(config)
    return _train_one(config)


def _launch_multi_gpu(config: LowLevelTrainConfig) -> Path:
    """One worker process per GPU, as mjlab's own launcher does (torchrunx, no process group
    of ours: rsl-rl's runner starts it from WORLD_SIZE/RANK). Not run on this project's
    CPU-only machine."""
    import os

    import torchrunx

    if torch.cuda.device_count() < config.gpus:
        raise HumiError(f"--gpus {config.gpus}: only {torch.cuda.device_count()} CUDA devices")
    os.environ.setdefault("TORCHRUNX_LOG_DIR", str(Path(config.out) / "torchrunx"))
    torchrunx.Launcher(hostnames=["localhost"], workers_per_host=config.gpus, backend=None,
                       copy_env_vars=(*torchrunx.DEFAULT_ENV_VARS_FOR_COPY, "MUJOCO*")
                       ).run(_worker, config)
    last = latest_checkpoint(Path(config.out))
    if last is None:
        raise HumiError(f"{config.out}: the workers wrote no checkpoint")
    return last


def _worker(config: LowLevelTrainConfig) -> None:
    import os
    from dataclasses import replace

    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    _train_one(replace(config, device=f"cuda:{local}", seed=config.seed + rank, gpus=1))


def _train_one(config: LowLevelTrainConfig) -> Path:
    from mjlab.rl import MjlabOnPolicyRunner, RslRlVecEnvWrapper

    from humi.lowlevel.task import humi_tracking_rl_cfg

    device = str(pick_device(config.device))
    env, _ = make_env(config.motions, config.num_envs, device, seed=config.seed)
    agent = humi_tracking_rl_cfg()
    agent.seed = config.seed
    agent.max_iterations = config.max_iterations
    agent.save_interval = config.save_interval
    agent.logger = "tensorboard"
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    wrapped = RslRlVecEnvWrapper(env, clip_actions=agent.clip_actions)
    runner = MjlabOnPolicyRunner(wrapped, asdict(agent), str(out), device)
    if config.resume:
        latest = latest_checkpoint(out)
        if latest is None:
            raise HumiError(f"--resume: no checkpoint in {out}")
        runner.load(str(latest))
    runner.learn(num_learning_iterations=config.max_iterations, init_at_random_ep_len=True)
    last = out / f"model_{runner.current_learning_iteration}.pt"
    runner.save(str(last))
    env.close()
    return last


def _student_metadata(checkpoint: Path) -> dict | None:
    """A student checkpoint's deployment metadata; None for a teacher checkpoint."""
    try:
        saved = torch.load(checkpoint, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        raise HumiError(f"{checkpoint}: not a torch checkpoint ({exc})") from None
    if isinstance(saved, dict) and "student_state_dict" in saved:
        return (saved.get("infos") or {}).get("humi")
    return None


def latest_checkpoint(run_dir: Path) -> Path | None:
    found = sorted(run_dir.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    return found[-1] if found else None


def evaluate_lowlevel(checkpoint: str | Path, motions: str, device: str = "cpu",
                      num_envs: int | None = None, max_steps: int | None = None) -> dict:
    """Track every motion once from its first frame with the deterministic policy."""
    from mjlab.rl import MjlabOnPolicyRunner, RslRlVecEnvWrapper

    from humi.datasets import MotionLibrary
    from humi.lowlevel import mdp
    from humi.lowlevel.task import humi_tracking_rl_cfg

    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise HumiError(f"{checkpoint}: no such checkpoint")
    library = MotionLibrary(motions) if Path(motions).is_dir() else None
    count = len(library) if library is not None else 1
    device = str(pick_device(device))
    student_meta = _student_metadata(checkpoint)
    student = None
    if student_meta is not None:
        obs = student_meta["observation"]
        student = StudentObservationConfig.from_metadata(obs)
    with contextlib.redirect_stdout(sys.stderr):
        env, _ = make_env(motions, num_envs or count, device, play=True, student=student)
    agent = humi_tracking_rl_cfg()
    agent.logger = "tensorboard"
    wrapped = RslRlVecEnvWrapper(env, clip_actions=agent.clip_actions)
    if student is not None:
        from humi.lowlevel.export import load_student

        model, _ = load_student(checkpoint)
        policy = model.to(device)
    else:
        # rsl-rl prints the networks on stdout; keep stdout for the result (--json).
        with contextlib.redirect_stdout(sys.stderr):
            runner = MjlabOnPolicyRunner(wrapped, asdict(agent), None, device)
            try:
                runner.load(str(checkpoint), map_location=device)
            except Exception as exc:  # torch/rsl-rl raise many types for a wrong file
                raise HumiError(f"{checkpoint}: not a Humi-Tracking-G1 checkpoint ({exc})"
                                ) from None
        policy = runner.get_inference_policy(device=device)
    cmd = env.command_manager.get_term("motion")
    # Environment i tracks motion i % count from its first frame.
    cmd = env.command_manager.get_term("motion")
    n = env.num_envs
    ids = torch.arange(n, device=cmd.device)
    first = cmd.motion_starts[ids % count]
    env.reset()
    cmd.start_at(ids, first)
    env.sim.forward()
    cmd.update_relative_body_poses()
    cmd.completions.zero_()
    horizon = int((cmd.motion_end(first) - first).max()) if max_steps is None else max_steps
    pos_err, rot_err, mpjpe = [], [], []
    failed = torch.zeros(n, dtype=torch.bool, device=cmd.device)
    obs = wrapped.get_observations()
    with torch.inference_mode():
        for _ in range(horizon + 1):
            obs, _, dones, _ = wrapped.step(policy(obs))
            done_tracking = cmd.completions > 0
            failed |= dones.bool() & ~done_tracking
            live = ~failed & ~done_tracking
            if not live.any():
                break
            p, q = mdp.ee_tracking_error(env)
            pos_err.append(p[live].flatten().cpu().numpy())
            rot_err.append(q[live].flatten().cpu().numpy())
            mpjpe.append((cmd.body_pos_relative_w - cmd.robot_body_pos_w).norm(dim=-1)
                         .mean(-1)[live].cpu().numpy())
    tracked = ((cmd.completions > 0) & ~failed)[:count].float().mean().item()
    env.close()
    if not pos_err:
        raise HumiError("no step was tracked: every environment failed at its first step "
                        "(nothing to report)")
    pe, re, mp = np.concatenate(pos_err), np.degrees(np.concatenate(rot_err)), np.concatenate(
        mpjpe)
    if not (np.isfinite(pe).all() and np.isfinite(re).all() and np.isfinite(mp).all()):
        raise HumiError("the tracking errors are not finite (the simulation diverged: a "
                        "motion or the policy produces NaN); no figures reported")
    return {"checkpoint": str(checkpoint), "policy": "student" if student else "teacher",
            "motions": count,
            **mean_p95(pe, "ee_position", "mm", 1000.0), **mean_p95(re, "ee_rotation", "deg"),
            "mpjpe_mm": float(1000 * mp.mean()), "tracked_to_end": tracked}
