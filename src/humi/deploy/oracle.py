"""The oracle high level: a recorded demonstration's keypoints replayed as action chunks.

A perfect high-level policy would output, at each 5 Hz tick, the demonstration's next
``H`` keypoint poses *relative to the chunk's reference* (that is what it is trained on:
:func:`humi.highlevel.actions.encode_chunk` against the demonstration pose at the chunk
start). :class:`OracleChunker` produces exactly that and decodes it against the deployment
reference (:class:`humi.highlevel.actions.ChunkReference`: the previous chunk's scheduled
target, or the executed pose for the ablation), so the whole hierarchy runs, and its
reference bookkeeping is exercised, without a trained vision policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from humi.datasets import Motion
from humi.errors import InputError
from humi.geometry import interpolate_poses, quat_multiply, quat_rotate
from humi.highlevel.actions import (
    ActionConfig,
    Chunk,
    ChunkReference,
    chunk_times,
    decode_chunk,
    encode_chunk,
)
from humi.robot import BLIND_KEYPOINTS, default_robot


@dataclass
class Demonstration:
    """Keypoint poses and gripper widths of a demonstration on its own clock (0 at start)."""

    time: np.ndarray
    keypoints: tuple[str, ...]
    pos: np.ndarray
    """(T, K, 3)"""
    quat: np.ndarray
    """(T, K, 4) wxyz"""
    widths: np.ndarray
    """(T, 2) m"""

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    @classmethod
    def from_motion(cls, motion: Motion, keypoints: tuple[str, ...],
                    source: str = "reference") -> Demonstration:
        """A motion's keypoints: with ``source="reference"`` the keypoint frames of its
        reference robot (links with the keypoint offsets, as training's command sees them);
        with ``"targets"`` the demonstrator's calibrated keypoints the IK was given (what a
        high-level policy learns to predict), the reference where a target is invalid."""
        if source not in ("reference", "targets"):
            raise InputError(f"keypoint source {source!r}: use 'reference' or 'targets'")
        links = default_robot().keypoint_links
        pos, quat = [], []
        for k in keypoints:
            link = links[k]
            b = motion.body_names.index(link.link)
            p, q = motion.body_pos_w[:, b], motion.body_quat_w[:, b]
            p, q = p + quat_rotate(q, np.asarray(link.pos)), quat_multiply(q, np.asarray(
                link.quat))
            if source == "targets" and motion.keypoint_pos_w is not None and \
                    k in motion.keypoint_names:
                i = motion.keypoint_names.index(k)
                ok = (np.ones(motion.num_frames, bool) if motion.keypoint_valid is None
                      else np.asarray(motion.keypoint_valid[:, i], bool))
                p, q = p.copy(), q.copy()
                p[ok], q[ok] = motion.keypoint_pos_w[ok, i], motion.keypoint_quat_w[ok, i]
            pos.append(p)
            quat.append(q)
        widths = (motion.gripper_width if motion.gripper_width is not None
                  else np.zeros((motion.num_frames, 2)))
        return cls(motion.time, tuple(keypoints), np.stack(pos, 1), np.stack(quat, 1),
                   np.asarray(widths, float))

    def anchored(self, pelvis_pos: np.ndarray, pelvis_quat: np.ndarray) -> Demonstration:
        r"""The demonstration moved on the floor so that it starts where a robot stands: a
        turn about the vertical and a horizontal shift,

        .. math:: p' = R_z(\psi_r - \psi_0)\,(p - c_0) + c_r,\qquad q' = R_z(\psi_r -
                  \psi_0)\,q,

        with :math:`c_0, \psi_0` the first pelvis pose's floor position and heading and
        :math:`c_r, \psi_r` the robot's (heights kept: the floor is the floor)."""
        from humi.geometry import heading, quat_from_euler

        if "pelvis" not in self.keypoints:
            raise InputError("anchoring a demonstration needs its pelvis keypoint")
        k = self.keypoints.index("pelvis")
        turn = quat_from_euler([0.0, 0.0, heading(pelvis_quat) - heading(self.quat[0, k])],
                               "xyz")
        start = np.array([*self.pos[0, k, :2], 0.0])
        to = np.array([*np.asarray(pelvis_pos, float)[:2], 0.0])
        pos = quat_rotate(turn, (self.pos - start).reshape(-1, 3)).reshape(self.pos.shape) + to
        quat = quat_multiply(np.broadcast_to(turn, self.quat.shape), self.quat)
        return Demonstration(self.time, self.keypoints, pos, quat, self.widths)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses ``(n, K, 3|4)`` and widths ``(n, 2)`` at times ``t``, held at the ends."""
        t = np.clip(np.atleast_1d(np.asarray(t, float)), self.time[0], self.time[-1])
        valid = np.ones(len(self.time), bool)
        pos = np.empty((len(t), len(self.keypoints), 3))
        quat = np.empty((len(t), len(self.keypoints), 4))
        for k in range(len(self.keypoints)):
            pos[:, k], quat[:, k], ok = interpolate_poses(
                self.time, self.pos[:, k], self.quat[:, k], valid, t, max_gap=np.inf)
            if not ok.all():
                raise InputError("demonstration interpolation failed")
        widths = np.stack([np.interp(t, self.time, self.widths[:, i]) for i in range(2)], -1)
        return pos, quat, widths


class OracleChunker:
    """Chunks a perfect high-level policy would publish at time ``t`` (demonstration clock)."""

    def __init__(self, demo: Demonstration, config: ActionConfig | None = None,
                 reference: str = "target", blind_drift: tuple[float, float, float] = (0, 0, 0)
                 ) -> None:
        """``blind_drift`` (m/s) emulates a policy's open-loop drift on the blind keypoints:
        their predicted positions wander by ``blind_drift * t`` (the paper's pelvis-height
        drift); the sighted ones stay anchored, as cameras keep them."""
        self.config = config or ActionConfig(keypoints=demo.keypoints)
        missing = [k for k in self.config.keypoints if k not in demo.keypoints]
        if missing:
            raise InputError(f"the demonstration has no {missing}")
        self.index = [demo.keypoints.index(k) for k in self.config.keypoints]
        self.demo = demo
        self.reference = ChunkReference(reference)
        self.blind = np.array([kp in BLIND_KEYPOINTS for kp in self.config.keypoints])
        self.blind_drift = np.asarray(blind_drift, float)

    def chunk(self, t: float, executed_pos: np.ndarray, executed_quat: np.ndarray,
              clock_offset: float = 0.0) -> Chunk:
        """The chunk due at ``t``; ``executed_*`` ``(K, 3|4)`` the robot's keypoints now;
        ``clock_offset`` maps demonstration time to the shared clock."""
        times = chunk_times(t, self.config)
        now_pos, now_quat, _ = self.demo.sample([t])
        pos, quat, widths = self.demo.sample(times)
        k = self.index
        if np.any(self.blind_drift):
            pos, now_pos = pos.copy(), now_pos.copy()
            drifting = np.asarray(k)[self.blind]
            pos[:, drifting] += times[:, None, None] * self.blind_drift
            now_pos[:, drifting] += t * self.blind_drift
        actions = encode_chunk(pos[:, k], quat[:, k], widths, now_pos[0, k], now_quat[0, k])
        ref_pos, ref_quat = self.reference.reference(t + clock_offset, executed_pos,
                                                     executed_quat)
        abs_pos, abs_quat, abs_widths = decode_chunk(actions, ref_pos, ref_quat)
        chunk = Chunk(time=times + clock_offset, keypoints=self.config.keypoints, pos=abs_pos,
                      quat=abs_quat, widths=abs_widths, reference_pos=np.asarray(ref_pos),
                      reference_quat=np.asarray(ref_quat),
                      blind=self.blind,
                      start=t + clock_offset)
        self.reference.update(chunk)
        return chunk
