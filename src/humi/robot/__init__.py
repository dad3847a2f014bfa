"""The G1 robot model, its keypoint frames and natural posture, and HuMI's grippers."""

from humi.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "BLIND_KEYPOINTS": "keypoints", "INTERFACES": "keypoints", "KEYPOINT_NAMES": "keypoints",
    "SIGHTED_KEYPOINTS": "keypoints", "InterfaceName": "keypoints",
    "DEFAULT_GRIPPER_TCP_OFFSET": "umi_gripper", "GRIPPER_JOINT_NAMES": "g1",
    "NATURAL_POSTURE": "g1",
    "G1Config": "g1", "G1Robot": "g1", "KeypointFrame": "g1", "KeypointLink": "g1",
    "default_robot": "g1", "mjlab_g1_xml_path": "g1",
    "KinematicModel": "kinematic_model",
    "GRIPPER_GEAR_RAD_PER_M": "umi_gripper", "GRIPPER_MAX_WIDTH_M": "umi_gripper",
    "GripperTransmission": "umi_gripper", "UmiGripperBody": "umi_gripper",
    "add_umi_grippers": "umi_gripper", "umi_gripper_bodies": "umi_gripper",
})
