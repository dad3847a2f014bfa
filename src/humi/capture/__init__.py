"""Capture: keypoint sources (BVH mocap, trackers, replay), sessions and calibration."""

from humi.capture.bvh import BVHClip, BVHJoint, read_bvh
from humi.capture.mocap import (
    SKELETON_FAMILIES,
    BVHSource,
    MocapConfig,
    SkeletonMapping,
    StandingCalibration,
    detect_mapping,
)
from humi.capture.source import PoseFrame, Source, frames_of

__all__ = ["SKELETON_FAMILIES", "BVHClip", "BVHJoint", "BVHSource", "MocapConfig", "PoseFrame",
           "SkeletonMapping", "Source", "StandingCalibration", "detect_mapping", "frames_of",
           "read_bvh"]
