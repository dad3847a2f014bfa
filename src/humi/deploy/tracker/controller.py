r"""A released whole-body tracker as the hierarchy's low level, behind the student's interface.

:class:`TrackerController` has what :class:`humi.deploy.lowlevel_node.LowLevelNode` and
``humi eval hierarchy`` use of :class:`humi.deploy.controller.LowLevelController` (``step``,
``reset``, the keypoint kinematics, joint names, limits, gains), so the node keeps its
protocol, clock handshake, heartbeats, holds, limits, CURVE and logging unchanged. Each step:

1. the chunk becomes a whole-body reference at :math:`t + 0.02` s
   (:class:`humi.deploy.tracker.reference.ChunkToReference`: the streaming IK's joints, the
   pelvis's motion);
2. TWIST2's observation (:class:`humi.deploy.tracker.twist2.Twist2Observation`) runs their
   released policy;
3. the targets are theirs, :math:`q_0 + 0.5\,\mathrm{clip}(a, \pm 10)`, with their gains,
   except on the two **wrist-yaw** joints: humi's G1 drives its gripper with that motor, so
   there the target is the chunk's width through :class:`humi.robot.GripperTransmission`,
   with the gripper drive's gains (mjlab's G1 actuator for that motor), and TWIST2's
   wrist-yaw outputs are dropped. The reference's wrist-yaw entries are the same gripper
   angles, so the tracker is shown the wrist as it is driven.

**The stance** (:meth:`stance_step`): the tracker on its standing reference (pelvis 0.8 m,
still, the default pose), the grippers held, reached from the last reference linearly over
:attr:`TrackerConfig.stance_blend_s` (2 s), as their motion server returns to it when it
stops. The node waits in it before the first resume (the tracker balances the robot with no
high level), and holds there for every fault (a lost heartbeat, a stale chunk, a joint past
its limit) where a student stands on a stationary command or falls back to damped PD; a
non-finite action still drops to the damped posture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from humi.deploy.config import TRACKER_INTERFACE
from humi.deploy.controller import ControlOutput, KeypointKinematics, RobotState
from humi.deploy.tracker.reference import BlindMode, ChunkToReference
from humi.deploy.tracker.twist2 import (
    STANDING_REFERENCE,
    TWIST2,
    Twist2Observation,
    Twist2Policy,
    Twist2Spec,
    mimic_observation,
)
from humi.highlevel.actions import Chunk
from humi.robot import INTERFACES, KEYPOINT_NAMES, GripperTransmission, InterfaceName


@dataclass(frozen=True)
class TrackerConfig:
    """What the hierarchy asks of a tracker low level."""

    interface: InterfaceName = TRACKER_INTERFACE
    """The keypoints the chunks carry. The tracker follows joint positions, so it steps only
    where the chunk's feet step: with ee_pelvis the feet stay where they are (manipulation
    in place); the pelvis is needed."""
    stance_blend_s: float = 2.0
    """The stance is reached from the last reference over this long, s (TWIST2's motion
    server's ``time_back_to_default``)."""
    blind_mode: BlindMode = "absolute"
    """absolute: the blind keypoints' poses in the world; relative (the paper's, for a
    student): their displacement within the chunk from where the robot had them when the
    chunk arrived. A tracker that lags (a brisk walk) then leans after the grippers, which
    are world targets either way, until a joint leaves its range (docs/deploy.md)."""

    @property
    def keypoints(self) -> tuple[str, ...]:
        return INTERFACES[self.interface]


def _gripper_gains() -> tuple[float, float]:
    """Stiffness and damping of humi's gripper drive (mjlab's G1 wrist-yaw actuator)."""
    from mjlab.asset_zoo.robots.unitree_g1.g1_constants import DAMPING_4010, STIFFNESS_4010

    return float(STIFFNESS_4010), float(DAMPING_4010)


class TrackerController:
    """TWIST2's released tracker following keypoint chunks (see the module docstring)."""

    def __init__(self, policy: Twist2Policy, config: TrackerConfig | None = None,
                 spec: Twist2Spec = TWIST2) -> None:
        self.policy, self.spec = policy, spec
        self.config = config or TrackerConfig()
        self.reference = ChunkToReference(self.config.keypoints, self.config.blind_mode,
                                          spec.reference_lead_steps * spec.control_dt,
                                          spec.control_dt)
        robot = self.reference.robot
        self.joint_names = list(robot.joint_names)
        self.default_joint_pos = np.asarray(spec.default_joint_pos, float)
        self.gripper_index = np.asarray(robot.gripper_joint_index)
        self.transmission = GripperTransmission()
        self.lower, self.upper = robot.joint_limits[:, 0].copy(), robot.joint_limits[:, 1].copy()
        kp, kd = _gripper_gains()
        self.stiffness = np.asarray(spec.stiffness, float)
        self.damping = np.asarray(spec.damping, float)
        self.stiffness[self.gripper_index], self.damping[self.gripper_index] = kp, kd
        self.torque_limits = np.asarray(spec.torque_limits, float)
        self.control_dt = spec.control_dt
        self.kinematics = KeypointKinematics(self.config.keypoints)
        self._all = KeypointKinematics(KEYPOINT_NAMES)
        self.observation = Twist2Observation(spec)
        self.last_action = np.zeros(spec.num_actions)
        self._widths = np.zeros(2)
        self._reference = STANDING_REFERENCE.copy()
        """The last reference the tracker followed."""
        self._stance_from: np.ndarray | None = None
        self._stance_steps = 0

    def reset(self) -> None:
        self._stance_from = None
        self._reference = STANDING_REFERENCE.copy()
        self.reference.reset()
        self.observation.reset()
        self.last_action = np.zeros(self.spec.num_actions)

    def keypoint_poses(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """The robot's ``(M, 3)``/``(M, 4)`` keypoints of the interface."""
        return self.kinematics.poses(state)

    def chunk_reference(self, state: RobotState, chunk: Chunk) -> np.ndarray:
        """The 35-number reference of this step (its wrist-yaw entries: the grippers)."""
        robot_pos, robot_quat = self._all.poses(state)
        pos, quat, lin_vel, ang_vel, joints = self.reference.step(chunk, state.time, robot_pos,
                                                                  robot_quat)
        self._widths = chunk.widths_at(state.time)[0]
        joints[self.gripper_index] = self.transmission.angle(self._widths)
        return mimic_observation(pos, quat, lin_vel, ang_vel, joints)

    def _run(self, state: RobotState, reference: np.ndarray) -> ControlOutput:
        obs = self.observation.step(reference, state.joint_pos, state.joint_vel,
                                    state.imu_ang_vel, state.base_quat)
        action = self.policy(obs)
        self.observation.record_action(action)
        self.last_action = action
        targets = self.spec.targets(action)
        targets[self.gripper_index] = self.transmission.angle(self._widths)
        return ControlOutput(np.clip(targets, self.lower, self.upper), action, obs)

    def step(self, state: RobotState, chunk: Chunk) -> ControlOutput:
        self._stance_from = None
        self._reference = self.chunk_reference(state, chunk)
        return self._run(state, self._reference)

    def stance_step(self, state: RobotState) -> ControlOutput:
        """One step towards and on the standing reference, the grippers where they were
        commanded."""
        if self._stance_from is None:
            self._stance_from, self._stance_steps = self._reference.copy(), 0
        self._stance_steps += 1
        blend = min(1.0, self._stance_steps * self.control_dt
                    / max(self.config.stance_blend_s, 1e-6))
        stance = STANDING_REFERENCE.copy()
        stance[6 + self.gripper_index] = self.transmission.angle(self._widths)
        self._reference = (1 - blend) * self._stance_from + blend * stance
        return self._run(state, self._reference)
