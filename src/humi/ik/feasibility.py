"""Feasibility of a robot configuration against keypoint targets.

Per frame: each keypoint's position residual :math:`\\lVert p - p^\\star\\rVert` and
orientation residual :math:`\\theta(q^{-1} q^\\star)`, the minimum distance over the
configured self-collision pairs, the joints at their limits, and an *unreachable* flag
(any valid keypoint beyond the position or orientation bound). Cheap enough to run on every
frame of the live preview: five frame reads, one ``mj_geomDistance`` per geom pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from humi.geometry import quat_distance
from humi.ik.config import CollisionConfig, FeasibilityConfig
from humi.robot import KEYPOINT_NAMES, G1Robot


@dataclass(frozen=True)
class FrameFeasibility:
    """Feasibility of one frame."""

    position_error: np.ndarray
    """(5,) metres; NaN for a keypoint without a valid target."""
    orientation_error_deg: np.ndarray
    """(5,) degrees; NaN for a keypoint without a valid target."""
    min_collision_distance: float
    closest_pair: tuple[str, str]
    joints_at_limit: np.ndarray
    """(29,) bool."""
    unreachable_keypoints: np.ndarray
    """(5,) bool."""

    @property
    def unreachable(self) -> bool:
        return bool(np.any(self.unreachable_keypoints))


def expand_geom_pairs(
    model: mujoco.MjModel, pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]
) -> list[tuple[int, int]]:
    """Geom-id pairs of every geom in each first group against each in the second."""
    out: list[tuple[int, int]] = []
    for group_a, group_b in pairs:
        for a in group_a:
            for b in group_b:
                ids = (model.geom(a).id, model.geom(b).id)
                if ids[0] != ids[1] and ids not in out and ids[::-1] not in out:
                    out.append(ids)
    return out


class FeasibilityMonitor:
    """Evaluates :class:`FrameFeasibility` from a posed ``MjData``."""

    def __init__(
        self,
        robot: G1Robot,
        collision: CollisionConfig,
        config: FeasibilityConfig,
    ) -> None:
        self.robot = robot
        self.config = config
        m = robot.model
        self._frames = [
            (
                mujoco.mjtObj.mjOBJ_BODY if k.frame_type == "body" else mujoco.mjtObj.mjOBJ_SITE,
                mujoco.mj_name2id(
                    m,
                    mujoco.mjtObj.mjOBJ_BODY
                    if k.frame_type == "body"
                    else mujoco.mjtObj.mjOBJ_SITE,
                    k.frame_name,
                ),
            )
            for k in robot.keypoints
        ]
        self.geom_pairs = expand_geom_pairs(m, collision.pairs)
        self._geom_names = [m.geom(i).name for i in range(m.ngeom)]
        self._fromto = np.zeros(6)
        self._limits = robot.joint_limits
        self._quat = np.zeros(4)

    def keypoint_poses(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(5, 3) positions and (5, 4) wxyz orientations of the keypoint frames."""
        pos = np.empty((len(self._frames), 3))
        quat = np.empty((len(self._frames), 4))
        for i, (obj, idx) in enumerate(self._frames):
            if obj == mujoco.mjtObj.mjOBJ_BODY:
                pos[i] = data.xpos[idx]
                quat[i] = data.xquat[idx]
            else:
                pos[i] = data.site_xpos[idx]
                mujoco.mju_mat2Quat(self._quat, data.site_xmat[idx])
                quat[i] = self._quat
        return pos, quat

    def min_collision_distance(self, data: mujoco.MjData) -> tuple[float, tuple[str, str]]:
        """Smallest signed distance over the collision pairs (capped at the report bound)."""
        bound = self.config.collision_report_distance
        best, best_pair = bound, ("", "")
        for g1, g2 in self.geom_pairs:
            d = mujoco.mj_geomDistance(self.robot.model, data, g1, g2, bound, self._fromto)
            if d < best:
                best, best_pair = d, (self._geom_names[g1], self._geom_names[g2])
        return float(best), best_pair

    def evaluate(
        self,
        data: mujoco.MjData,
        target_pos: np.ndarray,
        target_quat: np.ndarray,
        valid: np.ndarray,
    ) -> FrameFeasibility:
        """Feasibility of the configuration in ``data`` (kinematics already computed)."""
        pos, quat = self.keypoint_poses(data)
        pos_err = np.linalg.norm(pos - target_pos, axis=-1)
        ori_err = np.degrees(quat_distance(quat, target_quat))
        pos_err = np.where(valid, pos_err, np.nan)
        ori_err = np.where(valid, ori_err, np.nan)
        c = self.config
        with np.errstate(invalid="ignore"):
            unreachable = valid & (
                (pos_err > c.max_position_error) | (ori_err > c.max_orientation_error_deg)
            )
        joint_pos = data.qpos[self.robot.joint_qpos_adr]
        at_limit = (joint_pos <= self._limits[:, 0] + c.joint_limit_tolerance) | (
            joint_pos >= self._limits[:, 1] - c.joint_limit_tolerance
        )
        dist, pair = self.min_collision_distance(data)
        return FrameFeasibility(pos_err, ori_err, dist, pair, at_limit, unreachable)


