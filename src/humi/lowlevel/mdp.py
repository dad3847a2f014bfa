"""The task's observation, reward and curriculum terms on a running mjlab environment.

Thin adapters: they read the environment (the motion command, the robot, a contact sensor)
and call the batched formulas of :mod:`humi.lowlevel.rewards`.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import torch
from mjlab.utils.lab_api.math import (
    matrix_from_quat,
    quat_apply_inverse,
    quat_inv,
    quat_mul,
)

from humi.geometry_torch import frame_points
from humi.lowlevel import metrics
from humi.lowlevel import rewards as r
from humi.lowlevel.metrics import ee_state
from humi.lowlevel.schedules import Curriculum, iteration
from humi.lowlevel.student import StudentObservationConfig
from humi.lowlevel.student_torch import keypoint_command
from humi.robot.keypoints import DEFAULT_INTERFACE

if TYPE_CHECKING:
    from mjlab.envs import ManagerBasedRlEnv

    from humi.lowlevel.motion_command import HumiMotionCommand

def _command(env: ManagerBasedRlEnv, name: str = "motion") -> HumiMotionCommand:
    return env.command_manager.get_term(name)


# ------------------------------------------------------------------------- observations


def _to_anchor(cmd: HumiMotionCommand, vec_w: torch.Tensor) -> torch.Tensor:
    q = cmd.robot_anchor_quat_w[:, None, :].expand(-1, vec_w.shape[1], -1)
    return quat_apply_inverse(q, vec_w)


def reference_body_pos_b(env: ManagerBasedRlEnv, command_name: str = "motion"
                         ) -> torch.Tensor:
    """Reference link positions relative to the robot's anchor, in its frame, flattened."""
    cmd = _command(env, command_name)
    rel = cmd.body_pos_relative_w - cmd.robot_anchor_pos_w[:, None, :]
    return _to_anchor(cmd, rel).flatten(1)


def reference_body_ori_b(env: ManagerBasedRlEnv, command_name: str = "motion"
                         ) -> torch.Tensor:
    """Reference link orientations in the robot anchor's frame (first two matrix columns)."""
    cmd = _command(env, command_name)
    q_anchor = cmd.robot_anchor_quat_w[:, None, :].expand(-1, cmd.body_quat_relative_w.shape[1],
                                                          -1)
    m = matrix_from_quat(quat_mul(quat_inv(q_anchor), cmd.body_quat_relative_w))
    return m[..., :2].flatten(1)


def body_pos_error_b(env: ManagerBasedRlEnv, command_name: str = "motion") -> torch.Tensor:
    """Reference minus current link positions, in the robot anchor's frame."""
    cmd = _command(env, command_name)
    return _to_anchor(cmd, cmd.body_pos_relative_w - cmd.robot_body_pos_w).flatten(1)


def body_ori_error(env: ManagerBasedRlEnv, command_name: str = "motion") -> torch.Tensor:
    """Reference ⊖ current link orientations as rotation vectors (world axes)."""
    cmd = _command(env, command_name)
    delta = quat_mul(cmd.body_quat_relative_w, quat_inv(cmd.robot_body_quat_w))
    delta = torch.where(delta[..., :1] < 0, -delta, delta)
    angle = 2.0 * torch.atan2(delta[..., 1:].norm(dim=-1, keepdim=True), delta[..., :1])
    axis = delta[..., 1:] / delta[..., 1:].norm(dim=-1, keepdim=True).clamp(min=1e-9)
    return (axis * angle).flatten(1)


@functools.cache
def _keypoint_links(interface: str, body_names: tuple[str, ...], device: str
                    ) -> tuple[tuple[int, ...], torch.Tensor, torch.Tensor]:
    from humi.robot import default_robot

    links = [default_robot().keypoint_links[k] for k in StudentObservationConfig(
        interface=interface).keypoints]
    missing = [k.link for k in links if k.link not in body_names]
    if missing:
        raise RuntimeError(f"keypoint links {missing} are not tracked by the motion command")
    return (tuple(body_names.index(k.link) for k in links),
            torch.tensor([k.pos for k in links], device=device),
            torch.tensor([k.quat for k in links], device=device))


