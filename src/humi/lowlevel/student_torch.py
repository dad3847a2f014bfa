"""The student's keypoint command in torch, batched over mjlab's environments on the
training device: the twin of :func:`humi.lowlevel.student.keypoint_command`, which the robot
runs in NumPy (the math is in that module's docstring; tests hold the two equal)."""

from __future__ import annotations

import torch

from humi.geometry_torch import (
    quat_conj,
    quat_mul,
    quat_rotate_inverse,
    quat_to_matrix,
    quat_to_rotvec,
)
from humi.lowlevel.student import StudentObservationConfig, check_reference_shape


def keypoint_command(config: StudentObservationConfig, ref_pos: torch.Tensor,
                     ref_quat: torch.Tensor, ref_now_pos: torch.Tensor,
                     ref_now_quat: torch.Tensor, kp_pos: torch.Tensor, kp_quat: torch.Tensor,
                     base_pos: torch.Tensor, base_quat: torch.Tensor) -> torch.Tensor:
    """The command :math:`c_t`, ``(N, command_dim)``, batched on torch tensors: the twin of
    :func:`humi.lowlevel.student.keypoint_command` (same arguments)."""
    n, w, m = check_reference_shape(config, tuple(ref_pos.shape))
    qb = base_quat[:, None, None, :].expand(n, w, m, 4)
    local_pos = quat_rotate_inverse(qb, ref_pos - base_pos[:, None, None, :])
    local_rot = quat_to_matrix(quat_mul(quat_conj(qb), ref_quat))[..., :2].flatten(-2)
    delta_pos = quat_rotate_inverse(qb, ref_pos - kp_pos[:, None])
    delta_rot = quat_rotate_inverse(
        qb, quat_to_rotvec(quat_mul(ref_quat, quat_conj(kp_quat[:, None].expand_as(ref_quat)))))
    sighted = torch.cat([local_pos, local_rot, delta_pos, delta_rot], dim=-1)  # (N, W, M, 15)

    q_now = ref_now_quat[:, None].expand_as(ref_quat)
    blind_pos = quat_rotate_inverse(q_now, ref_pos - ref_now_pos[:, None])
    blind_rot = quat_to_rotvec(quat_mul(quat_conj(q_now), ref_quat))
    blind = torch.cat([blind_pos, blind_rot], dim=-1)  # (N, W, M, 6)

    parts = [sighted[:, :, i] if s else blind[:, :, i]
             for i, s in enumerate(config.tracked_absolute)]
    return torch.cat(parts, dim=-1).reshape(n, -1)