@dataclass
class FeasibilityReport:
    """Per-frame feasibility of a clip and its summary."""

    time: np.ndarray
    position_error: np.ndarray  # (T, 5) m
    orientation_error_deg: np.ndarray  # (T, 5)
    min_collision_distance: np.ndarray  # (T,)
    joints_at_limit: np.ndarray  # (T, 29) bool
    joint_limit_violations: int
    unreachable_keypoints: np.ndarray  # (T, 5) bool
    joint_names: tuple[str, ...]

    @classmethod
    def from_frames(
        cls,
        time: np.ndarray,
        frames: list[FrameFeasibility],
        joint_limit_violations: int,
        joint_names: tuple[str, ...],
    ) -> FeasibilityReport:
        return cls(
            time=np.asarray(time),
            position_error=np.array([f.position_error for f in frames]),
            orientation_error_deg=np.array([f.orientation_error_deg for f in frames]),
            min_collision_distance=np.array([f.min_collision_distance for f in frames]),
            joints_at_limit=np.array([f.joints_at_limit for f in frames]),
            joint_limit_violations=joint_limit_violations,
            unreachable_keypoints=np.array([f.unreachable_keypoints for f in frames]),
            joint_names=joint_names,
        )

    @property
    def unreachable(self) -> np.ndarray:
        return np.any(self.unreachable_keypoints, axis=1)

    @property
    def feasible_fraction(self) -> float:
        return float(1.0 - np.mean(self.unreachable)) if len(self.time) else 0.0

    def worst_frames(self, count: int = 5) -> list[dict]:
        """The frames with the largest position residual, with what went wrong there."""
        score = np.nan_to_num(np.nanmax(self.position_error, axis=1), nan=0.0)
        order = np.argsort(-score, kind="stable")[:count]
        return [
            {
                "frame": int(i),
                "time": float(self.time[i]),
                "keypoint": KEYPOINT_NAMES[int(np.nanargmax(self.position_error[i]))],
                "position_error_m": float(score[i]),
                "orientation_error_deg": float(np.nanmax(self.orientation_error_deg[i])),
                "min_collision_distance_m": float(self.min_collision_distance[i]),
                "unreachable": bool(self.unreachable[i]),
            }
            for i in order
        ]

    def summary(self) -> dict:
        """Per-clip figures (JSON-ready): the feasibility summary of ``humi retarget``."""
        per_kp = {}
        for k, name in enumerate(KEYPOINT_NAMES):
            pe = self.position_error[:, k]
            oe = self.orientation_error_deg[:, k]
            has = np.isfinite(pe)
            per_kp[name] = {
                "position_mean_m": float(np.mean(pe[has])) if has.any() else None,
                "position_max_m": float(np.max(pe[has])) if has.any() else None,
                "orientation_mean_deg": float(np.mean(oe[has])) if has.any() else None,
                "orientation_max_deg": float(np.max(oe[has])) if has.any() else None,
                "unreachable_fraction": float(np.mean(self.unreachable_keypoints[:, k])),
            }
        at_limit_counts = self.joints_at_limit.sum(axis=0)
        return {
            "frames": len(self.time),
            "feasible_fraction": self.feasible_fraction,
            "unreachable_frames": int(np.sum(self.unreachable)),
            "residuals": per_kp,
            "min_collision_distance": float(np.min(self.min_collision_distance))
            if len(self.time)
            else None,
            "joint_limit_violations": int(self.joint_limit_violations),
            "frames_at_joint_limits": {
                self.joint_names[j]: int(at_limit_counts[j])
                for j in np.flatnonzero(at_limit_counts)
            },
            "worst_frames": self.worst_frames(),
        }
