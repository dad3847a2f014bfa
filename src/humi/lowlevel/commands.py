"""``humi train lowlevel`` and ``humi eval lowlevel``."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from humi.errors import HumiError


def add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lowlevel",
        help="train the whole-body tracking teacher (mjlab Humi-Tracking-G1, rsl-rl PPO)",
        description="PPO on Humi-Tracking-G1 over every motion file of --motions (humi "
        "process's DATASET/motions): the paper's rewards, adaptive end-effector tolerance "
        "and curriculum (over PPO iterations 10,000-15,000), variable-speed playback, reset "
        "pose shift and domain randomisation. TensorBoard logs and model_<iteration>.pt in "
        "RUN_DIR. On CPU it is a smoke test (about 100 env-steps/s here); train on a GPU.",
    )
    p.add_argument("--motions", type=Path, required=True, metavar="DIR")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--max-iterations", type=int, default=30_000)
    p.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:1, ...")
    p.add_argument("--out", type=Path, default=Path("runs/lowlevel"), metavar="RUN_DIR")
    p.add_argument("--save-interval", type=int, default=500, metavar="ITERATIONS")
    p.add_argument("--seed", type=int, default=42)
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR's latest checkpoint")
    p.add_argument("--gpus", type=int, default=1,
                   help="GPUs on this host (one worker each, torchrunx as mjlab does)")
    p.set_defaults(func=_run_train)


def add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lowlevel",
        help="tracking error of a teacher checkpoint on motion files",
        description="Each motion tracked once from its first frame by the deterministic "
        "policy in the play variant (no pushes or reset noise, speed 1): gripper TCP "
        "position (mm) and rotation (deg) error, mean and p95, whole-body MPJPE (mm) and the "
        "fraction of motions tracked to their end without a termination.",
    )
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--motions", type=Path, required=True)
    p.add_argument("--device", default="cpu")
    p.add_argument("--max-steps", type=int, default=None, help="stop after N control steps")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_run_eval)


def _run_train(args: argparse.Namespace) -> int:
    from humi.lowlevel.train import LowLevelTrainConfig, train_lowlevel

    if args.num_envs < 1 or args.max_iterations < 1:
        raise HumiError("--num-envs and --max-iterations must be at least 1")
    last = train_lowlevel(LowLevelTrainConfig(
        motions=str(args.motions), out=str(args.out), num_envs=args.num_envs,
        max_iterations=args.max_iterations, device=args.device, seed=args.seed,
        resume=args.resume, save_interval=args.save_interval, gpus=args.gpus))
    print(f"trained; checkpoint {last}")
    return 0


def _run_eval(args: argparse.Namespace) -> int:
    from humi.lowlevel.train import evaluate_lowlevel

    # mjlab, warp and rsl-rl print progress on stdout; stdout is for the result.
    with contextlib.redirect_stdout(sys.stderr):
        result = evaluate_lowlevel(args.checkpoint, str(args.motions), device=args.device,
                                   max_steps=args.max_steps)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{result['motions']} motion(s): gripper TCP {result['ee_position_mean_mm']:.1f} mm "
              f"(p95 {result['ee_position_p95_mm']:.1f}), {result['ee_rotation_mean_deg']:.1f} "
              f"deg; MPJPE {result['mpjpe_mm']:.1f} mm; tracked to the end "
              f"{100 * result['tracked_to_end']:.0f}%")
    return 0
