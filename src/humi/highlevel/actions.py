r"""The high-level action representation: keypoint chunks relative to a reference pose.

A chunk holds ``H`` (48) future steps at 20 Hz. Per keypoint ``k`` and step ``h`` the action is
the pose relative to the chunk's **reference** :math:`T^{ref}_k`,

.. math:: T^{rel}_{k,h} = (T^{ref}_k)^{-1}\, T_{k,h},

stored as the position :math:`p^{rel}` (3) and the 6-D rotation (6), UMI's parameterisation:
the first two **rows** of the rotation matrix, mapped back by Gram-Schmidt
(:func:`rot6d_to_matrix`); then the two gripper widths, absolute (metres). So a step has
``9 K + 2`` numbers.

**The reference.** During training it is the demonstration pose at the chunk's start (the
demonstration tracks itself perfectly). At inference it is the **previous chunk's scheduled
target** at the current time, not the executed pose: with a lagging tracker the executed pose
sits behind the target, and anchoring the next chunk there makes the trajectory jump back (the
paper's tossing failure; :class:`ChunkReference` does the bookkeeping, the test
``test_chunks_referenced_to_the_target_join_smoothly`` shows both).

**Blind keypoints** (pelvis, feet: no camera sees them) use the same relative transform, but
what the low level tracks for them is that displacement within the chunk (from their pose at
the chunk start), never the absolute pose, which drifts open loop
(:attr:`Chunk.blind`). Sighted keypoints (grippers) are absolute targets in the world.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from humi.errors import ConfigError, InputError
from humi.geometry import matrix_to_quat, quat_to_matrix
from humi.robot import BLIND_KEYPOINTS as BLIND
from humi.robot import DEFAULT_INTERFACE, INTERFACES, KEYPOINT_NAMES
from humi.robot import SIGHTED_KEYPOINTS as GRIPPERS

__all__ = ["INTERFACES", "ActionConfig", "Chunk", "ChunkReference"]


@dataclass(frozen=True)
class ActionConfig:
    keypoints: tuple[str, ...] = INTERFACES[DEFAULT_INTERFACE]
    horizon: int = 48
    fps: float = 20.0

    def __post_init__(self) -> None:
        unknown = [k for k in self.keypoints if k not in KEYPOINT_NAMES]
        if unknown:
            raise InputError(f"unknown keypoints {unknown}; use some of {list(KEYPOINT_NAMES)}")
        if self.horizon < 1:
            raise ConfigError("the action horizon must be at least 1")

    @property
    def dim(self) -> int:
        """Numbers per step: 9 per keypoint (position, 6-D rotation) and two widths."""
        return 9 * len(self.keypoints) + len(GRIPPERS)

    @property
    def blind(self) -> np.ndarray:
        return np.array([k in BLIND for k in self.keypoints])


def matrix_to_rot6d(matrix: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices to ``(..., 6)``: the first two rows."""
    m = np.asarray(matrix, dtype=float)
    return m[..., :2, :].reshape(*m.shape[:-2], 6)


def rot6d_to_matrix(rot6d: np.ndarray) -> np.ndarray:
    r"""``(..., 6)`` to rotation matrices by Gram-Schmidt: :math:`b_1 = a_1/|a_1|`,
    :math:`b_2 \propto a_2 - (b_1\cdot a_2) b_1`, :math:`b_3 = b_1 \times b_2` (rows)."""
    d = np.asarray(rot6d, dtype=float)
    a1, a2 = d[..., :3], d[..., 3:]
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True)
    b2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = b2 / np.linalg.norm(b2, axis=-1, keepdims=True)
    return np.stack([b1, b2, np.cross(b1, b2)], axis=-2)


