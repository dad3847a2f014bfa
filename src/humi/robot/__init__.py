"""The G1 robot model, its keypoint frames and natural posture."""

from humi.robot.g1 import (
    BLIND_KEYPOINTS,
    DEFAULT_GRIPPER_TCP_OFFSET,
    GRIPPER_JOINT_NAMES,
    INTERFACES,
    KEYPOINT_NAMES,
    NATURAL_POSTURE,
    SIGHTED_KEYPOINTS,
    G1Config,
    G1Robot,
    GripperTransmission,
    KeypointFrame,
    KeypointLink,
    default_robot,
    mjlab_g1_xml_path,
)

__all__ = [
    "BLIND_KEYPOINTS",
    "DEFAULT_GRIPPER_TCP_OFFSET",
    "GRIPPER_JOINT_NAMES",
    "INTERFACES",
    "KEYPOINT_NAMES",
    "NATURAL_POSTURE",
    "SIGHTED_KEYPOINTS",
    "G1Config",
    "G1Robot",
    "GripperTransmission",
    "KeypointFrame",
    "KeypointLink",
    "default_robot",
    "mjlab_g1_xml_path",
]
