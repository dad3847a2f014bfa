"""Environment steps per second of Humi-Tracking-G1 against mjlab's stock G1 tracking task.

    .venv/bin/python bench/lowlevel_env.py [--num-envs 64] [--steps 100] [--device cpu]
    .venv/bin/python bench/lowlevel_env.py --num-envs 4096 --device cuda:0    # the GPU figure

Both tasks are built in this process on the same motion (the bundled sample's first processed
episode, made by `make demo`, or --motion FILE) and the same number of environments, and
stepped with zero actions after a warm-up (kernel compilation excluded). Printed:
environment steps per second of each and their ratio (goal: at least 0.85 on CPU at 64
environments). HuMI's task does more per step: the variable-speed reference interpolation,
the adaptive end-effector terms, the per-body contact sensor.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MOTION = REPO / "demo_out/dataset/motions/episode_0001.npz"


def steps_per_second(cfg, device: str, steps: int) -> float:
    from mjlab.envs import ManagerBasedRlEnv

    env = ManagerBasedRlEnv(cfg=cfg, device=device)
    env.reset()
    action = torch.zeros(env.num_envs, env.action_manager.total_action_dim, device=device)
    for _ in range(10):
        env.step(action)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - start
    env.close()
    return env.num_envs * steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--motion", type=Path, default=DEFAULT_MOTION)
    args = parser.parse_args()
    if not args.motion.exists():
        raise SystemExit(f"{args.motion}: missing; run `make demo DEMO_ARGS=--no-serve` first "
                         "or pass --motion")
    import mjlab.tasks  # noqa: F401 - registers the stock tasks
    from mjlab.tasks.registry import load_env_cfg

    from humi.lowlevel.task import humi_tracking_env_cfg

    stock = load_env_cfg("Mjlab-Tracking-Flat-Unitree-G1")
    stock.commands["motion"].motion_file = str(args.motion)
    stock.scene.num_envs = args.num_envs
    humi = humi_tracking_env_cfg(motions=str(args.motion))
    humi.scene.num_envs = args.num_envs
    base = steps_per_second(stock, args.device, args.steps)
    ours = steps_per_second(humi, args.device, args.steps)
    print(f"{args.num_envs} environments on {args.device}, {args.steps} steps:")
    print(f"  Mjlab-Tracking-Flat-Unitree-G1 {base:10.0f} env-steps/s")
    print(f"  Humi-Tracking-G1               {ours:10.0f} env-steps/s")
    print(f"  ratio {ours / base:.2f} (goal >= 0.85)")


if __name__ == "__main__":
    main()
