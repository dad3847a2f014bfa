"""The G1 robot model, its keypoint frames and natural posture, and HuMI's grippers."""

from humi.robot.g1 import (
    GRIPPER_JOINT_NAMES,
    NATURAL_POSTURE,
    G1Config,
    G1Robot,
    KeypointFrame,
    KeypointLink,
    default_robot,
    mjlab_g1_xml_path,
)
from humi.robot.keypoints import (
    BLIND_KEYPOINTS,
    DEFAULT_INTERFACE,
    INTERFACES,
    KEYPOINT_NAMES,
    SIGHTED_KEYPOINTS,
    InterfaceName,
)
from humi.robot.kinematic_model import KinematicModel
from humi.robot.umi_gripper import (
    DEFAULT_GRIPPER_TCP_OFFSET,
    GRIPPER_GEAR_RAD_PER_M,
    GRIPPER_MAX_WIDTH_M,
    GripperTransmission,
    UmiGripperBody,
    add_umi_grippers,
    umi_gripper_bodies,
)

__all__ = [
    "BLIND_KEYPOINTS",
    "DEFAULT_GRIPPER_TCP_OFFSET",
    "DEFAULT_INTERFACE",
    "GRIPPER_GEAR_RAD_PER_M",
    "GRIPPER_JOINT_NAMES",
    "GRIPPER_MAX_WIDTH_M",
    "INTERFACES",
    "KEYPOINT_NAMES",
    "NATURAL_POSTURE",
    "SIGHTED_KEYPOINTS",
    "G1Config",
    "G1Robot",
    "GripperTransmission",
    "InterfaceName",
    "KeypointFrame",
    "KeypointLink",
    "KinematicModel",
    "UmiGripperBody",
    "add_umi_grippers",
    "default_robot",
    "mjlab_g1_xml_path",
    "umi_gripper_bodies",
]
