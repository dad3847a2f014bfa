r"""The student's observation (paper appendix, "Observation"): the same numbers in training
(mjlab, batched), in sim-to-sim evaluation and on the robot.

.. math:: O^{stu}_t = [\,s_{t-24:t},\; a_{t-25:t-1},\; c_t\,],\qquad
          s = [\,q - q_0,\; v,\; \omega,\; g\,]

a 25-step history (oldest first) of joint positions relative to the default pose, base
linear and angular velocity (the pelvis IMU site, its own frame) and gravity projected into
the pelvis frame, and of the last 25 actions. The command :math:`c_t` holds 10 waypoints
:math:`t_k = t + k\,\Delta t`, :math:`\Delta t = \lfloor 2 / (10\,\delta t) \rfloor\,\delta t`
= 0.2 s at :math:`\delta t` = 0.02 s, for each keypoint of the interface, waypoint-major:

* **sighted** (grippers), 15 numbers: the localized reference
  :math:`R_b^\top (p^{ref}_{t_k} - p_b)` and the first two columns of
  :math:`R_b^\top R^{ref}_{t_k}`, then the deltas to the current pose
  :math:`R_b^\top (p^{ref}_{t_k} - p_t)` and :math:`R_b^\top \log(R^{ref}_{t_k} R_t^\top)`;
  :math:`(p_b, R_b)` is the robot's pelvis, which the robot knows from its pelvis tracker.
* **blind** (pelvis, feet), 6 numbers: the displacement from the keypoint's *reference* at
  :math:`t`, in that reference's frame, :math:`R^{ref\top}_t (p^{ref}_{t_k} - p^{ref}_t)`
  and :math:`\log(R^{ref\top}_t R^{ref}_{t_k})`: relative within each chunk, independent
  of where the chunk is in the world.

Nothing here reads privileged state: the inputs are the robot's proprioception, its pelvis
pose and keypoint poses (forward kinematics of its joint angles), and the keypoint reference
(the high-level chunk at deployment, the motion's keypoint frames in training).

This module is NumPy only (the robot's computer runs it without torch);
:mod:`humi.lowlevel.student_torch` holds the command's batched torch twin that mjlab's
observation term calls in training.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from humi.errors import ConfigError, InputError
from humi.geometry import quat_conjugate, quat_multiply, quat_rotate, quat_to_matrix, so3_log
from humi.robot.keypoints import (
    DEFAULT_INTERFACE,
    INTERFACES,
    SIGHTED_KEYPOINTS,
    InterfaceName,
)

SIGHTED_DIM = 15
BLIND_DIM = 6
STATE_TERMS: tuple[str, ...] = ("joint_pos", "base_lin_vel", "base_ang_vel",
                                "projected_gravity")
"""The state terms of the history, in observation order (then ``actions``, then
``keypoint_command``)."""


@dataclass(frozen=True)
class StudentObservationConfig:
    interface: InterfaceName = DEFAULT_INTERFACE
    """Which keypoints the command carries: the grippers (ee), with the pelvis (ee_pelvis,
    the paper's), or with the pelvis and feet (ee_pelvis_feet)."""
    history: int = 25
    """Steps of proprioception and actions."""
    waypoints: int = 10
    """Command waypoints."""
    horizon_s: float = 2.0
    """Seconds the waypoints span."""
    control_dt: float = 0.02
    """The control period, s."""
    blind_mode: Literal["relative", "absolute"] = "relative"
    """relative (the paper): blind keypoints as displacements within the chunk; absolute
    (the paper's ablation): tracked in the world like the sighted ones."""

    def __post_init__(self) -> None:
        if self.blind_mode not in ("relative", "absolute"):
            raise InputError(f"blind_mode {self.blind_mode!r}: use 'relative' or 'absolute'")
        if self.interface not in INTERFACES:
            raise ConfigError(f"unknown interface {self.interface!r}; use one of "
                            f"{sorted(INTERFACES)}")
        if self.history < 1 or self.waypoints < 1:
            raise ConfigError("history and waypoints must be at least 1")

    @classmethod
    def from_metadata(cls, observation: dict) -> StudentObservationConfig:
        """The configuration an exported policy or checkpoint records (``observation``)."""
        names = ("interface", "history", "waypoints", "horizon_s", "control_dt", "blind_mode")
        return cls(**{k: observation[k] for k in names if k in observation})

    @property
    def keypoints(self) -> tuple[str, ...]:
        return INTERFACES[self.interface]

    @property
    def sighted(self) -> tuple[bool, ...]:
        return tuple(k in SIGHTED_KEYPOINTS for k in self.keypoints)

    @property
    def tracked_absolute(self) -> tuple[bool, ...]:
        """Which keypoints get the world-frame (sighted) encoding."""
        if self.blind_mode == "absolute":
            return tuple(True for _ in self.keypoints)
        return self.sighted

    @property
    def waypoint_step_s(self) -> float:
        """:math:`\\Delta t`, a whole number of control steps."""
        steps = math.floor(self.horizon_s / (self.waypoints * self.control_dt) + 1e-9)
        return max(steps, 1) * self.control_dt

    @property
    def waypoint_offsets_s(self) -> np.ndarray:
        """:math:`t_k - t`, k = 1..waypoints."""
        return np.arange(1, self.waypoints + 1) * self.waypoint_step_s

    @property
    def command_dim(self) -> int:
        per = sum(SIGHTED_DIM if s else BLIND_DIM for s in self.tracked_absolute)
        return self.waypoints * per

    def layout(self, num_joints: int, num_actions: int) -> list[tuple[str, int]]:
        """``(term, size)`` in observation order; history terms include all their steps."""
        state = {"joint_pos": num_joints, "base_lin_vel": 3, "base_ang_vel": 3,
                 "projected_gravity": 3}
        terms = [(name, self.history * state[name]) for name in STATE_TERMS]
        terms.append(("actions", self.history * num_actions))
        terms.append(("keypoint_command", self.command_dim))
        return terms


def keypoint_command(config: StudentObservationConfig, ref_pos: np.ndarray,
                     ref_quat: np.ndarray, ref_now_pos: np.ndarray, ref_now_quat: np.ndarray,
                     kp_pos: np.ndarray, kp_quat: np.ndarray, base_pos: np.ndarray,
                     base_quat: np.ndarray) -> np.ndarray:
    """The command :math:`c_t`, ``(N, command_dim)``, in NumPy: what the robot computes.
    :func:`humi.lowlevel.student_torch.keypoint_command` is its batched torch twin for
    training (tested equal).

    Args:
        ref_pos, ref_quat: ``(N, W, M, 3|4)`` the reference keypoint poses at the W
            waypoint times, keypoints in ``config.keypoints`` order.
        ref_now_pos, ref_now_quat: ``(N, M, 3|4)`` the reference at the current time.
        kp_pos, kp_quat: ``(N, M, 3|4)`` the robot's keypoint poses now.
        base_pos, base_quat: ``(N, 3|4)`` the robot's pelvis pose.
    """
    ref_pos, ref_quat = np.asarray(ref_pos, float), np.asarray(ref_quat, float)
    n, w, m = check_reference_shape(config, ref_pos.shape)
    qb_inv = quat_conjugate(np.asarray(base_quat, float))[:, None, None, :]
    local_pos = quat_rotate(qb_inv, ref_pos - np.asarray(base_pos, float)[:, None, None, :])
    local_rot = quat_to_matrix(quat_multiply(qb_inv, ref_quat))[..., :2].reshape(n, w, m, 6)
    kp_pos, kp_quat = np.asarray(kp_pos, float)[:, None], np.asarray(kp_quat, float)[:, None]
    delta_pos = quat_rotate(qb_inv, ref_pos - kp_pos)
    delta_rot = quat_rotate(qb_inv, so3_log(quat_multiply(ref_quat, quat_conjugate(kp_quat))))
    sighted = np.concatenate([local_pos, local_rot, delta_pos, delta_rot], axis=-1)

    q_now_inv = quat_conjugate(np.asarray(ref_now_quat, float))[:, None]
    blind_pos = quat_rotate(q_now_inv, ref_pos - np.asarray(ref_now_pos, float)[:, None])
    blind_rot = so3_log(quat_multiply(q_now_inv, ref_quat))
    blind = np.concatenate([blind_pos, blind_rot], axis=-1)

    parts = [sighted[:, :, i] if s else blind[:, :, i]
             for i, s in enumerate(config.tracked_absolute)]
    return np.concatenate(parts, axis=-1).reshape(n, -1)


def check_reference_shape(config: StudentObservationConfig,
                          shape: tuple[int, ...]) -> tuple[int, int, int]:
    """``(N, W, M)`` of a ``(N, W, M, 3)`` reference; raises unless ``W`` and ``M`` are the
    config's waypoints and keypoints."""
    n, w, m = shape[:3]
    if m != len(config.keypoints) or w != config.waypoints:
        raise ConfigError(f"reference has {w} waypoints x {m} keypoints; the config wants "
                        f"{config.waypoints} x {len(config.keypoints)}")
    return n, w, m


class ObservationHistory:
    """Per-term histories in mjlab's order: each term's steps oldest first, terms one after
    another; the first push after a reset fills every step with that value (mjlab's
    ``CircularBuffer`` backfill)."""

    def __init__(self, sizes: dict[str, int], length: int) -> None:
        self.sizes = dict(sizes)
        self.length = length
        self._buffers: dict[str, np.ndarray] | None = None

    def reset(self) -> None:
        self._buffers = None

    def push(self, values: dict[str, np.ndarray]) -> None:
        if set(values) != set(self.sizes):
            raise InputError(f"history terms {sorted(values)}; expected {sorted(self.sizes)}")
        arrays = {k: np.asarray(values[k], np.float32).reshape(self.sizes[k]) for k in values}
        if self._buffers is None:
            self._buffers = {k: np.repeat(v[None], self.length, 0) for k, v in arrays.items()}
            return
        for k, v in arrays.items():
            buf = self._buffers[k]
            buf[:-1] = buf[1:]
            buf[-1] = v

    def flat(self, order: tuple[str, ...]) -> np.ndarray:
        if self._buffers is None:
            raise InputError("the observation history is empty: push a state first")
        return np.concatenate([self._buffers[k].reshape(-1) for k in order])
