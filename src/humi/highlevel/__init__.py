"""The high-level policy: keypoint action chunks from two wrist cameras (flow matching).

Here are the names that import without torch (so the command line prints its help without
it): the configurations and the action encoding. The torch parts are imported from their
modules: :class:`humi.highlevel.inference.Policy` and :func:`~humi.highlevel.inference.
evaluate`, :class:`humi.highlevel.flow_policy.FlowMatchingPolicy`,
:func:`humi.highlevel.training.train`.
"""

from humi.highlevel.actions import ActionConfig, Chunk, ChunkReference, decode_chunk, encode_chunk
from humi.highlevel.config import PolicyConfig, TrainConfig

__all__ = ["ActionConfig", "Chunk", "ChunkReference", "PolicyConfig", "TrainConfig",
           "decode_chunk", "encode_chunk"]
