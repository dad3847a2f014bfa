"""Training the high-level policy (``humi train highlevel``).

AdamW at 3e-4 for the U-Net and 3e-5 for the vision backbone (weight decay 1e-6, Diffusion
Policy's), linear warm-up over ``warmup_steps`` then cosine decay to zero at the last step;
EMA weights (the ones evaluated and deployed); image augmentation at training time (a random
crop of 95% of the side resized back, colour jitter: UMI's), a centre crop at evaluation;
episodes split into training and held-out sets by a seeded shuffle; seeds for Python, NumPy
and torch; TensorBoard scalars (loss, learning rates) under ``RUN_DIR/tensorboard``;
checkpoints ``RUN_DIR/checkpoints/latest.pt`` every ``checkpoint_every`` epochs and at the end,
resumed with ``resume=True``; multi-GPU when launched by ``torchrun`` (DDP, one process per
GPU, a DistributedSampler; only rank 0 writes).
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from humi.devices import pick_device
from humi.errors import ConfigError, HumiError, InputError
from humi.highlevel.actions import ActionConfig
from humi.highlevel.config import PolicyConfig, TrainConfig
from humi.highlevel.flow_policy import EMA, FlowMatchingPolicy, backbone_origin
from humi.highlevel.samples import Normalizer, PolicyDataset
from humi.schema import check_schema

CHECKPOINT_SCHEMA = "humi.highlevel_checkpoint/1"


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def split_episodes(count: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Held-out episodes by a seeded shuffle; at least one for training."""
    order = np.random.default_rng(seed).permutation(count).tolist()
    n_val = min(count - 1, round(val_fraction * count)) if count > 1 else 0
    return sorted(order[n_val:]), sorted(order[:n_val])


def prepare_images(images: torch.Tensor, train: bool, augment: bool = True) -> torch.Tensor:
    """``(B, C, S, S, 3)`` uint8 to ``(B, C, 3, S, S)`` floats in [0, 1]: a random 95% crop
    and colour jitter when training (one draw per image), the centre crop otherwise."""
    from torchvision.transforms import v2

    x = images.permute(0, 1, 4, 2, 3).float() / 255.0
    b, c, _, s, _ = x.shape
    crop = round(0.95 * s)
    flat = x.reshape(b * c, 3, s, s)
    if train and augment:
        jitter = v2.ColorJitter(brightness=0.3, contrast=0.4, saturation=0.5, hue=0.08)
        out = torch.empty_like(flat)
        for i in range(len(flat)):
            top, left = (int(v) for v in torch.randint(0, s - crop + 1, (2,)))
            patch = flat[i:i + 1, :, top:top + crop, left:left + crop]
            patch = torch.nn.functional.interpolate(patch, size=s, mode="bilinear",
                                                    antialias=True, align_corners=False)
            out[i] = jitter(patch[0])
        flat = out
    else:
        m = (s - crop) // 2
        flat = torch.nn.functional.interpolate(flat[:, :, m:m + crop, m:m + crop], size=s,
                                               mode="bilinear", antialias=True,
                                               align_corners=False)
    return flat.clamp(0, 1).reshape(b, c, 3, s, s)


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warm-up to 1 over ``warmup`` steps, then cosine to 0 at ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def save_checkpoint(path: Path, **state) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    torch.save({"schema": CHECKPOINT_SCHEMA, **state}, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location=device, weights_only=False)
    except Exception as exc:  # torch raises many types for a bad file
        raise InputError(f"{path}: not a readable checkpoint ({exc})") from None
    check_schema(state.get("schema") if isinstance(state, dict) else None, CHECKPOINT_SCHEMA,
                 path, "a humi high-level checkpoint", "train one with humi train highlevel")
    return state


def configs_from_state(state: dict) -> tuple[PolicyConfig, ActionConfig]:
    p = dict(state["policy_config"])
    p["down_dims"] = tuple(p["down_dims"])
    p["backbone_weights"] = None  # the checkpoint holds the trained backbone
    p["random_init"] = True
    a = dict(state["action_config"])
    a["keypoints"] = tuple(a["keypoints"])
    return PolicyConfig(**p), ActionConfig(**a)


