"""``humi train highlevel`` and ``humi eval highlevel``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from humi.cliutil import nonnegative_float, nonnegative_int, positive_float, positive_int
from humi.robot import INTERFACES


def add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "highlevel",
        help="train the flow-matching policy on a high-level zarr dataset",
        description="Flow-matching diffusion policy (conditional 1-D U-Net, FiLM) on a timm "
        "vision backbone; defaults are the paper's table: 2 cameras at 224x224 and horizon 1, "
        "lower-body joint angles at horizon 3, 48 actions at 20 Hz, AdamW 3e-4 (backbone "
        "3e-5), 200 epochs, batch 256, 10 Euler steps at inference. Weights are never "
        "downloaded: --backbone-weights FILE, or the local Hugging Face cache (looked up on "
        "disk); without them training stops unless --random-init. Multi-GPU: launch with "
        "`torchrun --nproc-per-node N -m humi.cli train highlevel ...`.",
    )
    p.add_argument("--dataset", type=Path, required=True, metavar="DATASET.zarr")
    p.add_argument("--out", type=Path, default=Path("runs/highlevel"), metavar="RUN_DIR")
    p.add_argument("--backbone", default="vit_base_patch14_dinov2.lvd142m",
                   help="any timm model name (default %(default)s)")
    p.add_argument("--backbone-weights", default=None, metavar="FILE|cache",
                   help="a local weights file, or 'cache' (the default: the local Hugging "
                   "Face cache, looked up on disk only); without weights training stops")
    p.add_argument("--random-init", action="store_true",
                   help="start the backbone from random weights (not the paper's model: "
                   "tests, timing, ablations); the checkpoint records where it started")
    p.add_argument("--backbone-kwargs", type=json.loads, default={}, metavar="JSON",
                   help="extra timm.create_model arguments, e.g. '{\"depth\": 2}'")
    p.add_argument("--image-size", type=positive_int, default=224,
                   help="backbone input size")
    p.add_argument("--down-dims", type=lambda t: tuple(int(x) for x in t.split(",")),
                   default=(256, 512, 1024), metavar="A,B,C", help="U-Net widths")
    p.add_argument("--epochs", type=positive_int, default=200)
    p.add_argument("--batch-size", type=positive_int, default=256)
    p.add_argument("--lr", type=positive_float, default=3e-4)
    p.add_argument("--backbone-lr", type=nonnegative_float, default=3e-5,
                   help="0 freezes the backbone's weights in effect")
    p.add_argument("--interface", choices=sorted(INTERFACES), default="ee_pelvis",
                   help="keypoints the policy commands (default grippers + pelvis)")
    p.add_argument("--workers", type=nonnegative_int, default=4,
                   help="data-loader processes (0: load in the training process)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:1, ...")
    p.add_argument("--seed", type=int, default=42)
    p.add_argument("--checkpoint-every", type=positive_int, default=10, metavar="EPOCHS")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help="stop after N steps (smoke)")
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR's latest checkpoint")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_train)


def add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "highlevel",
        help="action error of a high-level checkpoint on held-out windows, and its latency",
        description="Predicts chunks for dataset windows (the checkpoint's held-out episodes "
        "when they exist, else every episode), decodes them against the demonstration's "
        "reference and reports per keypoint the position (mm) and rotation (deg) error over "
        "the chunk, the gripper-width error, and the time per chunk.",
    )
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--dataset", type=Path, required=True)
    p.add_argument("--windows", type=positive_int, default=256)
    p.add_argument("--all-episodes", action="store_true", help="not only the held-out ones")
    p.add_argument("--device", default="auto")
    p.add_argument("--bf16", action="store_true", help="bfloat16 inference")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_run_eval)


def _run_train(args: argparse.Namespace) -> int:
    import sys

    from humi.highlevel.actions import ActionConfig
    from humi.highlevel.policy import PolicyConfig
    from humi.highlevel.train import TrainConfig, train

    config = TrainConfig(
        dataset=str(args.dataset), out=str(args.out), epochs=args.epochs,
        batch_size=args.batch_size, lr=args.lr, backbone_lr=args.backbone_lr,
        seed=args.seed, num_workers=args.workers, device=args.device,
        checkpoint_every=args.checkpoint_every, resume=args.resume, max_steps=args.max_steps,
        policy=PolicyConfig(backbone=args.backbone, backbone_weights=args.backbone_weights,
                            random_init=args.random_init,
                            backbone_kwargs=args.backbone_kwargs, image_size=args.image_size,
                            down_dims=args.down_dims),
        actions=ActionConfig(keypoints=INTERFACES[args.interface]))
    summary = train(config, progress=not args.no_progress and sys.stderr.isatty())
    losses = summary["epoch_losses"]
    trend = f"loss {losses[0]:.4f} -> {losses[-1]:.4f}" if losses else "no epoch left to run"
    print(f"trained {summary['steps']} steps; {trend}; checkpoint {summary['checkpoint']}; "
          f"held-out episodes {summary['val_episodes']}")
    return 0


def _run_eval(args: argparse.Namespace) -> int:
    from humi.highlevel.inference import Policy, evaluate

    policy = Policy.load(args.checkpoint, device=args.device, bf16=args.bf16)
    episodes = None
    if args.all_episodes:
        from humi.datasets import HighLevelDataset

        episodes = list(range(HighLevelDataset(args.dataset).num_episodes))
    result = evaluate(policy, args.dataset, episodes, max_windows=args.windows)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['windows']} windows of episodes {result['episodes']}:")
    for k, m in result["keypoints"].items():
        print(f"  {k:14s} position {m['position_mean_mm']:7.1f} mm (p95 "
              f"{m['position_p95_mm']:7.1f}), rotation {m['rotation_mean_deg']:5.1f} deg")
    lat = result["latency"]
    print(f"  gripper width {result['gripper_width_mean_mm']:.1f} mm; latency per chunk "
          f"{lat['mean_ms']:.1f} ms (p95 {lat['p95_ms']:.1f}) on {result['device']}")
    return 0
