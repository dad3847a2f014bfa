r"""Batched SO(3)/SE(3) helpers on torch tensors: the twin of :mod:`humi.geometry` for the
low-level controller's observation, which runs batched on the training GPU and, with the
same code, on the robot (one environment, CPU).

Same conventions as :mod:`humi.geometry`: quaternions are ``wxyz``, any leading shape,
rotation vectors are axis times angle. Kept free of mjlab on purpose: importing mjlab loads
warp and sets ``MUJOCO_GL``, which the deployment runtime does not need.
"""

from __future__ import annotations

import torch


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product :math:`a \\otimes b`."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack((
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ), dim=-1)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    """The inverse of a unit quaternion."""
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """:math:`R(q)\\,v`, by :math:`v + 2w (u \\times v) + 2 u \\times (u \\times v)`."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def quat_rotate_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """:math:`R(q)^\\top v`: a world vector in the frame of ``q``."""
    return quat_rotate(quat_conj(q), v)


def quat_to_rotvec(q: torch.Tensor) -> torch.Tensor:
    """The rotation vector of ``q`` (the shorter way round: angle in [0, pi])."""
    q = torch.where(q[..., :1] < 0, -q, q)
    norm = q[..., 1:].norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(norm, q[..., :1])
    # angle / sin(angle / 2) -> 2 as the angle vanishes.
    scale = torch.where(norm > 1e-9, angle / norm.clamp(min=1e-12), torch.full_like(norm, 2.0))
    return q[..., 1:] * scale


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """``(..., 3, 3)`` rotation matrices."""
    w, x, y, z = q.unbind(-1)
    return torch.stack((
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ), dim=-1).reshape(*q.shape[:-1], 3, 3)


def quat_slerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Shortest-path slerp of ``a`` to ``b``, ``t`` broadcast over the last axis."""
    dot = (a * b).sum(-1, keepdim=True)
    b = torch.where(dot < 0, -b, b)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    small = theta < 1e-6
    sin = torch.sin(theta).clamp(min=1e-12)
    wa = torch.where(small, 1.0 - t, torch.sin((1.0 - t) * theta) / sin)
    wb = torch.where(small, t, torch.sin(t * theta) / sin)
    out = wa * a + wb * b
    return out / out.norm(dim=-1, keepdim=True)


def frame_points(link_pos: torch.Tensor, link_quat: torch.Tensor, offset_pos: torch.Tensor,
                 offset_quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Poses of frames rigidly attached to links: :math:`p = p_l + R_l\\,o_p`,
    :math:`q = q_l \\otimes o_q`; ``offset_*`` broadcast against ``link_*``."""
    pos = link_pos + quat_rotate(link_quat, offset_pos.expand_as(link_pos))
    return pos, quat_mul(link_quat, offset_quat.expand_as(link_quat))
