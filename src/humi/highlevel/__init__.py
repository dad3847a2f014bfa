"""The high-level policy: keypoint action chunks from two wrist cameras (flow matching).

Names load on first use, so the command line does not import torch to print its help.
Training: :func:`humi.highlevel.train.train` (the submodule shares the name).
"""

from humi.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "ActionConfig": "actions", "Chunk": "actions", "ChunkReference": "actions",
    "decode_chunk": "actions", "encode_chunk": "actions",
    "Policy": "inference", "evaluate": "inference",
    "FlowMatchingPolicy": "flow_policy",
    "PolicyConfig": "config", "TrainConfig": "config",
})
