"""The low-level run's checkpoint files: ``RUN_DIR/model_<iteration>.pt``.

A checkpoint is what rsl-rl's runner saves (``torch.save`` of a dict): a teacher's holds the
PPO ``actor_state_dict`` and ``critic_state_dict``; a student's (``humi train
lowlevel-student``) the ``student_state_dict`` and, under ``infos["humi"]``, the deployment
metadata (:func:`humi.lowlevel.distill.deployment_metadata`). This module imports neither
torch nor rsl-rl at import: listing a run and naming its latest checkpoint need neither, and
the readers import them when called.
"""

from __future__ import annotations

import contextlib
import copy
import sys
from pathlib import Path
from typing import Any

from humi.errors import InputError
from humi.lowlevel.policy_metadata import POLICY_SCHEMA
from humi.schema import check_schema

__all__ = ["check_teacher", "latest_checkpoint", "load_student", "read_checkpoint",
           "student_metadata"]


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The ``model_<iteration>.pt`` of ``run_dir`` with the highest iteration; None if none."""
    found = sorted(Path(run_dir).glob("model_*.pt"), key=_iteration)
    return found[-1] if found else None


def _iteration(path: Path) -> int:
    _, _, number = path.stem.partition("_")
    return int(number) if number.isdigit() else -1


def read_checkpoint(path: str | Path, what: str = "checkpoint") -> dict[str, Any]:
    """The saved dict of ``path``, on the CPU; a clear error for a missing or foreign file."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such {what}")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        raise InputError(f"{path}: not a {what} (torch cannot read it: {type(exc).__name__})"
                        ) from None
    if not isinstance(saved, dict):
        raise InputError(f"{path}: not a {what} (it holds a {type(saved).__name__}, not "
                        "rsl-rl's dict)")
    return saved


def student_metadata(saved: dict[str, Any]) -> dict | None:
    """A student checkpoint's deployment metadata; None for a teacher checkpoint."""
    if "student_state_dict" not in saved:
        return None
    return (saved.get("infos") or {}).get("humi")


def check_teacher(path: str | Path) -> None:
    """Refuse, before minutes of set-up, a teacher file that is not an rsl-rl checkpoint."""
    saved = read_checkpoint(path, "Humi-Tracking-G1 teacher checkpoint")
    if not any(key.endswith("state_dict") for key in saved):
        raise InputError(f"{path}: not a Humi-Tracking-G1 teacher checkpoint (no model "
                        "weights in it)")


def load_student(path: str | Path, saved: dict[str, Any] | None = None):
    """The student ``MLPModel`` of a distillation checkpoint (CPU, eval mode) and its
    deployment metadata; ``saved``: the checkpoint's dict when it has been read already."""
    import torch
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    saved = read_checkpoint(path) if saved is None else saved
    meta = student_metadata(saved)
    if not meta:
        raise InputError(f"{path}: not a humi student checkpoint (train one with `humi train "
                        "lowlevel-student`; a teacher checkpoint has no student)")
    check_schema(meta.get("schema"), POLICY_SCHEMA, path, "a humi student checkpoint",
                 "train it again with humi train lowlevel-student")
    cfg = copy.deepcopy(meta["model"])
    cfg.pop("class_name", None)
    cfg["hidden_dims"] = tuple(cfg["hidden_dims"])
    obs = TensorDict({"student": torch.zeros(1, meta["observation"]["dim"])}, batch_size=[1])
    with contextlib.redirect_stdout(sys.stderr):  # rsl-rl prints the network
        model = MLPModel(obs, {"student": ["student"]}, "student",
                         len(meta["action_joint_names"]), **cfg)
    model.load_state_dict(saved["student_state_dict"])
    model.eval()
    return model, meta
