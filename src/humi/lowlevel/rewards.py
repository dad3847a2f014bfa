r"""The low-level reward terms (the paper's table), as batched torch functions.

Tracking terms are :math:`\exp(-e/\sigma^2)` of a mean squared error :math:`e` over the
tracked bodies (position 0.3 m, rotation 0.4 rad, linear velocity 1.0 m/s, angular velocity
:math:`\pi` rad/s; weight 1 each). The adaptive end-effector terms use a tolerance set by the
reference end-effector speed,

.. math:: \sigma(v) = \mathrm{clip}\Big(\frac{v - v_{min}}{v_{max} - v_{min}}
          (\sigma_{max} - \sigma_{min}) + \sigma_{min},\ \sigma_{min},\ \sigma_{max}\Big),

with :math:`v_{min} = 0.05`, :math:`v_{max} = 0.1` m/s, :math:`\sigma_p \in [0.01, 0.1]` m and
:math:`\sigma_\theta \in [5°, 20°]`: a slow, precise reach is held tightly, a fast swing
loosely. They count only while the reference base is still (speed under 0.02 m/s), per end
effector: :math:`\mathbb{1}(\|v_{base}\| < 0.02)\exp(-\|p^{ref} - p\|^2/\sigma_p^2)`, averaged
over the end effectors. Penalties: the action rate :math:`\|a_t - a_{t-1}\|^2`
(weight −5e-2; mjlab's ``action_rate_l2``), the number of joints outside their limits (−10,
:func:`joint_limit_violations`), the number of bodies other than ankles, knees and hips whose
contact force exceeds 1 N (−0.1; :func:`humi.lowlevel.mdp.undesired_contact_count` over the
contact sensor of :data:`humi.lowlevel.task.CONTACT_PENALISED`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

WHOLE_BODY_SIGMA = {"position": 0.3, "rotation": 0.4, "linear_velocity": 1.0,
                    "angular_velocity": math.pi}


@dataclass(frozen=True)
class AdaptiveTolerance:
    v_min: float = 0.05
    v_max: float = 0.1
    sigma_p: tuple[float, float] = (0.01, 0.1)
    sigma_theta_deg: tuple[float, float] = (5.0, 20.0)
    base_speed_gate: float = 0.02

    @property
    def sigma_theta(self) -> tuple[float, float]:
        return math.radians(self.sigma_theta_deg[0]), math.radians(self.sigma_theta_deg[1])


def exp_tracking(squared_error: torch.Tensor, sigma: float | torch.Tensor) -> torch.Tensor:
    """:math:`\\exp(-e / \\sigma^2)`."""
    return torch.exp(-squared_error / sigma ** 2)




def quat_error_angle(q_ref: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Rotation angle (rad) of :math:`q_{ref} \\ominus q`, wxyz, any leading shape."""
    dot = (q_ref * q).sum(-1).abs().clamp(max=1.0)
    return 2.0 * torch.acos(dot)


def adaptive_sigma(speed: torch.Tensor, v_min: float, v_max: float, sigma_min: float,
                   sigma_max: float) -> torch.Tensor:
    """The paper's interpolated tolerance (see the module docstring)."""
    f = (speed - v_min) / (v_max - v_min) * (sigma_max - sigma_min) + sigma_min
    return f.clamp(sigma_min, sigma_max)


def adaptive_ee_position(p_ref: torch.Tensor, p: torch.Tensor, v_ee_ref: torch.Tensor,
                         v_base_ref: torch.Tensor, tol: AdaptiveTolerance,
                         sigma_min: float | None = None) -> torch.Tensor:
    """``(N, E, 3)`` end-effector positions and reference velocities, ``(N, 3)`` reference
    base velocity: the gated, tolerance-adapted reward ``(N,)``. ``sigma_min`` overrides the
    lower bound (the curriculum anneals it)."""
    lo = tol.sigma_p[0] if sigma_min is None else sigma_min
    sigma = adaptive_sigma(v_ee_ref.norm(dim=-1), tol.v_min, tol.v_max, lo, tol.sigma_p[1])
    reward = exp_tracking(((p_ref - p) ** 2).sum(-1), sigma)
    gate = (v_base_ref.norm(dim=-1) < tol.base_speed_gate).float()
    return gate * reward.mean(-1)


def adaptive_ee_rotation(q_ref: torch.Tensor, q: torch.Tensor, v_ee_ref: torch.Tensor,
                         v_base_ref: torch.Tensor, tol: AdaptiveTolerance) -> torch.Tensor:
    lo, hi = tol.sigma_theta
    sigma = adaptive_sigma(v_ee_ref.norm(dim=-1), tol.v_min, tol.v_max, lo, hi)
    reward = exp_tracking(quat_error_angle(q_ref, q) ** 2, sigma)
    gate = (v_base_ref.norm(dim=-1) < tol.base_speed_gate).float()
    return gate * reward.mean(-1)




def joint_limit_violations(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor
                           ) -> torch.Tensor:
    """Number of joints outside the open interval (lower, upper), ``(N,)``."""
    return ((q <= lower) | (q >= upper)).float().sum(-1)
