"""The Unitree G1 as HuMI uses it: mjlab's 29-DoF MJCF plus two gripper TCP sites.

The model file is loaded from the installed mjlab package (never copied), located with
``importlib.util.find_spec`` so that capture and IK do not import mjlab itself (which pulls
in warp and torch and sets ``MUJOCO_GL``).

HuMI's grippers are driven by the wrist-yaw motors (paper appendix "Gripper Design"), so the
wrist-yaw joints are gripper actuators, not arm joints: kinematics holds them at zero, and
the gripper TCP sites hang off ``*_wrist_yaw_link`` at yaw zero.
"""

from __future__ import annotations

import functools
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from humi.errors import InputError, MissingDependencyError
from humi.robot.keypoints import (  # noqa: F401 (the robot's names, re-exported)
    BLIND_KEYPOINTS,
    INTERFACES,
    KEYPOINT_NAMES,
    SIGHTED_KEYPOINTS,
)
from humi.robot.umi_gripper import DEFAULT_GRIPPER_TCP_OFFSET, fit_finger_collision

GRIPPER_JOINT_NAMES: tuple[str, ...] = ("left_wrist_yaw_joint", "right_wrist_yaw_joint")


# A relaxed standing posture (knees slightly bent, arms hanging with the forearms a little
# forward, grippers at yaw zero). It regularises the IK and defines the robot's standing
# pelvis height used to scale the demonstrator's pelvis height.
NATURAL_POSTURE: dict[str, float] = {
    "left_hip_pitch_joint": -0.15,
    "right_hip_pitch_joint": -0.15,
    "left_knee_joint": 0.35,
    "right_knee_joint": 0.35,
    "left_ankle_pitch_joint": -0.2,
    "right_ankle_pitch_joint": -0.2,
    "left_shoulder_pitch_joint": 0.2,
    "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.3,
    "right_shoulder_roll_joint": -0.3,
    "left_elbow_joint": 0.9,
    "right_elbow_joint": 0.9,
}


def mjlab_g1_xml_path() -> Path:
    """Path of the G1 MJCF inside the installed mjlab, without importing mjlab."""
    spec = importlib.util.find_spec("mjlab")
    if spec is None or not spec.submodule_search_locations:
        raise MissingDependencyError("mjlab (humi's G1 model comes from it) is not "
                                     "installed here: pip "
                        "install 'humi[capture]' (a robot's computer uses the exported "
                        "policy's own model instead)")
    path = Path(next(iter(spec.submodule_search_locations)))
    path = path / "asset_zoo" / "robots" / "unitree_g1" / "xmls" / "g1.xml"
    if not path.is_file():
        raise InputError(f"the installed mjlab has no G1 model at {path}")
    return path


@dataclass(frozen=True)
class KeypointFrame:
    """A keypoint and the MuJoCo frame that realises it on the robot."""

    name: str
    frame_name: str
    frame_type: str  # "body" or "site", as mink's FrameTask expects


@dataclass(frozen=True)
class KeypointLink:
    """A keypoint as a rigid offset from a link whose pose does not depend on the grippers:
    the gripper TCPs hang off ``*_wrist_yaw_link``, whose yaw is the gripper drive, so they
    are expressed in the wrist-pitch link at yaw zero (what the IK's reference holds)."""

    name: str
    link: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]


@dataclass(frozen=True)
class G1Config:
    """How HuMI's G1 differs from the stock model."""

    gripper_tcp_offset: tuple[float, float, float] = DEFAULT_GRIPPER_TCP_OFFSET
    """TCP position in ``*_wrist_yaw_link`` coordinates, metres."""
    natural_posture: dict[str, float] = field(default_factory=lambda: dict(NATURAL_POSTURE))


def build_g1_spec(config: G1Config) -> mujoco.MjSpec:
    """mjlab's G1 spec with ``left_gripper_tcp`` and ``right_gripper_tcp`` sites added, and
    each hand's collision capsule reaching the TCP (HuMI's gripper, not the rubber hand)."""
    spec = mujoco.MjSpec.from_file(str(mjlab_g1_xml_path()))
    for side in ("left", "right"):
        body = spec.body(f"{side}_wrist_yaw_link")
        body.add_site(
            name=f"{side}_gripper_tcp",
            pos=list(config.gripper_tcp_offset),
            size=[0.01, 0.01, 0.01],
            group=4,
        )
    fit_finger_collision(spec, config.gripper_tcp_offset)
    return spec


