"""The gripper-TCP tracking figures of the motion command: what the end-effector rewards,
the evaluation and the command's own logged metrics measure. They take the command, and the
command imports them (never the mdp terms, which read the command from the environment).
"""

from __future__ import annotations

import functools

import torch
from mjlab.tasks.tracking.mdp.commands import MotionCommand
from mjlab.utils.lab_api.math import quat_apply

from humi.lowlevel import rewards as r

END_EFFECTORS = ("left_wrist_pitch_link", "right_wrist_pitch_link")
"""The links the gripper TCPs are measured from. Not the wrist-yaw links: their yaw is the
gripper drive (it follows the commanded width, while the IK's reference holds it at zero), so
a TCP on them would turn with every opening of the gripper."""


@functools.cache
def tcp_in_wrist_pitch() -> tuple[float, float, float]:
    """The gripper TCP in ``*_wrist_pitch_link`` (humi.robot's keypoint link of the gripper;
    the same on both sides)."""
    from humi.robot.g1 import default_robot

    links = default_robot().keypoint_links
    if links["left_gripper"].link != END_EFFECTORS[0]:
        raise RuntimeError("the gripper keypoint is not on the wrist-pitch link")
    return links["left_gripper"].pos


def _ee_index(cmd: MotionCommand) -> list[int]:
    return [cmd.cfg.body_names.index(b) for b in END_EFFECTORS]


def _tcp(pos: torch.Tensor, quat: torch.Tensor) -> torch.Tensor:
    offset = torch.tensor(tcp_in_wrist_pitch(), device=pos.device).expand_as(pos)
    return pos + quat_apply(quat, offset)


def ee_state(cmd: MotionCommand) -> dict[str, torch.Tensor]:
    """Both grippers' TCP poses (reference and robot), TCP and base velocities."""
    idx = _ee_index(cmd)
    ref_q = cmd.body_quat_relative_w[:, idx]
    q = cmd.robot_body_quat_w[:, idx]
    ref_p = _tcp(cmd.body_pos_relative_w[:, idx], ref_q)
    p = _tcp(cmd.robot_body_pos_w[:, idx], q)
    lin, ang = cmd.body_lin_vel_w[:, idx], cmd.body_ang_vel_w[:, idx]
    lever = quat_apply(cmd.body_quat_w[:, idx],
                       torch.tensor(tcp_in_wrist_pitch(), device=lin.device).expand_as(lin))
    return {"ref_p": ref_p, "p": p, "ref_q": ref_q, "q": q,
            "v_ee": lin + torch.cross(ang, lever, dim=-1),
            "v_base": cmd.body_lin_vel_w[:, cmd.cfg.body_names.index("pelvis")]}


def ee_tracking_error(cmd: MotionCommand) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 2) TCP position error (m) and rotation error (rad): the evaluation's figures."""
    s = ee_state(cmd)
    return (s["ref_p"] - s["p"]).norm(dim=-1), r.quat_error_angle(s["ref_q"], s["q"])
