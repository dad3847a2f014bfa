r"""The high-level policy network: a timm vision backbone, a conditional 1-D U-Net, flow matching.

**Observation encoder.** Each camera image (224 × 224 RGB, normalised with the backbone's own
mean and std) goes through one timm backbone (shared by both cameras by default; default
``vit_base_patch14_dinov2.lvd142m``, its pooled feature: the class token); the features of
both cameras and the normalised lower-body joint angles of the last 3 steps are concatenated
into the global condition :math:`c`.

**Denoiser.** A conditional temporal U-Net over the ``(H, D)`` action chunk (Diffusion
Policy's): 1-D convolution residual blocks (Conv-GroupNorm-Mish, kernel 5) at widths 256, 512,
1024, down- and up-sampled by 2, each block modulated by FiLM,
:math:`h \leftarrow (1 + \gamma(z))\, h + \beta(z)` with :math:`z = [\mathrm{emb}(\tau), c]`
(a sinusoidal embedding of the flow time); one addition to Diffusion Policy's network, a
direct per-dimension path from the input, :math:`v \mathrel{+}= g(z) \odot x_\tau` (zero at
initialisation), since the velocity of a sharp target, :math:`(x_1 - x_\tau)/(1-\tau)`, is
linear in :math:`x_\tau`, which the normalised convolutions alone learn slowly.

**Flow matching** (the linear path): with noise :math:`x_0 \sim N(0, I)`, data :math:`x_1`
(the normalised chunk) and :math:`\tau \sim U[0, 1]`, :math:`x_\tau = (1-\tau)x_0 + \tau x_1`;
the network predicts the velocity, trained by
:math:`\lVert v_\theta(x_\tau, \tau, c) - (x_1 - x_0)\rVert^2`. Sampling integrates
:math:`\dot x = v_\theta` from :math:`\tau = 0` to 1 with ``steps`` (10) Euler steps.

Weights are never downloaded: :func:`create_backbone` takes a local weights file, or the local
Hugging Face cache with the hub forced offline; without either it stops, saying how to supply
them, unless random initialisation is asked for (``random_init``: tests, timing, ablations).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import torch
from torch import nn

from humi.errors import ConfigError, InputError, MissingDependencyError
from humi.highlevel.config import PolicyConfig


def create_backbone(name: str, weights: str | None, image_size: int,
                    random_init: bool = False, **kwargs) -> nn.Module:
    """A timm model without its classifier (``num_classes=0``: pooled features), its weights
    from ``weights`` (a file, or "cache"), else the local cache, else an error naming the
    ways to supply them; random only with ``random_init``."""
    import timm

    args = dict(num_classes=0, **kwargs)
    if "vit" in name and "img_size" not in args:
        args["img_size"] = image_size  # DINOv2 defaults to 518; timm resamples pos-embeds
    if not timm.is_model(name):
        raise ConfigError(f"--backbone {name}: not a timm model (timm.list_models() lists them)")
    if random_init:
        return timm.create_model(name, pretrained=False, **args)
    if weights is None or weights == "cache":
        cached = cached_weights(name)
        if cached is None:
            raise MissingDependencyError(
                f"backbone {name}: no pretrained weights here (not in the local Hugging Face "
                "cache; nothing is downloaded): pass --backbone-weights FILE (a "
                ".pth/.safetensors of them), fill the cache (HF_HOME) on a connected machine, "
                "or --random-init to train from random weights")
        weights = str(cached)
    path = Path(weights)
    if not path.is_file():
        raise InputError(f"backbone weights {path}: no such file")
    try:
        return timm.create_model(name, pretrained=True,
                                 pretrained_cfg_overlay={"file": str(path)}, **args)
    except Exception as exc:  # torch/safetensors raise many types for a bad file
        raise InputError(f"backbone weights {path}: not weights for {name} "
                        f"({type(exc).__name__}: {str(exc)[:160]})") from None


def cached_weights(name: str) -> Path | None:
    """The weights file of timm model ``name`` in the local Hugging Face cache, if there
    (looked up on disk only: no request is made)."""
    from huggingface_hub import try_to_load_from_cache
    from timm.models import get_pretrained_cfg

    cfg = get_pretrained_cfg(name)
    repo = getattr(cfg, "hf_hub_id", None) if cfg is not None else None
    if not repo:
        return None
    for filename in ("model.safetensors", "pytorch_model.bin", "open_clip_pytorch_model.bin"):
        found = try_to_load_from_cache(repo, filename)
        if isinstance(found, str):
            return Path(found)
    return None


def backbone_origin(config: PolicyConfig) -> str:
    """Where a new model's backbone weights come from, as the checkpoint records it."""
    if config.random_init:
        return "random"
    if config.backbone_weights in (None, "cache"):
        return f"cache:{cached_weights(config.backbone)}"
    return f"file:{Path(config.backbone_weights).resolve()}"


