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

from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch

from humi.errors import HumiError
from humi.geometry import quat_conjugate, quat_rotate
from humi.geometry_torch import frame_points
from humi.highlevel.actions import Chunk
from humi.lowlevel.student import (
    STATE_TERMS,
    ObservationHistory,
    StudentObservationConfig,
    keypoint_command,
)
from humi.robot import G1Robot, GripperTransmission, default_robot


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
                 robot: G1Robot | None = None) -> None:
        self.robot = robot or default_robot()
        if links is None:
            from dataclasses import asdict

            links = {k: asdict(v) for k, v in self.robot.keypoint_links.items()}
        chosen = [links[k] for k in keypoints]
        self.keypoints = tuple(keypoints)
        self._link_ids = [self.robot.model.body(k["link"]).id for k in chosen]
        self._offset_pos = torch.tensor([k["pos"] for k in chosen], dtype=torch.float64)
        self._offset_quat = torch.tensor([k["quat"] for k in chosen], dtype=torch.float64)
        self._data = mujoco.MjData(self.robot.model)

    def poses(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """``(M, 3)`` positions and ``(M, 4)`` wxyz rotations in the world."""
        d = self._data
        d.qpos[:] = self.robot.joint_pos_to_qpos(state.joint_pos, state.base_pos,
                                                 state.base_quat)
        mujoco.mj_kinematics(self.robot.model, d)
        pos, quat = frame_points(torch.from_numpy(d.xpos[self._link_ids].copy()),
                                 torch.from_numpy(d.xquat[self._link_ids].copy()),
                                 self._offset_pos, self._offset_quat)
        return pos.numpy(), quat.numpy()


class LowLevelController:
    """One robot's student policy and observation state."""

    def __init__(self, policy, robot: G1Robot | None = None) -> None:
        """``policy``: an :class:`humi.deploy.policy.OnnxPolicy` (anything with a
        ``metadata`` dict and ``__call__(obs) -> action``)."""
        self.policy = policy
        meta = policy.metadata
        obs = meta["observation"]
        self.config = StudentObservationConfig.from_metadata(obs)
        self.robot = robot or default_robot()
        names = list(meta["joint_names"])
        if names != list(self.robot.joint_names):
            raise HumiError("the policy's joint order differs from the robot model's")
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
            raise HumiError(f"observation layout {self.layout} is not this version's "
                            f"{expected}")
        sizes = {"joint_pos": len(names), "base_lin_vel": 3, "base_ang_vel": 3,
                 "projected_gravity": 3, "actions": len(self.action_index)}
        self.history = ObservationHistory(sizes, self.config.history)
        self._order = (*STATE_TERMS, "actions")
        self.kinematics = KeypointKinematics(self.config.keypoints, meta["keypoint_links"],
                                             self.robot)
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

        def t(x) -> torch.Tensor:
            return torch.as_tensor(np.asarray(x, np.float64))[None]

        command = keypoint_command(
            self.config, t(ref_pos[1:]), t(ref_quat[1:]), t(ref_pos[0]), t(ref_quat[0]),
            t(kp_pos), t(kp_quat), t(state.base_pos), t(state.base_quat))[0].numpy()
        return np.concatenate([self.history.flat(self._order), command]).astype(np.float32)

    def step(self, state: RobotState, chunk: Chunk) -> ControlOutput:
        obs = self.observation(state, chunk)
        action = np.asarray(self.policy(obs), float)
        self.last_action = action
        targets = self.default_joint_pos.copy()
        targets[self.action_index] += self.action_scale * action
        targets[self.gripper_index] = self.transmission.angle(chunk.widths_at(state.time)[0])
        return ControlOutput(np.clip(targets, self.lower, self.upper), action, obs)