def relative_poses(pos: np.ndarray, quat: np.ndarray, ref_pos: np.ndarray, ref_quat: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``(H, K, 3)`` positions and ``(H, K, 3, 3)`` rotations of ``(H, K)`` poses in the frames
    of the ``(K,)`` reference poses."""
    r_ref = quat_to_matrix(ref_quat)  # (K, 3, 3)
    rot = quat_to_matrix(quat)  # (H, K, 3, 3)
    rel_rot = np.einsum("kji,hkjl->hkil", r_ref, rot)
    rel_pos = np.einsum("kji,hkj->hki", r_ref, np.asarray(pos) - np.asarray(ref_pos)[None])
    return rel_pos, rel_rot


def encode_chunk(pos: np.ndarray, quat: np.ndarray, widths: np.ndarray, ref_pos: np.ndarray,
                 ref_quat: np.ndarray) -> np.ndarray:
    """Absolute ``(H, K, 3)``/``(H, K, 4)`` keypoint targets and ``(H, 2)`` widths to the
    ``(H, 9K + 2)`` action array relative to the ``(K, 3)``/``(K, 4)`` reference."""
    rel_pos, rel_rot = relative_poses(pos, quat, ref_pos, ref_quat)
    h, k = rel_pos.shape[:2]
    per_kp = np.concatenate([rel_pos, matrix_to_rot6d(rel_rot)], axis=-1).reshape(h, 9 * k)
    return np.concatenate([per_kp, np.asarray(widths, dtype=float)], axis=-1)


def decode_chunk(actions: np.ndarray, ref_pos: np.ndarray, ref_quat: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of :func:`encode_chunk`: absolute positions, wxyz quaternions, widths."""
    a = np.asarray(actions, dtype=float)
    k = len(ref_pos)
    per_kp = a[:, : 9 * k].reshape(len(a), k, 9)
    r_ref = quat_to_matrix(ref_quat)
    rot = np.einsum("kij,hkjl->hkil", r_ref, rot6d_to_matrix(per_kp[..., 3:]))
    pos = np.asarray(ref_pos)[None] + np.einsum("kij,hkj->hki", r_ref, per_kp[..., :3])
    return pos, matrix_to_quat(rot), a[:, 9 * k:]


@dataclass
class Chunk:
    """One decoded action chunk: targets on the shared clock."""

    time: np.ndarray
    """(H,) seconds: when each step is due."""
    keypoints: tuple[str, ...]
    pos: np.ndarray
    """(H, K, 3) absolute targets (for blind keypoints: the reference composed with the
    relative displacement; the low level should track only the displacement)."""
    quat: np.ndarray
    """(H, K, 4) wxyz."""
    widths: np.ndarray
    """(H, 2) left and right gripper widths, m."""
    reference_pos: np.ndarray
    """(K, 3) the pose the chunk is relative to."""
    reference_quat: np.ndarray
    blind: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """(K,) True for keypoints tracked relative to the chunk start."""
    start: float | None = None
    """When the chunk was made (its reference's time); default one step before the first."""

    def at(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Targets at time(s) ``t``: from the reference at :attr:`start` through every step
        (linear positions, slerp rotations), held after the last step."""
        from humi.geometry import quat_slerp

        start = self.start if self.start is not None else (
            self.time[0] - (self.time[1] - self.time[0] if len(self.time) > 1 else 0.0))
        times = np.concatenate([[start], self.time])
        pos = np.concatenate([self.reference_pos[None], self.pos])
        quat = np.concatenate([self.reference_quat[None], self.quat])
        t = np.atleast_1d(np.asarray(t, dtype=float))
        hi = np.clip(np.searchsorted(times, t), 1, len(times) - 1)
        lo = hi - 1
        span = np.where(times[hi] > times[lo], times[hi] - times[lo], 1.0)
        frac = np.clip((t - times[lo]) / span, 0.0, 1.0)
        p = (1 - frac)[:, None, None] * pos[lo] + frac[:, None, None] * pos[hi]
        q = quat_slerp(quat[lo], quat[hi], np.repeat(frac[:, None], len(self.keypoints), 1))
        return p, q


    def widths_at(self, t: float | np.ndarray) -> np.ndarray:
        """Gripper widths ``(n, 2)`` at time(s) ``t``, linear between steps, held outside."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([np.interp(t, self.time, self.widths[:, i])
                         for i in range(self.widths.shape[1])], axis=-1)

    def select(self, keypoints: tuple[str, ...]) -> Chunk:
        """The same chunk restricted to (and ordered as) ``keypoints``."""
        missing = [k for k in keypoints if k not in self.keypoints]
        if missing:
            raise InputError(f"the chunk has no {missing} (it carries {list(self.keypoints)})")
        idx = [self.keypoints.index(k) for k in keypoints]
        blind = self.blind[idx] if len(self.blind) else self.blind
        return Chunk(self.time, tuple(keypoints), self.pos[:, idx], self.quat[:, idx],
                     self.widths, self.reference_pos[idx], self.reference_quat[idx], blind,
                     self.start)


class ChunkReference:
    """Which pose the next chunk is relative to: the previous chunk's scheduled target at the
    current time (``mode="target"``, the paper's choice) or the executed pose
    (``mode="executed"``, the ablation). Before any chunk, and past the end of the last one,
    the executed pose is all there is."""

    def __init__(self, mode: str = "target") -> None:
        if mode not in ("target", "executed"):
            raise InputError(f"reference mode must be 'target' or 'executed', not {mode!r}")
        self.mode = mode
        self.previous: Chunk | None = None

    def reference(self, t: float, executed_pos: np.ndarray, executed_quat: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        prev = self.previous
        if self.mode == "executed" or prev is None or t > prev.time[-1]:
            return np.asarray(executed_pos, float), np.asarray(executed_quat, float)
        pos, quat = prev.at(t)
        return pos[0], quat[0]

    def update(self, chunk: Chunk) -> None:
        self.previous = chunk


def chunk_times(t_now: float, config: ActionConfig) -> np.ndarray:
    """Due times of a chunk that starts now: one step after another at ``fps``."""
    return t_now + np.arange(1, config.horizon + 1) / config.fps