@dataclass
class _Process:
    """This process's place in the run: one process, or one rank under ``torchrun``."""

    device: torch.device
    rank: int = 0
    distributed: bool = False

    @classmethod
    def start(cls, config: TrainConfig) -> _Process:
        if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
            return cls(pick_device(config.device))
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        local = int(os.environ.get("LOCAL_RANK", "0"))
        device = torch.device(f"cuda:{local}" if torch.cuda.is_available() else "cpu")
        if device.type == "cuda":
            torch.cuda.set_device(device)
        return cls(device, int(os.environ.get("RANK", "0")), True)


@dataclass
class _Data:
    """The episode split, the normalisers fitted on the training episodes, the training
    set, and what deployment must reproduce of the data (the cameras' view, the keypoints'
    frame)."""

    train_episodes: list[int]
    val_episodes: list[int]
    action_norm: Normalizer
    proprio_norm: Normalizer
    dataset: PolicyDataset
    image_view: dict
    keypoints_convention: dict | None
    prompts: list[dict]
    """Each episode's dataset, number there and prompt (the task it carries)."""


@dataclass
class _Run:
    """The state a checkpoint holds, and the step and epoch it has reached."""

    config: TrainConfig
    policy: PolicyConfig
    data: _Data
    model: FlowMatchingPolicy
    ema: EMA
    optimizer: torch.optim.Optimizer
    origin: str
    epoch: int = 0
    step: int = 0

    def state(self, epoch: int) -> dict:
        """What :func:`save_checkpoint` writes after ``epoch``."""
        d, config = self.data, self.config
        return {"policy_config": asdict(self.policy), "action_config": asdict(config.actions),
                "train_config": asdict(config), "action_norm": d.action_norm.state(),
                "proprio_norm": d.proprio_norm.state(), "model": self.model.state_dict(),
                "ema": self.ema.model.state_dict(), "ema_step": self.ema.step,
                "optimizer": self.optimizer.state_dict(), "epoch": epoch, "step": self.step,
                "train_episodes": d.train_episodes, "val_episodes": d.val_episodes,
                "dataset": [str(d) for d in config.dataset],
                "episode_prompts": d.prompts, "backbone_origin": self.origin,
                "image_view": d.image_view, "keypoints_convention": d.keypoints_convention}

    def restore(self, state: dict) -> None:
        """Continue from a checkpoint: weights, EMA, optimizer, the epoch after its last."""
        self.model.load_state_dict(state["model"])
        self.ema.model.load_state_dict(state["ema"])
        self.ema.step = state["ema_step"]
        self.optimizer.load_state_dict(state["optimizer"])
        self.epoch, self.step = state["epoch"] + 1, state["step"]


def train(config: TrainConfig, progress: bool = True) -> dict:
    """Train; returns a summary (losses per epoch, steps, checkpoint path)."""
    from torch.utils.data import DataLoader

    process = _Process.start(config)
    seed_everything(config.seed + process.rank)
    out = Path(config.out)
    ckpt_path = out / "checkpoints" / "latest.pt"
    resume_state = _resume_state(config, ckpt_path)
    data = _data(config, resume_state)
    run = _build(config, data, resume_state, process.device)
    sampler = (torch.utils.data.distributed.DistributedSampler(data.dataset, seed=config.seed)
               if process.distributed else None)
    loader = DataLoader(data.dataset, batch_size=config.batch_size, shuffle=sampler is None,
                        sampler=sampler, num_workers=config.num_workers, drop_last=False,
                        generator=torch.Generator().manual_seed(config.seed),
                        persistent_workers=config.num_workers > 0)
    total = config.epochs * len(loader)
    if config.max_steps is not None:
        total = min(total, config.max_steps)
    net = (torch.nn.parallel.DistributedDataParallel(
        run.model, device_ids=[process.device] if process.device.type == "cuda" else None)
        if process.distributed else run.model)
    fresh = not config.resume and not (out / "config.json").exists()
    writer = _writer(config, out) if process.rank == 0 else None
    try:
        return _loop(config, process, run, net, loader, sampler, data, total, writer, progress,
                     ckpt_path)
    except HumiError:
        if fresh and writer is not None and not ckpt_path.exists():
            # A refusal before the first checkpoint leaves no half-made run behind.
            writer.close()
            (out / "config.json").unlink(missing_ok=True)
            shutil.rmtree(out / "tensorboard", ignore_errors=True)
        raise


