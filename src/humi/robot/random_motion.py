"""Smooth random robot motions, for testing the IK against known-feasible targets.

Joints move as sums of a few low-frequency sinusoids around the natural posture, clipped
inside their limits; the base drifts and turns slowly. Motions that bring a configured
self-collision pair within a clearance are rejected and redrawn, so forward kinematics of
the result is a target set the IK can meet exactly.
"""

from __future__ import annotations

import mujoco
import numpy as np

from humi.geometry import quat_from_euler
from humi.robot.g1 import G1Robot


def random_robot_motion(
    robot: G1Robot,
    seconds: float = 4.0,
    fps: float = 50.0,
    seed: int = 0,
    amplitude: float = 0.35,
    max_frequency: float = 0.6,
    geom_pairs: list[tuple[int, int]] | None = None,
    clearance: float = 0.03,
    max_draws: int = 50,
) -> tuple[np.ndarray, np.ndarray]:
    """``(time, qpos)`` of a smooth, collision-free random motion (wrist yaw held at zero).

    Args:
        amplitude: peak joint excursion from the natural posture, radians.
        max_frequency: highest sinusoid frequency, Hz.
        geom_pairs: geom-id pairs that must stay ``clearance`` apart (none: no check).
    """
    rng = np.random.default_rng(seed)
    n = round(seconds * fps) + 1
    t = np.arange(n) / fps
    model = robot.model
    data = mujoco.MjData(model)
    lim = robot.joint_limits
    for _ in range(max_draws):

        def wave(dims: int, amp: float) -> np.ndarray:
            out = np.zeros((n, dims))
            for _ in range(3):
                freq = rng.uniform(0.1, max_frequency, dims)
                phase = rng.uniform(0, 2 * np.pi, dims)
                out += rng.uniform(-1, 1, dims) * np.sin(2 * np.pi * freq * t[:, None] + phase)
            return amp * out / 3.0

        qpos = np.repeat(robot.natural_qpos[None], n, axis=0)
        joints = qpos[:, robot.joint_qpos_adr] + wave(len(robot.joint_names), amplitude)
        joints = np.clip(joints, lim[:, 0] + 0.05, lim[:, 1] - 0.05)
        joints[:, robot.gripper_joint_index] = 0.0
        qpos[:, robot.joint_qpos_adr] = joints
        qpos[:, :3] += wave(3, 0.1) * np.array([1.0, 1.0, 0.5])
        qpos[:, 3:7] = quat_from_euler(wave(3, 0.25) * np.array([0.3, 0.3, 1.0]), "xyz")
        if geom_pairs is None or _clear(model, data, qpos, geom_pairs, clearance):
            return t, qpos
    raise RuntimeError(f"no collision-free motion in {max_draws} draws; lower the amplitude")


def _clear(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    qpos: np.ndarray,
    pairs: list[tuple[int, int]],
    clearance: float,
) -> bool:
    fromto = np.zeros(6)
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for g1, g2 in pairs:
            if mujoco.mj_geomDistance(model, data, g1, g2, clearance, fromto) < clearance:
                return False
    return True
