"""Whole-body inverse kinematics of the G1 on the five keypoints (mink)."""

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
from humi.ik.solver import IKResult, WholeBodyIK, forward_keypoints
from humi.ik.targets import KeypointTargets

__all__ = [
    "DEFAULT_COLLISION_PAIRS",
    "BatchConfig",
    "CollisionConfig",
    "FeasibilityConfig",
    "FeasibilityMonitor",
    "FeasibilityReport",
    "FrameFeasibility",
    "IKConfig",
    "IKResult",
    "KeypointCost",
    "KeypointTargets",
    "StreamingConfig",
    "WholeBodyIK",
    "forward_keypoints",
]