class ObservationEncoder(nn.Module):
    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.config = config
        count = 1 if config.share_backbone else config.cameras
        self.backbones = nn.ModuleList(
            create_backbone(config.backbone, config.backbone_weights, config.image_size,
                            config.random_init, **config.backbone_kwargs)
            for _ in range(count))
        cfg = self.backbones[0].pretrained_cfg
        self.register_buffer("mean", torch.tensor(cfg.get("mean", (0.485, 0.456, 0.406))
                                                  ).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(cfg.get("std", (0.229, 0.224, 0.225))
                                                 ).view(1, 3, 1, 1), persistent=False)
        self.feature_dim = self.backbones[0].num_features
        self.out_dim = (config.cameras * self.feature_dim
                        + config.proprio_dim * config.proprio_horizon)

    def forward(self, images: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """``images`` (B, C, 3, S, S) floats in [0, 1]; ``proprio`` (B, T, P) normalised."""
        b, c = images.shape[:2]
        features = []
        for i in range(c):
            x = images[:, i]
            if x.shape[-1] != self.config.image_size:
                x = nn.functional.interpolate(x, size=self.config.image_size, mode="bilinear",
                                              antialias=True, align_corners=False)
            x = (x - self.mean) / self.std
            backbone = self.backbones[0 if self.config.share_backbone else i]
            features.append(backbone(x))
        return torch.cat([*features, proprio.reshape(b, -1)], dim=-1)


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        # Flow time in [0, 1] scaled up so the frequencies cover it like diffusion steps.
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / (half - 1))
        angles = 1000.0 * t[:, None] * freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ConvBlock(nn.Sequential):
    def __init__(self, cin: int, cout: int, kernel: int, groups: int) -> None:
        super().__init__(nn.Conv1d(cin, cout, kernel, padding=kernel // 2),
                         nn.GroupNorm(groups, cout), nn.Mish())


class FiLMResidualBlock(nn.Module):
    """Two conv blocks; the condition scales and shifts the first one's output per channel
    (as 1 + scale, so a fresh block passes its input through)."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.blocks = nn.ModuleList([ConvBlock(cin, cout, kernel, groups),
                                     ConvBlock(cout, cout, kernel, groups)])
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()
        self.cout = cout

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.blocks[0](x)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.blocks[1]((1 + scale) * h + bias)
        return h + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """Velocity field :math:`v_\\theta(x_\\tau, \\tau, c)` over ``(B, H, D)`` chunks."""

    def __init__(self, action_dim: int, cond_dim: int, config: PolicyConfig) -> None:
        super().__init__()
        k, g, e = config.kernel_size, config.n_groups, config.time_embed_dim
        self.time = nn.Sequential(SinusoidalEmbedding(e), nn.Linear(e, 4 * e), nn.Mish(),
                                  nn.Linear(4 * e, e))
        zdim = e + cond_dim
        dims = [action_dim, *config.down_dims]
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(itertools.pairwise(dims)):
            last = i == len(dims) - 2
            self.down.append(nn.ModuleList([
                FiLMResidualBlock(cin, cout, zdim, k, g), FiLMResidualBlock(cout, cout, zdim, k, g),
                nn.Identity() if last else nn.Conv1d(cout, cout, 3, stride=2, padding=1)]))
        mid = dims[-1]
        self.mid = nn.ModuleList([FiLMResidualBlock(mid, mid, zdim, k, g),
                                  FiLMResidualBlock(mid, mid, zdim, k, g)])
        self.up = nn.ModuleList()
        for cout, cin in reversed(list(itertools.pairwise(dims[1:]))):
            self.up.append(nn.ModuleList([
                FiLMResidualBlock(2 * cin, cout, zdim, k, g),
                FiLMResidualBlock(cout, cout, zdim, k, g),
                nn.ConvTranspose1d(cout, cout, 4, stride=2, padding=1)]))
        self.head = nn.Sequential(ConvBlock(dims[1], dims[1], k, g),
                                  nn.Conv1d(dims[1], action_dim, 1))
        # A direct path from the input: the flow's velocity is nearly linear in x_tau
        # ((x_1 - x_tau) / (1 - tau) for a sharp target), which the normalised convolutions
        # only learn slowly; a per-dimension gain set by (tau, c), zero at the start.
        self.input_gain = nn.Linear(zdim, action_dim)
        nn.init.zeros_(self.input_gain.weight)
        nn.init.zeros_(self.input_gain.bias)

    def forward(self, x: torch.Tensor, tau: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        z = torch.cat([self.time(tau), cond], dim=-1)
        h = x.transpose(1, 2)  # (B, D, H): convolve over time
        skips = []
        for block1, block2, down in self.down:
            h = block2(block1(h, z), z)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, z)
        for block1, block2, up in self.up:
            skip = skips.pop()
            if skip.shape[-1] != h.shape[-1]:
                h = h[..., : skip.shape[-1]]
            h = up(block2(block1(torch.cat([h, skip], dim=1), z), z))
        h = h[..., : x.shape[1]]
        return self.head(h).transpose(1, 2) + self.input_gain(z)[:, None, :] * x


class FlowMatchingPolicy(nn.Module):
    """Observation encoder + velocity U-Net; :meth:`loss` for training, :meth:`sample`."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        if config.horizon % (2 ** (len(config.down_dims) - 1)):
            raise ConfigError(f"the horizon {config.horizon} must divide by "
                            f"{2 ** (len(config.down_dims) - 1)} (the U-Net's down-sampling)")
        self.config = config
        self.encoder = ObservationEncoder(config)
        self.unet = ConditionalUnet1D(config.action_dim, self.encoder.out_dim, config)

    def forward(self, images: torch.Tensor, proprio: torch.Tensor, actions: torch.Tensor
                ) -> torch.Tensor:
        return self.loss(images, proprio, actions)

    def loss(self, images: torch.Tensor, proprio: torch.Tensor, actions: torch.Tensor
             ) -> torch.Tensor:
        cond = self.encoder(images, proprio)
        x1 = actions
        x0 = torch.randn_like(x1)
        tau = torch.rand(len(x1), device=x1.device, dtype=x1.dtype)
        xt = (1 - tau)[:, None, None] * x0 + tau[:, None, None] * x1
        return nn.functional.mse_loss(self.unet(xt, tau, cond), x1 - x0)

    @torch.no_grad()
    def sample(self, images: torch.Tensor, proprio: torch.Tensor, steps: int | None = None,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """``(B, H, D)`` normalised chunks by Euler integration of the learned flow."""
        steps = steps or self.config.sampling_steps
        cond = self.encoder(images, proprio)
        b = len(cond)
        x = torch.randn((b, self.config.horizon, self.config.action_dim), device=cond.device,
                        dtype=cond.dtype, generator=generator)
        for i in range(steps):
            tau = torch.full((b,), i / steps, device=cond.device, dtype=cond.dtype)
            x = x + self.unet(x, tau, cond) / steps
        return x


class EMA:
    """Exponential moving average of a module's weights, with Diffusion Policy's warm-up:
    decay :math:`\\min(d_{max}, 1 - (1 + s/\\gamma)^{-p})` at step :math:`s` (p = 0.75)."""

    def __init__(self, model: nn.Module, max_decay: float = 0.9999, power: float = 0.75
                 ) -> None:
        import copy

        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.max_decay, self.power, self.step = max_decay, power, 0

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.step += 1
        decay = min(self.max_decay, max(0.0, 1 - (1 + self.step) ** -self.power))
        for ema, p in zip(self.model.parameters(), model.parameters(), strict=True):
            ema.mul_(decay).add_(p.detach(), alpha=1 - decay)
        for ema, b in zip(self.model.buffers(), model.buffers(), strict=True):
            ema.copy_(b)
