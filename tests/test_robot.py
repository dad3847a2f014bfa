import mujoco
import numpy as np

from humi.ik import IKConfig
from humi.ik.feasibility import expand_geom_pairs
from humi.robot import KEYPOINT_NAMES, G1Config, G1Robot, mjlab_g1_xml_path


def test_model_comes_from_installed_mjlab():
    path = mjlab_g1_xml_path()
    assert "mjlab" in path.parts and path.name == "g1.xml"


def test_joint_order_is_mjcf_sdk_order(robot):
    names = robot.joint_names
    assert len(names) == 29
    assert names[0] == "left_hip_pitch_joint" and names[5] == "left_ankle_roll_joint"
    assert names[6] == "right_hip_pitch_joint" and names[11] == "right_ankle_roll_joint"
    assert names[12:15] == ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
    assert names[15] == "left_shoulder_pitch_joint" and names[21] == "left_wrist_yaw_joint"
    assert names[22] == "right_shoulder_pitch_joint" and names[28] == "right_wrist_yaw_joint"
    assert list(robot.gripper_joint_index) == [21, 28]
    assert robot.model.nq == 36 and robot.joint_limits.shape == (29, 2)


def test_bodies_are_the_mjlab_entity_bodies(robot):
    assert len(robot.body_names) == 30
    assert robot.body_names[0] == "pelvis" and robot.body_names[-1] == "right_wrist_yaw_link"


def test_keypoint_frames(robot):
    assert robot.keypoint_names == KEYPOINT_NAMES
    assert [k.frame_name for k in robot.keypoints] == [
        "pelvis",
        "left_gripper_tcp",
        "right_gripper_tcp",
        "left_foot",
        "right_foot",
    ]


def test_tcp_offset_is_configurable():
    robot = G1Robot(G1Config(gripper_tcp_offset=(0.2, 0.01, 0.0)))
    data = mujoco.MjData(robot.model)
    mujoco.mj_kinematics(robot.model, data)
    tcp = data.site("left_gripper_tcp").xpos
    wrist = data.body("left_wrist_yaw_link")
    offset = wrist.xmat.reshape(3, 3).T @ (tcp - wrist.xpos)
    np.testing.assert_allclose(offset, [0.2, 0.01, 0.0], atol=1e-9)


def test_natural_posture_stands_on_the_floor_clear_of_itself(robot):
    data = mujoco.MjData(robot.model)
    data.qpos[:] = robot.natural_qpos
    mujoco.mj_kinematics(robot.model, data)
    soles = [data.site("left_foot").xpos[2], data.site("right_foot").xpos[2]]
    assert min(soles) == np.float64(min(soles)) and abs(min(soles)) < 1e-9
    assert 0.7 < robot.standing_pelvis_height < 0.8
    joints = robot.natural_qpos[robot.joint_qpos_adr]
    assert np.all(joints >= robot.joint_limits[:, 0]) and np.all(joints <= robot.joint_limits[:, 1])
    assert np.all(joints[robot.gripper_joint_index] == 0.0)
    pairs = expand_geom_pairs(robot.model, IKConfig().collision.pairs)
    fromto = np.zeros(6)
    clearance = min(mujoco.mj_geomDistance(robot.model, data, a, b, 1.0, fromto) for a, b in pairs)
    assert clearance > IKConfig().collision.margin + 0.01


def test_the_interface_names_are_the_interfaces():
    from typing import get_args

    from humi.robot.keypoints import INTERFACES, InterfaceName

    assert set(get_args(InterfaceName)) == set(INTERFACES)
    assert all(set(v) <= set(KEYPOINT_NAMES) for v in INTERFACES.values())


def test_the_gripper_tcp_is_the_humi_authors_hand_site():
    """One gripper, one TCP: humi's default is the ``*_hand_site`` of the HuMI authors' own G1
    model (OpenHLM's g1_description), read from their file; the simulated gripper's housing
    lies between the wrist flange and it."""
    import xml.etree.ElementTree as ET

    from humi.robot import DEFAULT_GRIPPER_TCP_OFFSET
    from humi.robot.umi_gripper import UmiGripperBody
    from tests.conftest import PEER, require_shared

    model = require_shared(PEER) / "src/HuMI4OpenHLM/g1_description/g1_29dof_rev_1_0.xml"
    tree = ET.parse(model)
    for side in ("left", "right"):
        wrist = tree.find(f".//body[@name='{side}_wrist_yaw_link']")
        site = wrist.find(f".//site[@name='{side}_hand_site']")
        assert tuple(map(float, site.get("pos").split())) == DEFAULT_GRIPPER_TCP_OFFSET
        assert tuple(map(float, site.get("quat").split())) == (1.0, 0.0, 0.0, 0.0)
    flange = 0.046  # the wrist-yaw link's origin in the wrist-pitch link (mjlab's g1.xml)
    housing = UmiGripperBody().housing_pos
    assert flange < housing[0] < flange + DEFAULT_GRIPPER_TCP_OFFSET[0]
    assert DEFAULT_GRIPPER_TCP_OFFSET[2] < housing[2] <= 0.0
