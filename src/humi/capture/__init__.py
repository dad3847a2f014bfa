"""Capture: keypoint sources (BVH mocap, trackers, replay), sessions and calibration.

The names load on first use (:mod:`humi.lazy`), so that ``humi`` commands that never touch
mocap do not pay for its imports at start-up.
"""

from humi.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "BVHClip": "bvh", "BVHJoint": "bvh", "read_bvh": "bvh",
    "SKELETON_FAMILIES": "mocap", "BVHSource": "mocap", "MocapConfig": "mocap",
    "SkeletonMapping": "mocap", "StandingCalibration": "mocap", "detect_mapping": "mocap",
    "PoseFrame": "source", "Source": "source", "frames_of": "source",
})
