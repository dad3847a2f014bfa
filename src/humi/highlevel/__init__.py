"""The high-level policy: keypoint action chunks from two wrist cameras (flow matching).

Names load on first use, so the command line does not import torch to print its help.
Training: :func:`humi.highlevel.train.train` (the submodule shares the name).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ActionConfig": "actions", "Chunk": "actions", "ChunkReference": "actions",
    "decode_chunk": "actions", "encode_chunk": "actions",
    "Policy": "inference", "evaluate": "inference",
    "FlowMatchingPolicy": "policy", "PolicyConfig": "policy",
    "TrainConfig": "train",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"humi.highlevel.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'humi.highlevel' has no attribute {name!r}")
