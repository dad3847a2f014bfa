"""Choosing the torch device, the same way for every learner."""

from __future__ import annotations

import torch

from humi.errors import ConfigError, MissingDependencyError


def pick_device(name: str = "auto") -> torch.device:
    """``auto``: the first CUDA device if there is one, else the CPU; ``cuda...`` without a
    CUDA device is an error rather than a silent fall-back."""
    if name == "auto":
        return torch.device("cuda:0" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise MissingDependencyError(f"--device {name}: no CUDA device here")
    try:
        return torch.device(name)
    except RuntimeError as exc:
        raise ConfigError(f"--device {name}: {exc}") from None
