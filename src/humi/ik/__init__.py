"""Whole-body inverse kinematics of the G1 on the five keypoints (mink).

Names load on first use: the configurations and targets import without mink, so the
command line can build its options from them on an install without the capture extra.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "DEFAULT_COLLISION_PAIRS": "config", "BatchConfig": "config", "CollisionConfig": "config",
    "FeasibilityConfig": "config", "IKConfig": "config", "KeypointCost": "config",
    "StreamingConfig": "config",
    "FeasibilityMonitor": "feasibility", "FeasibilityReport": "feasibility",
    "FrameFeasibility": "feasibility",
    "IKResult": "solver", "WholeBodyIK": "solver", "forward_keypoints": "solver",
    "KeypointTargets": "targets",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"humi.ik.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'humi.ik' has no attribute {name!r}")
