"""``humi train highlevel`` and ``humi eval highlevel``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import output_dir
from humi.highlevel.config import (
    POLICY_SHAPE_FIELDS,
    HighLevelEvalConfig,
    PolicyConfig,
    TrainConfig,
)
from humi.robot import DEFAULT_INTERFACE, INTERFACES


def add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "highlevel",
        help="train the flow-matching policy on a high-level zarr dataset",
        description="Flow-matching diffusion policy (conditional 1-D U-Net, FiLM) on a timm "
        "vision backbone; defaults are the paper's table: 2 cameras at 224x224 and horizon 1, "
        "lower-body joint angles at horizon 3, 48 actions at 20 Hz, AdamW 3e-4 (backbone "
        "3e-5), 200 epochs, batch 256, 10 Euler steps at inference. Weights are never "
        "downloaded: --backbone-weights FILE, or the local Hugging Face cache (looked up on "
        "disk); without them training stops unless --random-init. Several --dataset zarrs "
        "train together (episodes numbered through them, normalised over all, each with its "
        "prompt). Several GPUs or machines: launch with torchrun, e.g. `torchrun "
        "--nproc-per-node N -m humi.cli train highlevel ...`, or on each of M machines "
        "`torchrun --nnodes M --node-rank R --nproc-per-node N --rdzv-backend c10d "
        "--rdzv-endpoint HOST0:29500 -m humi.cli train highlevel ...` (docs/highlevel.md).",
    )
    add_config_arguments(p, TrainConfig, skip=("policy", "actions"), metavars={
        "dataset": "DATASET.zarr", "out": "RUN_DIR", "checkpoint_every": "EPOCHS"},
        required=("dataset",))
    add_config_arguments(p, PolicyConfig, skip=POLICY_SHAPE_FIELDS, metavars={
        "backbone_weights": "FILE|cache", "backbone_kwargs": "JSON", "down_dims": "A,B,C"})
    p.add_argument("--interface", choices=sorted(INTERFACES), default=DEFAULT_INTERFACE,
                   help="keypoints the policy commands (default ee_pelvis: grippers + pelvis)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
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
    add_config_arguments(p, HighLevelEvalConfig, metavars={"dataset": "DATASET_DIR",
                                                           "windows": "N"})
    p.set_defaults(func=_run_eval)


def _run_train(args: argparse.Namespace) -> int:
    import sys

    from humi.highlevel.actions import ActionConfig
    from humi.highlevel.training import train

    config = config_from_args(TrainConfig, args, policy=config_from_args(PolicyConfig, args),
                              actions=ActionConfig(keypoints=INTERFACES[args.interface]))
    output_dir(Path(config.out), *map(Path, config.dataset), fresh=None if config.resume else
               "a new training run (--resume continues the one there)")
    summary = train(config, progress=not args.no_progress and sys.stderr.isatty())
    losses = summary["epoch_losses"]
    trend = f"loss {losses[0]:.4f} -> {losses[-1]:.4f}" if losses else "no epoch left to run"
    ranks = (f"rank {summary['rank']} of {summary['world_size']} (weights equal on every "
             "rank): " if summary["world_size"] > 1 else "")
    # One write of a whole line: under torchrun every rank prints into the same pipe, and a
    # line split over two writes interleaves with another rank's.
    sys.stdout.flush()
    print(f"{ranks}trained {summary['steps']} steps; {trend}; checkpoint "
          f"{summary['checkpoint']}; held-out episodes {summary['val_episodes']}", flush=True)
    return 0


def _run_eval(args: argparse.Namespace) -> int:
    from humi.highlevel.inference import Policy, evaluate

    config = config_from_args(HighLevelEvalConfig, args)
    policy = Policy.load(config.checkpoint, device=config.device, bf16=config.bf16)
    episodes = None
    if config.all_episodes:
        from humi.datasets import HighLevelDataset

        episodes = list(range(HighLevelDataset(config.dataset).num_episodes))
    result = evaluate(policy, config.dataset, episodes, max_windows=config.windows)
    if config.json:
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
