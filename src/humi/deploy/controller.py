"""The 50 Hz low-level controller as the robot runs it: robot state and the latest keypoint
chunk in, joint position targets out.

Each step builds the student's observation exactly as training did
(:mod:`humi.lowlevel.student`: the same functions, fed from the robot instead of mjlab):

* proprioception from :class:`RobotState`: joint angles relative to the policy's default
  pose, the pelvis IMU's linear and angular velocity, gravity projected into the pelvis frame
  (from the pelvis orientation), pushed with the previous action into a 25-step history
  filled on the first step as mjlab's buffers are;
* the robot's keypoints by forward kinematics (MuJoCo, the same G1 model) of its joint angles
  at its pelvis pose, with the keypoint offsets from the policy's metadata;
* the command from the chunk: waypoints at :math:`t + k\\,\\Delta t` on the shared clock,
  interpolated between the chunk's samples (:meth:`humi.highlevel.actions.Chunk.at`), and
  the reference now for the blind keypoints.

Targets: :math:`q^* = q_0 + s \\odot a` for the policy's joints; the wrist-yaw gripper drives
follow the chunk's widths through the transmission; every target is clipped to the joint
limits of the metadata.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from humi.errors import InputError
from humi.geometry import pose_compose, quat_conjugate, quat_rotate
from humi.highlevel.actions import Chunk
from humi.lowlevel.policy_metadata import robot_model
from humi.lowlevel.student import (
    STATE_TERMS,
    ObservationHistory,
    StudentObservationConfig,
    keypoint_command,
)
from humi.robot import GripperTransmission, KinematicModel, default_robot


@dataclass
class RobotState:
    """What the robot reports at one instant (the shared clock's ``time``)."""

    time: float
    joint_pos: np.ndarray
    """(29,) rad, MJCF (= Unitree SDK) order."""
    joint_vel: np.ndarray
    imu_lin_vel: np.ndarray
    """(3,) m/s, the pelvis IMU site's linear velocity in its own (= pelvis) frame."""
    imu_ang_vel: np.ndarray
    """(3,) rad/s, pelvis gyro."""
    base_pos: np.ndarray
    """(3,) pelvis position in the world (the pelvis tracker)."""
    base_quat: np.ndarray
    """(4,) pelvis orientation, wxyz."""
    gripper_width: np.ndarray = field(default_factory=lambda: np.zeros(2))
    fault: str | None = None
    """Why this is not a state to act on (the robot's link stale, a non-finite value, the
    wrong robot), as the backend saw it; the node then holds the last good posture."""

    @property
    def projected_gravity(self) -> np.ndarray:
        return quat_rotate(quat_conjugate(self.base_quat), [0.0, 0.0, -1.0])


@dataclass
class ControlOutput:
    joint_targets: np.ndarray
    """(29,) position targets for every joint, MJCF order."""
    action: np.ndarray
    """(A,) the policy's raw action."""
    observation: np.ndarray


class KeypointKinematics:
    """The robot's keypoint poses from its joint angles at its pelvis pose: MuJoCo forward
    kinematics of the G1 model and the keypoints' link offsets."""

    def __init__(self, keypoints: tuple[str, ...], links: dict[str, dict] | None = None,
                 model: KinematicModel | None = None,
                 joint_names: tuple[str, ...] | None = None) -> None:
        """``model``: the exported policy's robot model (:meth:`KinematicModel.from_xml`) or,
        when None, humi's G1 from the installed mjlab; ``joint_names``: the order of
        :attr:`RobotState.joint_pos` (the G1's MJCF order when None)."""
        if links is None or model is None or joint_names is None:
            robot = default_robot()
            links = links or {k: asdict(v) for k, v in robot.keypoint_links.items()}
            model = model or KinematicModel.from_robot(robot)
            joint_names = joint_names or robot.joint_names
        chosen = [links[k] for k in keypoints]
        self.keypoints = tuple(keypoints)
        self.model = model
        self._joint_adr = model.joint_qpos_adr(joint_names)
        self._link_ids = [model.body_id(k["link"]) for k in chosen]
        self._offset_pos = np.array([k["pos"] for k in chosen], float)
        self._offset_quat = np.array([k["quat"] for k in chosen], float)
        self._data = mujoco.MjData(model.model)

    def poses(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """``(M, 3)`` positions and ``(M, 4)`` wxyz rotations in the world."""
        d = self._data
        d.qpos[:] = self.model.qpos(self._joint_adr, state.joint_pos, state.base_pos,
                                    state.base_quat)
        mujoco.mj_kinematics(self.model.model, d)
        return pose_compose(d.xpos[self._link_ids], d.xquat[self._link_ids],
                            self._offset_pos, self._offset_quat)


class LowLevelController:
    """One robot's student policy and observation state."""

    def __init__(self, policy, model: KinematicModel | None = None) -> None:
        """``policy``: an :class:`humi.deploy.onnx_policy.OnnxPolicy` (anything with a
        ``metadata`` dict and ``__call__(obs) -> action``); ``model``: the robot model for
        the keypoints' forward kinematics, by default the one the policy file carries."""
        self.policy = policy
        meta = policy.metadata
        obs = meta["observation"]
        self.config = StudentObservationConfig.from_metadata(obs)
        self.model = model or robot_model(meta)
        names = list(meta["joint_names"])
        self.joint_names = names
        self.default_joint_pos = np.asarray(meta["default_joint_pos"], float)
        self.action_index = np.array([names.index(n) for n in meta["action_joint_names"]])
        self.action_scale = np.asarray(meta["action_scale"], float)
        self.gripper_index = np.array([names.index(n) for n in meta["gripper_joint_names"]])
        self.transmission = GripperTransmission(**meta["gripper_transmission"])
        limits = np.asarray(meta["joint_limits"], float)
        self.lower, self.upper = limits[:, 0], limits[:, 1]
        self.stiffness = np.asarray(meta["joint_stiffness"], float)
        self.damping = np.asarray(meta["joint_damping"], float)
        self.control_dt = float(meta["control_dt"])
        self.layout = [tuple(t) for t in obs["layout"]]
        expected = self.config.layout(len(names), len(self.action_index))
        if self.layout != expected:
            raise InputError(f"observation layout {self.layout} is not this version's "
                            f"{expected}")
        sizes = {"joint_pos": len(names), "base_lin_vel": 3, "base_ang_vel": 3,
                 "projected_gravity": 3, "actions": len(self.action_index)}
        self.history = ObservationHistory(sizes, self.config.history)
        self._order = (*STATE_TERMS, "actions")
        self.kinematics = KeypointKinematics(self.config.keypoints, meta["keypoint_links"],
                                             self.model, tuple(names))
        self._offsets = np.concatenate([[0.0], self.config.waypoint_offsets_s])
        self.last_action = np.zeros(len(self.action_index))

    def reset(self) -> None:
        self.history.reset()
        self.last_action = np.zeros(len(self.action_index))

    def keypoint_poses(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """The robot's ``(M, 3)``/``(M, 4)`` keypoints of the policy's interface."""
        return self.kinematics.poses(state)

    def observation(self, state: RobotState, chunk: Chunk) -> np.ndarray:
        """Push the state into the history and return the full observation."""
        self.history.push({
            "joint_pos": np.asarray(state.joint_pos) - self.default_joint_pos,
            "base_lin_vel": state.imu_lin_vel, "base_ang_vel": state.imu_ang_vel,
            "projected_gravity": state.projected_gravity, "actions": self.last_action})
        ref = chunk.select(self.config.keypoints)
        ref_pos, ref_quat = ref.at(state.time + self._offsets)
        kp_pos, kp_quat = self.keypoint_poses(state)
        command = keypoint_command(
            self.config, ref_pos[None, 1:], ref_quat[None, 1:], ref_pos[None, 0],
            ref_quat[None, 0], kp_pos[None], kp_quat[None], np.asarray(state.base_pos)[None],
            np.asarray(state.base_quat)[None])[0]
        return np.concatenate([self.history.flat(self._order), command]).astype(np.float32)

    def step(self, state: RobotState, chunk: Chunk) -> ControlOutput:
        obs = self.observation(state, chunk)
        action = np.asarray(self.policy(obs), float)
        self.last_action = action
        targets = self.default_joint_pos.copy()
        targets[self.action_index] += self.action_scale * action
        targets[self.gripper_index] = self.transmission.angle(chunk.widths_at(state.time)[0])
        return ControlOutput(np.clip(targets, self.lower, self.upper), action, obs)
