"""The high-level policy's and its training's configurations: every default written once,
here (the paper's table). ``humi train highlevel``'s options are generated from these fields
(:mod:`humi.cli.config_arguments`), their docstrings its help. Importing this module loads
neither torch nor timm.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from humi.highlevel.actions import ActionConfig
from humi.parsers import (
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    unit_fraction,
)

DEFAULT_BACKBONE = "vit_base_patch14_dinov2.lvd142m"


def comma_ints(text: str) -> tuple[int, ...]:
    """``256,512,1024`` as a tuple of positive whole numbers."""
    return tuple(positive_int(part) for part in text.split(","))


@dataclass
class PolicyConfig:
    backbone: str = DEFAULT_BACKBONE
    """Any timm model name (DINOv2 ViT-B/14, the paper's)."""
    backbone_weights: str | None = None
    """A local weights file (.pth/.bin/.safetensors) or "cache" (the local Hugging Face
    cache, offline); None looks in the cache too, and stops when they are not there."""
    random_init: bool = False
    """Start the backbone from random weights instead (not the paper's model: for tests,
    timing and ablations; a checkpoint's own weights are loaded this way)."""
    backbone_kwargs: dict = field(default_factory=dict, metadata={"parse": json.loads})
    """Extra timm.create_model arguments as JSON, e.g. '{"depth": 2}' (tests use a tiny ViT
    at a small size)."""
    image_size: int = field(default=224, metadata={"parse": positive_int})
    """Backbone input; dataset images are resized to it when they differ."""
    share_backbone: bool = True
    """One backbone for both cameras."""
    cameras: int = 2
    proprio_dim: int = 15
    proprio_horizon: int = 3
    action_dim: int = 29
    horizon: int = 48
    down_dims: tuple[int, ...] = field(default=(256, 512, 1024),
                                       metadata={"parse": comma_ints})
    """U-Net widths, comma-separated."""
    kernel_size: int = field(default=5, metadata={"parse": positive_int})
    """U-Net convolution kernel."""
    n_groups: int = field(default=8, metadata={"parse": positive_int})
    """GroupNorm groups."""
    time_embed_dim: int = field(default=128, metadata={"parse": positive_int})
    """Width of the flow time's sinusoidal embedding."""
    sampling_steps: int = field(default=10, metadata={"parse": positive_int})
    """Euler steps at inference."""


POLICY_SHAPE_FIELDS = ("cameras", "proprio_dim", "proprio_horizon", "action_dim", "horizon")
"""PolicyConfig fields that follow from the data and the actions, not options."""


@dataclass
class TrainConfig:
    dataset: tuple[str, ...] = ()
    """The high-level zarr (humi process's DATASET/highlevel.zarr), or several: their episodes
    train together (normalised over all of them; each keeps its prompt); they must share the
    rate, keypoints, cameras and image view."""
    out: str = "runs/highlevel"
    """The run folder: TensorBoard logs and checkpoints/latest.pt."""
    epochs: int = field(default=200, metadata={"parse": positive_int})
    """Passes over the training windows."""
    batch_size: int = field(default=256, metadata={"parse": positive_int})
    """Windows per optimiser step (over all GPUs)."""
    lr: float = field(default=3e-4, metadata={"parse": positive_float})
    """AdamW's learning rate for the U-Net."""
    backbone_lr: float = field(default=3e-5, metadata={"parse": nonnegative_float})
    """The vision backbone's learning rate; 0 freezes its weights in effect."""
    weight_decay: float = field(default=1e-6, metadata={"parse": nonnegative_float})
    """AdamW's weight decay."""
    warmup_steps: int = field(default=500, metadata={"parse": nonnegative_int})
    """Linear warm-up steps before the cosine decay."""
    val_fraction: float = field(default=0.1, metadata={"parse": unit_fraction})
    """Fraction of the episodes held out (at least one stays for training)."""
    seed: int = 42
    """Seed of Python, NumPy, torch and the episode split."""
    num_workers: int = field(default=4, metadata={"parse": nonnegative_int})
    """Data-loader processes (0: load in the training process)."""
    device: str = "auto"
    """auto, cpu, cuda, cuda:1, ..."""
    checkpoint_every: int = field(default=10, metadata={"parse": positive_int})
    """Epochs between checkpoints (and one at the end)."""
    resume: bool = False
    """Continue the run folder's latest checkpoint."""
    augment: bool = True
    """Random crop and colour jitter at training time."""
    max_steps: int | None = field(default=None, metadata={"parse": positive_int})
    """Stop after this many optimiser steps (smoke tests); None: all epochs."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    actions: ActionConfig = field(default_factory=ActionConfig)

    def __post_init__(self) -> None:
        if isinstance(self.dataset, str | Path):  # one dataset, given as one path
            self.dataset = (str(self.dataset),) if str(self.dataset) else ()
        self.dataset = tuple(str(d) for d in self.dataset)


@dataclass
class HighLevelEvalConfig:
    checkpoint: Path
    """A `humi train highlevel` checkpoint."""
    dataset: Path
    """The dataset to draw windows from (humi process's DATASET_DIR or its highlevel.zarr)."""
    windows: int = field(default=256, metadata={"parse": positive_int})
    """Windows to predict (drawn at random, seeded, from the chosen episodes)."""
    all_episodes: bool = False
    """Every episode, not only the checkpoint's held-out ones."""
    device: str = "auto"
    """auto, cpu, cuda or cuda:N."""
    bf16: bool = False
    """bfloat16 inference."""
    json: bool = False
    """Print the result as JSON."""