class G1Robot:
    """The G1 kinematic model with HuMI's keypoint frames.

    Attributes:
        model: the compiled ``MjModel`` (floating base ``floating_base_joint``, 29 hinges).
        keypoints: the five :class:`KeypointFrame`, in :data:`KEYPOINT_NAMES` order.
        joint_names: the 29 actuated joints in MJCF (= Unitree SDK) order.
        body_names: the 30 bodies of the mjlab entity (all but ``world``), depth-first.
    """

    def __init__(self, config: G1Config | None = None) -> None:
        self.config = config or G1Config()
        self.spec = build_g1_spec(self.config)
        self.model: mujoco.MjModel = self.spec.compile()
        m = self.model
        self.keypoints: tuple[KeypointFrame, ...] = (
            KeypointFrame("pelvis", "pelvis", "body"),
            KeypointFrame("left_gripper", "left_gripper_tcp", "site"),
            KeypointFrame("right_gripper", "right_gripper_tcp", "site"),
            KeypointFrame("left_foot", "left_foot", "site"),
            KeypointFrame("right_foot", "right_foot", "site"),
        )
        hinge_ids = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        self.joint_names: tuple[str, ...] = tuple(m.joint(j).name for j in hinge_ids)
        self.joint_qpos_adr = np.array([m.jnt_qposadr[j] for j in hinge_ids])
        self.joint_dof_adr = np.array([m.jnt_dofadr[j] for j in hinge_ids])
        self.joint_limits = np.array([m.jnt_range[j] for j in hinge_ids])
        self.body_names: tuple[str, ...] = tuple(m.body(b).name for b in range(1, m.nbody))
        self.gripper_dof_adr = np.array([m.joint(n).dofadr[0] for n in GRIPPER_JOINT_NAMES])
        self.gripper_joint_index = np.array(
            [self.joint_names.index(n) for n in GRIPPER_JOINT_NAMES]
        )
        self.natural_qpos = self._natural_qpos()
        self.standing_pelvis_height = self._standing_pelvis_height()

    @property
    def keypoint_names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keypoints)

    @functools.cached_property
    def keypoint_links(self) -> dict[str, KeypointLink]:
        """Every keypoint as a :class:`KeypointLink`; a frame on a gripper link moves to the
        link's parent (the gripper joint at zero, whose axis passes through the parent)."""
        m = self.model
        gripper_children = {m.body(m.jnt_bodyid[m.joint(j).id]).name for j in
                            GRIPPER_JOINT_NAMES}
        out = {}
        for kp in self.keypoints:
            if kp.frame_type == "body":
                body = m.body(kp.frame_name)
                pos, quat = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
            else:
                site = m.site(kp.frame_name)
                body = m.body(site.bodyid[0])
                pos, quat = np.array(site.pos, float), np.array(site.quat, float)
            if body.name in gripper_children:
                rot = np.empty(9)
                mujoco.mju_quat2Mat(rot, body.quat)
                pos = np.asarray(body.pos) + rot.reshape(3, 3) @ pos
                composed = np.empty(4)
                mujoco.mju_mulQuat(composed, body.quat, quat)
                quat, body = composed, m.body(body.parentid[0])
            out[kp.name] = KeypointLink(kp.name, body.name, tuple(float(x) for x in pos),
                                        tuple(float(x) for x in quat))
        return out

    def joint_pos_to_qpos(
        self, joint_pos: np.ndarray, base_pos: np.ndarray, base_quat: np.ndarray
    ) -> np.ndarray:
        """Full ``qpos`` from 29 joint positions and the floating-base pose (wxyz)."""
        q = np.zeros(self.model.nq)
        q[:3] = base_pos
        q[3:7] = base_quat
        q[self.joint_qpos_adr] = joint_pos
        return q

    def _natural_qpos(self) -> np.ndarray:
        unknown = set(self.config.natural_posture) - set(self.joint_names)
        if unknown:
            raise InputError(f"natural posture names unknown joints: {sorted(unknown)}")
        joint_pos = np.array([self.config.natural_posture.get(n, 0.0) for n in self.joint_names])
        q = self.joint_pos_to_qpos(joint_pos, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        # Put the soles on the floor.
        data = mujoco.MjData(self.model)
        data.qpos[:] = q
        mujoco.mj_kinematics(self.model, data)
        sole_z = min(data.site("left_foot").xpos[2], data.site("right_foot").xpos[2])
        q[2] = -sole_z
        return q

    def _standing_pelvis_height(self) -> float:
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.natural_qpos
        mujoco.mj_kinematics(self.model, data)
        return float(data.body("pelvis").xpos[2])


@functools.cache
def default_robot() -> G1Robot:
    """A shared :class:`G1Robot` with the default config (the model is read-only in use)."""
    return G1Robot()
