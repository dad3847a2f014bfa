"""Teacher training: rsl-rl PPO through mjlab's runner.

``humi train lowlevel`` builds ``Humi-Tracking-G1`` on a directory of motion files, wraps it
for rsl-rl (:class:`mjlab.rl.RslRlVecEnvWrapper`) and runs mjlab's on-policy runner (PPO,
512-256-128 ELU actor and critic, 24 steps per environment and iteration: mjlab's G1 tracking
settings). TensorBoard logs and ``model_<iteration>.pt`` checkpoints go to ``RUN_DIR``;
``resume`` continues the latest one, curricula included (the runner restores the environment
step counter). ``gpus > 1`` launches one worker per GPU the way mjlab's own launcher does
(torchrunx; rsl-rl's runner does the all-reduce).

Its evaluation is :mod:`humi.lowlevel.tracking_eval`, the checkpoint files
:mod:`humi.lowlevel.checkpoint`.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch

from humi.devices import pick_device
from humi.errors import ConfigError, HumiError, MissingDependencyError
from humi.lowlevel.checkpoint import latest_checkpoint
from humi.lowlevel.config import LowLevelTrainConfig


def train_lowlevel(config: LowLevelTrainConfig) -> Path:
    """Train the teacher; returns the last checkpoint."""
    from dataclasses import replace

    # Every check that can refuse runs before the first change on disk (the motion links).
    launch = _launched(config)
    if launch:
        _check_devices(config)
    _check_resume(config)
    config = replace(config, motions=(config.motion_source(),))  # several folders: one
    return _launch_multi_gpu(config) if launch else _train_one(config)


MAX_HOSTS_SHOWN = 8
"""A refusal names at most this many of the hosts it was given."""


def _launched(config: LowLevelTrainConfig) -> bool:
    """Workers are launched (torchrunx) for several GPUs or any host but this machine."""
    return config.gpus > 1 or tuple(config.hosts) != ("localhost",)


def _check_devices(config: LowLevelTrainConfig) -> None:
    found = torch.cuda.device_count()
    if found < config.gpus or found == 0:
        hosts = list(config.hosts)
        shown = ",".join(hosts[:MAX_HOSTS_SHOWN]) + (
            f",... ({len(hosts)} hosts)" if len(hosts) > MAX_HOSTS_SHOWN else "")
        where = f" on each of --hosts {shown}" if hosts != ["localhost"] else ""
        raise MissingDependencyError(
            f"--gpus {config.gpus}{where}: only {found} CUDA devices here; rsl-rl's "
            "multi-process training runs on NCCL, so every worker needs a CUDA GPU")


def _check_resume(config: LowLevelTrainConfig) -> None:
    if config.resume and latest_checkpoint(Path(config.out)) is None:
        raise ConfigError(f"--resume: no checkpoint in {config.out}")


def _launch_multi_gpu(config: LowLevelTrainConfig) -> Path:
    """One worker process per GPU on each of ``hosts``, as mjlab's own launcher does
    (torchrunx: it reaches the other hosts over SSH, with this Python environment at the same
    path there; no process group of ours: rsl-rl's runner starts it from WORLD_SIZE/RANK, on
    NCCL, so GPUs only). Not run on this project's CPU-only machine."""
    import os

    import torchrunx

    os.environ.setdefault("TORCHRUNX_LOG_DIR", str(Path(config.out) / "torchrunx"))
    torchrunx.Launcher(hostnames=list(config.hosts), workers_per_host=config.gpus, backend=None,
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

    from humi.lowlevel.task import humi_tracking_rl_cfg, make_env

    device = str(pick_device(config.device))
    env, _ = make_env(config.motion_source(), config.num_envs, device, seed=config.seed)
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
            raise ConfigError(f"--resume: no checkpoint in {out}")
        runner.load(str(latest))
    runner.learn(num_learning_iterations=config.max_iterations, init_at_random_ep_len=True)
    last = out / f"model_{runner.current_learning_iteration}.pt"
    runner.save(str(last))
    env.close()
    return last
