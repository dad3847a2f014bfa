"""Capture: keypoint sources (BVH mocap, trackers, replay), sessions and calibration.

The names below are loaded on first use (PEP 562), so that ``humi`` commands that never
touch mocap do not pay for SciPy's import at start-up.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "BVHClip": "humi.capture.bvh",
    "BVHJoint": "humi.capture.bvh",
    "read_bvh": "humi.capture.bvh",
    "SKELETON_FAMILIES": "humi.capture.mocap",
    "BVHSource": "humi.capture.mocap",
    "MocapConfig": "humi.capture.mocap",
    "SkeletonMapping": "humi.capture.mocap",
    "StandingCalibration": "humi.capture.mocap",
    "detect_mapping": "humi.capture.mocap",
    "PoseFrame": "humi.capture.source",
    "Source": "humi.capture.source",
    "frames_of": "humi.capture.source",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> object:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'humi.capture' has no attribute {name!r}")
