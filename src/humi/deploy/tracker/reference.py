r"""Keypoint chunks to whole-body references for a released tracker.

A tracker such as TWIST2's follows a whole-body reference (the root's motion and 29 joint
positions), not keypoints. Each control step at time :math:`t` takes the chunk at
:math:`t' = t + \ell` (:math:`\ell` the tracker's lead: TWIST2's motion server sends one step
ahead) and makes:

* the **joints** by humi's streaming IK (:class:`humi.ik.solver.WholeBodyIK`, warm-started
  from the previous step) on the five keypoints: the chunk's, and for the keypoints the chunk
  does not carry (the feet of ``ee_pelvis``) the robot's own, so that they stay where they
  are;
* the **root** from the chunk's pelvis: its pose at :math:`t'`, and its velocities by central
  differences over :math:`t' \pm \Delta t`,

  .. math:: v = \frac{p(t'+\Delta t) - p(t'-\Delta t)}{2\Delta t}, \qquad
            \omega = \frac{\log\big(q(t'+\Delta t)\,q(t'-\Delta t)^{-1}\big)}{2\Delta t}.

**The root in the world.** A tracker like TWIST2's follows the root's *velocity* and yaw rate,
so its position and heading drift from where the chunk puts the pelvis: on the bundled
sample's brisk walks (0.9 m/s) it walks at about 0.55 m/s and veers, in their MuJoCo model as
in humi's (docs/deploy.md). Pulling the velocity towards the target (a proportional term on
the position and heading errors) was tried and pushed it past its envelope: it then fell on
two of the three episodes, so the reference passes the chunk's motion as it is.

**Blind keypoints** (pelvis, feet) keep the interface's meaning: with ``blind_mode``
``relative`` (the paper's) only their displacement within the chunk counts, applied to where
the robot had them when the chunk arrived:
:math:`T(t) = T^{robot}_{k}(t_0)\,C_k(t_0)^{-1}\,C_k(t)` for the chunk's pose :math:`C_k`
and its arrival :math:`t_0`; ``absolute`` takes the chunk's poses as they are. The grippers
are targets in the world either way.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from humi.errors import ConfigError
from humi.geometry import pose_compose, quat_conjugate, quat_multiply, quat_rotate, so3_log
from humi.highlevel.actions import Chunk
from humi.robot import BLIND_KEYPOINTS, KEYPOINT_NAMES

BlindMode = Literal["relative", "absolute"]


def _inverse(pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    inv = quat_conjugate(quat)
    return -quat_rotate(inv, pos), inv


class ChunkToReference:
    """The joints and root motion a tracker follows, from keypoint chunks (see the module
    docstring). Needs mink (the IK) and mjlab (humi's G1)."""

    def __init__(self, keypoints: tuple[str, ...], blind_mode: BlindMode = "relative",
                 lead_s: float = 0.02, dt: float = 0.02) -> None:
        from humi.ik import IKConfig
        from humi.ik.solver import WholeBodyIK
        from humi.robot import default_robot

        if "pelvis" not in keypoints:
            raise ConfigError(f"a tracker follows the pelvis: the interface {list(keypoints)}"
                              " has none (use ee_pelvis or ee_pelvis_feet)")
        if blind_mode not in ("relative", "absolute"):
            raise ConfigError(f"blind_mode {blind_mode!r}: use 'relative' or 'absolute'")
        self.keypoints, self.blind_mode = tuple(keypoints), blind_mode
        self.lead_s, self.dt = float(lead_s), float(dt)
        self.robot = default_robot()
        self.ik = WholeBodyIK(self.robot, IKConfig())
        self._in_chunk = [KEYPOINT_NAMES.index(k) for k in self.keypoints]
        self._blind = np.array([k in BLIND_KEYPOINTS and blind_mode == "relative"
                                for k in self.keypoints])
        self._pelvis = self.keypoints.index("pelvis")
        self.reset()

    def reset(self) -> None:
        self.ik.reset()
        self._chunk: Chunk | None = None
        self._anchor: tuple[np.ndarray, np.ndarray] | None = None

    def _adopt(self, chunk: Chunk, t: float, robot_pos: np.ndarray,
               robot_quat: np.ndarray) -> None:
        """A new chunk: the transforms that put its blind keypoints where the robot has them
        (identity for the others)."""
        pos, quat = chunk.at(t)
        inv_pos, inv_quat = _inverse(pos[0], quat[0])
        a_pos, a_quat = pose_compose(robot_pos[self._in_chunk], robot_quat[self._in_chunk],
                                     inv_pos, inv_quat)
        a_pos[~self._blind] = 0.0
        a_quat[~self._blind] = [1.0, 0.0, 0.0, 0.0]
        self._chunk, self._anchor = chunk, (a_pos, a_quat)

    def targets(self, chunk: Chunk, times: np.ndarray, robot_pos: np.ndarray,
                robot_quat: np.ndarray, now: float) -> tuple[np.ndarray, np.ndarray]:
        """``(n, K, 3)``/``(n, K, 4)`` targets of the chunk's keypoints at ``times``, blind
        ones anchored; ``robot_*``: the robot's (5, ...) keypoint poses now."""
        if chunk is not self._chunk:
            self._adopt(chunk, now, robot_pos, robot_quat)
        pos, quat = chunk.at(times)
        a_pos, a_quat = self._anchor
        n = len(times)
        return pose_compose(np.broadcast_to(a_pos, (n, *a_pos.shape)),
                            np.broadcast_to(a_quat, (n, *a_quat.shape)), pos, quat)

    def step(self, chunk: Chunk, t: float, robot_pos: np.ndarray, robot_quat: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The reference at ``t + lead``: the root's pose, world linear and angular velocity,
        and the 29 joints (MJCF order); ``robot_*``: the robot's (5, ...) keypoints now."""
        t_ref = t + self.lead_s
        times = np.array([t_ref - self.dt, t_ref, t_ref + self.dt])
        pos, quat = self.targets(chunk, times, robot_pos, robot_quat, t)
        ik_pos, ik_quat = robot_pos.copy(), robot_quat.copy()
        ik_pos[self._in_chunk], ik_quat[self._in_chunk] = pos[1], quat[1]
        qpos = self.ik.stream(ik_pos, ik_quat, time=t_ref)
        p = pos[:, self._pelvis]
        q = quat[:, self._pelvis]
        lin_vel = (p[2] - p[0]) / (2 * self.dt)
        ang_vel = so3_log(quat_multiply(q[2], quat_conjugate(q[0]))) / (2 * self.dt)
        return p[1], q[1], lin_vel, ang_vel, qpos[self.robot.joint_qpos_adr]