def _loop(config: TrainConfig, process: _Process, run: _Run, net: torch.nn.Module, loader,
          sampler, data: _Data, total: int, writer, progress: bool, ckpt_path: Path) -> dict:
    """The epochs, checkpoints and the summary of :func:`train`."""
    from tqdm import tqdm

    losses: list[float] = []
    bar = tqdm(total=total, initial=run.step, desc="train highlevel", unit="step",
               disable=not progress or process.rank != 0)
    epoch = run.epoch
    while epoch < config.epochs and run.step < total:
        if sampler is not None:
            sampler.set_epoch(epoch)
        losses.append(_train_epoch(run, net, loader, total, process.device, writer, bar,
                                   epoch))
        if writer is not None:
            writer.add_scalar("train/epoch_loss", losses[-1], epoch)
        if process.rank == 0 and ((epoch + 1) % config.checkpoint_every == 0):
            save_checkpoint(ckpt_path, **run.state(epoch))
        epoch += 1
    bar.close()
    if process.rank == 0:
        # The last epoch that ran (a resume starts after it).
        save_checkpoint(ckpt_path, **run.state(epoch - 1))
        writer.close()
    world = 1
    if process.distributed:
        _check_replicas(run.model)
        world = torch.distributed.get_world_size()
        torch.distributed.destroy_process_group()
    return {"epoch_losses": losses, "steps": run.step, "checkpoint": str(ckpt_path),
            "train_episodes": data.train_episodes, "val_episodes": data.val_episodes,
            "rank": process.rank, "world_size": world}


def _check_replicas(model: torch.nn.Module) -> None:
    """Every rank must end with the same weights (DDP averages the gradients of each step
    over the ranks, which saw different windows); a checksum's smallest and largest value
    over the ranks, compared once at the end."""
    total = torch.stack([p.detach().double().sum() for p in model.parameters()]).sum()
    lo, hi = total.clone(), total.clone()
    torch.distributed.all_reduce(lo, torch.distributed.ReduceOp.MIN)
    torch.distributed.all_reduce(hi, torch.distributed.ReduceOp.MAX)
    if not torch.isclose(lo, hi, rtol=1e-10, atol=1e-10):
        raise HumiError(f"the ranks' weights differ after training ({lo.item()} vs "
                        f"{hi.item()}): the gradients were not averaged")


def _resume_state(config: TrainConfig, ckpt_path: Path) -> dict | None:
    """The checkpoint to continue with ``resume``; refuses to start over an existing run."""
    if config.resume:
        if not ckpt_path.exists():
            raise ConfigError(f"--resume: no checkpoint at {ckpt_path}")
        return load_checkpoint(ckpt_path)
    if ckpt_path.exists():
        raise ConfigError(f"{config.out} already holds a run ({ckpt_path}): --resume continues "
                        "it; choose another --out for a new one")
    return None


