"""Whole-body inverse kinematics of the G1 on the five keypoints (mink).

Names load on first use: the configurations and targets import without mink, so the
command line can build its options from them on an install without the capture extra.
"""

from humi.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "DEFAULT_COLLISION_PAIRS": "config", "BatchConfig": "config", "CollisionConfig": "config",
    "FeasibilityConfig": "config", "IKConfig": "config", "KeypointCost": "config",
    "StreamingConfig": "config",
    "FeasibilityMonitor": "feasibility", "FeasibilityReport": "feasibility",
    "FrameFeasibility": "feasibility",
    "IKResult": "solver", "WholeBodyIK": "solver", "forward_keypoints": "solver",
    "KeypointTargets": "targets",
})
