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
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from humi.devices import pick_device
from humi.errors import HumiError
from humi.highlevel.actions import ActionConfig
from humi.highlevel.config import PolicyConfig, TrainConfig
from humi.highlevel.data import Normalizer, PolicyDataset
from humi.highlevel.flow_policy import EMA, FlowMatchingPolicy, backbone_origin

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
        raise HumiError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location=device, weights_only=False)
    except Exception as exc:  # torch raises many types for a bad file
        raise HumiError(f"{path}: not a readable checkpoint ({exc})") from None
    if not isinstance(state, dict) or state.get("schema") != CHECKPOINT_SCHEMA:
        raise HumiError(f"{path}: not a humi high-level checkpoint")
    return state


def configs_from_state(state: dict) -> tuple[PolicyConfig, ActionConfig]:
    p = dict(state["policy_config"])
    p["down_dims"] = tuple(p["down_dims"])
    p["backbone_weights"] = None  # the checkpoint holds the trained backbone
    p["random_init"] = True
    a = dict(state["action_config"])
    a["keypoints"] = tuple(a["keypoints"])
    return PolicyConfig(**p), ActionConfig(**a)


def train(config: TrainConfig, progress: bool = True) -> dict:
    """Train; returns a summary (losses per epoch, steps, checkpoint path)."""
    from torch.utils.data import DataLoader
    from tqdm import tqdm

    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    rank = int(os.environ.get("RANK", "0"))
    if distributed:
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        local = int(os.environ.get("LOCAL_RANK", "0"))
        device = torch.device(f"cuda:{local}" if torch.cuda.is_available() else "cpu")
        if device.type == "cuda":
            torch.cuda.set_device(device)
    else:
        device = pick_device(config.device)
    seed_everything(config.seed + rank)
    out = Path(config.out)
    ckpt_path = out / "checkpoints" / "latest.pt"
    resume_state = load_checkpoint(ckpt_path) if config.resume and ckpt_path.exists() else None
    if config.resume and resume_state is None:
        raise HumiError(f"--resume: no checkpoint at {ckpt_path}")
    if not config.resume and ckpt_path.exists():
        raise HumiError(f"{out} already holds a run ({ckpt_path}): --resume continues it; "
                        "choose another --out for a new one")

    probe = PolicyDataset(config.dataset, config.actions) if resume_state is None else None
    if resume_state is not None:
        train_eps, val_eps = resume_state["train_episodes"], resume_state["val_episodes"]
        action_norm = Normalizer.from_state(resume_state["action_norm"])
        proprio_norm = Normalizer.from_state(resume_state["proprio_norm"])
    else:
        train_eps, val_eps = split_episodes(probe.data.num_episodes, config.val_fraction,
                                            config.seed)
        # Statistics from the training episodes only.
        fitted = PolicyDataset(config.dataset, config.actions, train_eps)
        action_norm, proprio_norm = fitted.action_norm, fitted.proprio_norm
    dataset = PolicyDataset(config.dataset, config.actions, train_eps,
                            config.policy.proprio_horizon, action_norm, proprio_norm)
    # What the deployment must reproduce of the data: the cameras' view, the keypoints' frame.
    attrs = dataset.data.group.attrs
    image_view = dict(attrs.get("image", {}))
    keypoints_convention = attrs.get("keypoints_convention")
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
    ema = EMA(model)
    backbone = list(model.encoder.parameters())
    rest = [p for n, p in model.named_parameters() if not n.startswith("encoder.")]
    optimizer = torch.optim.AdamW([{"params": rest, "lr": config.lr},
                                   {"params": backbone, "lr": config.backbone_lr}],
                                  weight_decay=config.weight_decay)
    sampler = (torch.utils.data.distributed.DistributedSampler(dataset, seed=config.seed)
               if distributed else None)
    generator = torch.Generator().manual_seed(config.seed)
    loader = DataLoader(dataset, batch_size=config.batch_size, shuffle=sampler is None,
                        sampler=sampler, num_workers=config.num_workers, drop_last=False,
                        generator=generator, persistent_workers=config.num_workers > 0)
    steps_per_epoch = len(loader)
    total = config.epochs * steps_per_epoch
    if config.max_steps is not None:
        total = min(total, config.max_steps)
    start_epoch, step = 0, 0
    if resume_state is not None:
        model.load_state_dict(resume_state["model"])
        ema.model.load_state_dict(resume_state["ema"])
        ema.step = resume_state["ema_step"]
        optimizer.load_state_dict(resume_state["optimizer"])
        start_epoch, step = resume_state["epoch"] + 1, resume_state["step"]
    net = (torch.nn.parallel.DistributedDataParallel(model, device_ids=[device] if
           device.type == "cuda" else None) if distributed else model)
    writer = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter

        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(asdict(config), indent=2, default=str))
        writer = SummaryWriter(str(out / "tensorboard"))
    base_lrs = [config.lr, config.backbone_lr]
    losses: list[float] = []

    def state(epoch: int) -> dict:
        return {"policy_config": asdict(pconf), "action_config": asdict(config.actions),
                "train_config": asdict(config), "action_norm": action_norm.state(),
                "proprio_norm": proprio_norm.state(), "model": model.state_dict(),
                "ema": ema.model.state_dict(), "ema_step": ema.step,
                "optimizer": optimizer.state_dict(), "epoch": epoch, "step": step,
                "train_episodes": train_eps, "val_episodes": val_eps,
                "dataset": str(config.dataset), "backbone_origin": origin,
                "image_view": image_view, "keypoints_convention": keypoints_convention}

    bar = tqdm(total=total, initial=step, desc="train highlevel", unit="step",
               disable=not progress or rank != 0)
    epoch = start_epoch
    while epoch < config.epochs and step < total:
        if sampler is not None:
            sampler.set_epoch(epoch)
        net.train()
        epoch_loss, count = 0.0, 0
        for batch in loader:
            if step >= total:
                break
            for group, base in zip(optimizer.param_groups, base_lrs, strict=True):
                group["lr"] = base * lr_factor(step, config.warmup_steps, total)
            images = prepare_images(batch["images"].to(device), True, config.augment)
            # Through forward (the loss), so DDP all-reduces the gradients.
            loss = net(images, batch["proprio"].to(device), batch["actions"].to(device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            ema.update(model)
            step += 1
            epoch_loss += float(loss.detach()) * len(images)
            count += len(images)
            if writer is not None:
                writer.add_scalar("train/loss", float(loss.detach()), step)
                writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], step)
                writer.add_scalar("train/backbone_lr", optimizer.param_groups[1]["lr"], step)
            bar.update()
            bar.set_postfix(loss=f"{float(loss.detach()):.4f}", epoch=epoch)
        losses.append(epoch_loss / max(count, 1))
        if writer is not None:
            writer.add_scalar("train/epoch_loss", losses[-1], epoch)
        if rank == 0 and ((epoch + 1) % config.checkpoint_every == 0):
            save_checkpoint(ckpt_path, **state(epoch))
        epoch += 1
    bar.close()
    if rank == 0:
        # The last epoch that ran (a resume starts after it).
        save_checkpoint(ckpt_path, **state(epoch - 1))
        writer.close()
    if distributed:
        torch.distributed.destroy_process_group()
    return {"epoch_losses": losses, "steps": step, "checkpoint": str(ckpt_path),
            "train_episodes": train_eps, "val_episodes": val_eps}