def _data(config: TrainConfig, resume_state: dict | None) -> _Data:
    """The split and normalisers (a resumed run's own, else drawn and fitted now: statistics
    from the training episodes only) and the training set."""
    if resume_state is not None:
        train_eps, val_eps = resume_state["train_episodes"], resume_state["val_episodes"]
        action_norm = Normalizer.from_state(resume_state["action_norm"])
        proprio_norm = Normalizer.from_state(resume_state["proprio_norm"])
    else:
        if not config.dataset:
            raise ConfigError("no dataset: give --dataset DATASET/highlevel.zarr (or several)")
        probe = PolicyDataset(list(config.dataset), config.actions)
        train_eps, val_eps = split_episodes(probe.data.num_episodes, config.val_fraction,
                                            config.seed)
        fitted = PolicyDataset(list(config.dataset), config.actions, train_eps)
        action_norm, proprio_norm = fitted.action_norm, fitted.proprio_norm
    dataset = PolicyDataset(list(config.dataset), config.actions, train_eps,
                            config.policy.proprio_horizon, action_norm, proprio_norm)
    data = dataset.data
    prompts = []
    for e in range(data.num_episodes):
        part, local = data.locate(e)
        prompts.append({"dataset": str(part.path), "episode": local, "prompt": data.prompt(e)})
    conventions = {json.dumps(p.attrs.get("keypoints_convention"), sort_keys=True)
                   for p in data.parts}
    frames = {str((p.attrs.get("keypoints_convention") or {}).get("frame")) for p in data.parts}
    if len(frames) > 1:
        raise InputError(f"the datasets' keypoints are in different frames ({sorted(frames)}): "
                        "train on datasets processed alike (all calibrated)")
    convention = data.attrs.get("keypoints_convention") if len(conventions) == 1 else {
        "frame": "robot"}  # each dataset's demonstrators keep their own pelvis scales
    return _Data(train_eps, val_eps, action_norm, proprio_norm, dataset,
                 dict(data.attrs.get("image", {})), convention, prompts)


def _build(config: TrainConfig, data: _Data, resume_state: dict | None,
           device: torch.device) -> _Run:
    """The policy (its action shape from the action config), its EMA and AdamW with the
    backbone's own learning rate; restored from ``resume_state`` when given."""
    pconf = config.policy
    pconf.action_dim, pconf.horizon = config.actions.dim, config.actions.horizon
    if resume_state is not None:  # its weights come from the checkpoint
        origin = resume_state.get("backbone_origin", "unrecorded")
        pconf = replace(pconf, random_init=True, backbone_weights=None)
    else:
        origin = backbone_origin(pconf)
        if origin == "random":
            print("humi: warning: the backbone starts from random weights (--random-init): "
                  "not the paper's pretrained DINOv2", file=sys.stderr)
    model = FlowMatchingPolicy(pconf).to(device)
    backbone = list(model.encoder.parameters())
    rest = [p for n, p in model.named_parameters() if not n.startswith("encoder.")]
    # The fused kernel: one pass over all parameters (5x faster than the loop on a CPU).
    optimizer = torch.optim.AdamW([{"params": rest, "lr": config.lr},
                                   {"params": backbone, "lr": config.backbone_lr}],
                                  weight_decay=config.weight_decay,
                                  fused=device.type in ("cpu", "cuda"))
    run = _Run(config, pconf, data, model, EMA(model), optimizer, origin)
    if resume_state is not None:
        run.restore(resume_state)
    return run


def _writer(config: TrainConfig, out: Path):
    """TensorBoard's writer under ``out``, with the run's config beside it."""
    from torch.utils.tensorboard import SummaryWriter

    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(asdict(config), indent=2, default=str))
    return SummaryWriter(str(out / "tensorboard"))


def _train_epoch(run: _Run, net: torch.nn.Module, loader, total: int, device: torch.device,
                 writer, bar, epoch: int) -> float:
    """One pass over ``loader`` (stopping at step ``total``); returns the mean loss."""
    config, optimizer = run.config, run.optimizer
    base_lrs = (config.lr, config.backbone_lr)
    net.train()
    epoch_loss, count = 0.0, 0
    for batch in loader:
        if run.step >= total:
            break
        for group, base in zip(optimizer.param_groups, base_lrs, strict=True):
            group["lr"] = base * lr_factor(run.step, config.warmup_steps, total)
        images = prepare_images(batch["images"].to(device), True, config.augment)
        # Through forward (the loss), so DDP all-reduces the gradients.
        loss = net(images, batch["proprio"].to(device), batch["actions"].to(device))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        run.ema.update(run.model)
        run.step += 1
        value = float(loss.detach())
        epoch_loss += value * len(images)
        count += len(images)
        if writer is not None:
            writer.add_scalar("train/loss", value, run.step)
            writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], run.step)
            writer.add_scalar("train/backbone_lr", optimizer.param_groups[1]["lr"], run.step)
        bar.update()
        bar.set_postfix(loss=f"{value:.4f}", epoch=epoch)
    return epoch_loss / max(count, 1)
