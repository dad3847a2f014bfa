"""HuMI's grippers in the simulation: the wrist-yaw drives follow the commanded width.

On HuMI's G1 the wrist-yaw motors open and close the UMI-style grippers (DESIGN §2), so the
policy does not choose them: every control step this action term sets their position
targets from the motion command's gripper width (interpolated at the command's phase)
through :class:`humi.robot.GripperTransmission`. It takes no policy input.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from mjlab.envs.mdp.actions import JointPositionAction, JointPositionActionCfg

from humi.robot import GRIPPER_JOINT_NAMES, GripperTransmission


@dataclass(kw_only=True)
class GripperActionCfg(JointPositionActionCfg):
    actuator_names: tuple[str, ...] = GRIPPER_JOINT_NAMES
    preserve_order: bool = True
    command_name: str = "motion"
    transmission: GripperTransmission = field(default_factory=GripperTransmission)

    def build(self, env) -> GripperAction:
        return GripperAction(self, env)


class GripperAction(JointPositionAction):
    cfg: GripperActionCfg

    def __init__(self, cfg: GripperActionCfg, env) -> None:
        super().__init__(cfg, env)
        self._env = env
        self._action_dim = 0
        self._raw_actions = torch.zeros(self.num_envs, 0, device=self.device)

    def process_actions(self, actions: torch.Tensor) -> None:
        del actions  # no policy input: the command decides

    def apply_actions(self) -> None:
        width = self._env.command_manager.get_term(self.cfg.command_name).gripper_width
        target = self.cfg.transmission.angle(width)
        self._entity.set_joint_position_target(target, joint_ids=self._target_ids)
