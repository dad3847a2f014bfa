r"""Variable-speed playback of reference motions, and the reset pose shift.

Each environment has a phase :math:`\phi` (seconds into its motion) that advances by
:math:`s\,\delta t` per control step, with the speed :math:`s` redrawn every 0.02 s (every
control step at 50 Hz) from :math:`N(1, \sigma^2)` truncated to [0.25, 1.25]
(:func:`sample_speed`, exact inverse-CDF sampling, so the truncation never piles mass at the
bounds). The reference at a fractional phase interpolates the motion's frames (positions and
joint angles linearly, orientations by slerp) and scales its velocities by :math:`s`
(:func:`reference_at`): played faster, the same path moves faster.

The reset pose shift: an episode whose command starts at :math:`t_{reset}` starts the robot at
the reference pose of :math:`t_{reset} + U[-0.05, 0.05]` s (:func:`reset_shift`).
"""

from __future__ import annotations

import math

import torch

from humi.geometry_torch import quat_slerp

SPEED_RANGE = (0.25, 1.25)
RESET_SHIFT_S = 0.05


def _normal_cdf(x: torch.Tensor) -> torch.Tensor:
    return 0.5 * (1.0 + torch.erf(x / math.sqrt(2.0)))


def sample_speed(n: int, sigma: float, generator: torch.Generator | None = None,
                 bounds: tuple[float, float] = SPEED_RANGE, device: str = "cpu"
                 ) -> torch.Tensor:
    """``n`` speeds from :math:`N(1, \\sigma^2)` truncated to ``bounds`` (inverse CDF)."""
    lo, hi = bounds
    if sigma <= 0:
        return torch.ones(n, device=device).clamp(lo, hi)
    a = _normal_cdf(torch.tensor((lo - 1.0) / sigma, dtype=torch.float64))
    b = _normal_cdf(torch.tensor((hi - 1.0) / sigma, dtype=torch.float64))
    u = torch.rand(n, generator=generator, dtype=torch.float64)
    p = (a + u * (b - a)).clamp(1e-15, 1 - 1e-15)
    x = 1.0 + sigma * math.sqrt(2.0) * torch.erfinv(2.0 * p - 1.0)
    return x.clamp(lo, hi).to(device=device, dtype=torch.float32)


def reset_shift(n: int, generator: torch.Generator | None = None, device: str = "cpu"
                ) -> torch.Tensor:
    """``n`` time shifts from U[-0.05, 0.05] s."""
    u = torch.rand(n, generator=generator)
    return ((2.0 * u - 1.0) * RESET_SHIFT_S).to(device)


def reference_at(motion: dict[str, torch.Tensor], phase: torch.Tensor, fps: float,
                 speed: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The reference of each environment at its fractional ``phase`` (s), ``(N,)``.

    ``motion`` holds one motion's frames, any of ``joint_pos``, ``joint_vel`` (T, J),
    ``body_pos_w``, ``body_lin_vel_w``, ``body_ang_vel_w`` (T, B, 3), ``body_quat_w``
    (T, B, 4). Velocities are scaled by ``speed``.
    """
    frames = next(iter(motion.values())).shape[0]
    x = (phase * fps).clamp(0.0, frames - 1)
    lo = x.floor().long().clamp(max=frames - 1)
    hi = (lo + 1).clamp(max=frames - 1)
    f = (x - lo.float())
    out = {}
    for key, value in motion.items():
        a, b = value[lo], value[hi]
        w = f.view(-1, *([1] * (a.ndim - 1)))
        out[key] = quat_slerp(a, b, w) if key.endswith("quat_w") else (1 - w) * a + w * b
    if speed is not None:
        for key in ("joint_vel", "body_lin_vel_w", "body_ang_vel_w"):
            if key in out:
                out[key] = out[key] * speed.view(-1, *([1] * (out[key].ndim - 1)))
    return out


def advance(phase: torch.Tensor, speed: torch.Tensor, dt: float) -> torch.Tensor:
    return phase + speed * dt