def keypoint_poses(env: ManagerBasedRlEnv, interface: str, command_name: str = "motion"
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """The robot's keypoint poses ``(N, M, 3|4)``: its links (forward kinematics of its
    joints on the real robot) with the keypoint offsets."""
    cmd = _command(env, command_name)
    idx, off_p, off_q = _keypoint_links(interface, tuple(cmd.cfg.body_names), str(cmd.device))
    return frame_points(cmd.robot_body_pos_w[:, list(idx)], cmd.robot_body_quat_w[:, list(idx)],
                        off_p, off_q)


def student_keypoint_command(env: ManagerBasedRlEnv, interface: str = DEFAULT_INTERFACE,
                             waypoints: int = 10, horizon_s: float = 2.0,
                             blind_mode: str = "relative", command_name: str = "motion"
                             ) -> torch.Tensor:
    """The student's command :math:`c_t` (:func:`humi.lowlevel.student_torch.keypoint_command`)
    from the motion's keypoint frames at the waypoint times of the reference timeline."""
    config = StudentObservationConfig(interface=interface, waypoints=waypoints,
                                      horizon_s=horizon_s, control_dt=env.step_dt,
                                      blind_mode=blind_mode)
    cmd = _command(env, command_name)
    idx, off_p, off_q = _keypoint_links(interface, tuple(cmd.cfg.body_names), str(cmd.device))
    delays = torch.tensor([0.0, *config.waypoint_offsets_s], device=cmd.device,
                          dtype=torch.float32)
    ref_pos, ref_quat = cmd.keypoint_reference(idx, off_p, off_q, delays)
    kp_pos, kp_quat = keypoint_poses(env, interface, command_name)
    robot = env.scene["robot"]
    return keypoint_command(config, ref_pos[:, 1:], ref_quat[:, 1:], ref_pos[:, 0],
                            ref_quat[:, 0], kp_pos, kp_quat, robot.data.root_link_pos_w,
                            robot.data.root_link_quat_w)


# ------------------------------------------------------------------------- rewards


def adaptive_ee_position(env: ManagerBasedRlEnv, command_name: str = "motion",
                         sigma_min: float = 0.01) -> torch.Tensor:
    s = ee_state(_command(env, command_name))
    return r.adaptive_ee_position(s["ref_p"], s["p"], s["v_ee"], s["v_base"],
                                  r.AdaptiveTolerance(), sigma_min=sigma_min)


def adaptive_ee_rotation(env: ManagerBasedRlEnv, command_name: str = "motion") -> torch.Tensor:
    s = ee_state(_command(env, command_name))
    return r.adaptive_ee_rotation(s["ref_q"], s["q"], s["v_ee"], s["v_base"],
                                  r.AdaptiveTolerance())


def joint_limit_count(env: ManagerBasedRlEnv) -> torch.Tensor:
    robot = env.scene["robot"]
    limits = robot.data.soft_joint_pos_limits
    return r.joint_limit_violations(robot.data.joint_pos, limits[..., 0], limits[..., 1])


def undesired_contact_count(env: ManagerBasedRlEnv, sensor_name: str,
                            threshold: float = 1.0) -> torch.Tensor:
    """Bodies (the sensor's primaries: all but ankles, knees, hips) pushing over 1 N."""
    data = env.scene[sensor_name].data
    force = data.force.view(env.num_envs, -1, 3)
    return (force.norm(dim=-1) > threshold).float().sum(-1)


def ee_tracking_error(env: ManagerBasedRlEnv, command_name: str = "motion"
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`humi.lowlevel.metrics.ee_tracking_error` of the environment's command."""
    return metrics.ee_tracking_error(_command(env, command_name))


# ------------------------------------------------------------------------- curriculum


def humi_curriculum(env: ManagerBasedRlEnv, env_ids: torch.Tensor, curriculum: Curriculum,
                    steps_per_env: int = 24, command_name: str = "motion"
                    ) -> dict[str, torch.Tensor]:
    """The paper's schedules at the current PPO iteration: the adaptive end-effector
    rewards' weight and position tolerance floor, and the speed augmentation's sigma."""
    del env_ids
    it = iteration(env.common_step_counter, steps_per_env)
    weight = curriculum.ee_reward_weight(it)
    for name in ("ee_position", "ee_rotation"):
        env.reward_manager.get_term_cfg(name).weight = weight
    env.reward_manager.get_term_cfg("ee_position").params["sigma_min"] = curriculum.sigma_p_min(it)
    _command(env, command_name).speed_sigma = curriculum.speed_std(it)
    return {"iteration": torch.tensor(float(it)), "ee_weight": torch.tensor(weight),
            "speed_sigma": torch.tensor(curriculum.speed_std(it))}
