"""Whole-body inverse kinematics of the G1 on the five keypoints (mink).

Here are the names that import without mink (so the command line builds its options on an
install without the capture extra): the configurations and the feasibility report (the
targets are :class:`humi.keypoints.KeypointTargets`). The solver is imported from its module:
:class:`humi.ik.solver.WholeBodyIK`, :class:`~humi.ik.solver.IKResult`,
:func:`~humi.ik.solver.forward_keypoints`.
"""

from humi.ik.config import (
    DEFAULT_COLLISION_PAIRS,
    BatchConfig,
    CollisionConfig,
    FeasibilityConfig,
    IKConfig,
    KeypointCost,
    StreamingConfig,
)
from humi.ik.feasibility import FeasibilityMonitor, FeasibilityReport, FrameFeasibility

__all__ = ["DEFAULT_COLLISION_PAIRS", "BatchConfig", "CollisionConfig", "FeasibilityConfig",
           "FeasibilityMonitor", "FeasibilityReport", "FrameFeasibility", "IKConfig",
           "KeypointCost", "StreamingConfig"]
