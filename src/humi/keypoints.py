"""Keypoint targets: timestamped world poses of the five robot frames.

This is what every source (trackers, BVH mocap, a recorded session) hands to the IK, and
the ``.npz`` keypoint-target file that ``humi retarget`` accepts:

=========  ==========  ==================================================
key        shape       meaning
=========  ==========  ==================================================
time       (T,)        seconds, strictly increasing
keypoints  (5,)        names, in :data:`humi.robot.KEYPOINT_NAMES` order
pos        (T, 5, 3)   frame positions in the z-up world, metres
quat       (T, 5, 4)   frame orientations, wxyz
valid      (T, 5)      optional; False where a tracker had no pose
=========  ==========  ==================================================

**The robot's keypoint convention** (what the high level learns, the motion files hold and
the low-level student consumes): every keypoint pose as the trackers put it, unscaled (the
robot must reach the real objects), except the pelvis height above the floor (z = 0 after
``humi calibrate``), scaled by the robot's over the demonstrator's standing pelvis height
(:meth:`KeypointTargets.in_robot_convention`). ``humi process`` converts once, before the IK
and the high-level dataset, so both hold the same poses; nothing downstream scales again.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from humi.errors import HumiError
from humi.geometry import quat_make_continuous, quat_slerp
from humi.io import load_npz
from humi.robot import KEYPOINT_NAMES

SCHEMA = "humi.keypoint_targets/1"


def scale_pelvis_height(pos: np.ndarray, scale: float, floor_height: float = 0.0) -> np.ndarray:
    r"""``(..., 5, 3)`` keypoint positions with the pelvis height above the floor scaled,
    :math:`z' = z_f + s\,(z - z_f)` (a copy; the other keypoints untouched)."""
    if not np.isfinite(scale) or scale <= 0:
        raise HumiError(f"pelvis height scale must be positive, got {scale}")
    out = np.array(pos, dtype=float)
    pelvis = KEYPOINT_NAMES.index("pelvis")
    out[..., pelvis, 2] = floor_height + scale * (out[..., pelvis, 2] - floor_height)
    return out


@dataclass(frozen=True)
class KeypointTargets:
    """World poses of the five keypoint frames over time (already offset to robot frames)."""

    time: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    valid: np.ndarray
    keypoints: tuple[str, ...] = KEYPOINT_NAMES

    def __post_init__(self) -> None:
        self.check()

    @classmethod
    def create(
        cls,
        time: np.ndarray,
        pos: np.ndarray,
        quat: np.ndarray,
        valid: np.ndarray | None = None,
        keypoints: tuple[str, ...] = KEYPOINT_NAMES,
    ) -> KeypointTargets:
        """Targets with quaternions normalised and made sign-continuous in time."""
        pos = np.asarray(pos, dtype=float)
        quat = np.asarray(quat, dtype=float)
        if valid is None:
            valid = np.ones(pos.shape[:2], dtype=bool)
        if quat.ndim == 3 and quat.shape[-1] == 4:
            norm = np.linalg.norm(quat, axis=-1, keepdims=True)
            with np.errstate(invalid="ignore", divide="ignore"):
                quat = quat_make_continuous(quat / norm)
        return cls(
            np.asarray(time, dtype=float),
            pos,
            quat,
            np.asarray(valid, dtype=bool),
            tuple(keypoints),
        )

    @property
    def num_frames(self) -> int:
        return int(self.time.shape[0])

    def check(self) -> None:
        """Raise :class:`HumiError` naming the first problem found."""
        if tuple(self.keypoints) != KEYPOINT_NAMES:
            raise HumiError(
                f"keypoints must be {list(KEYPOINT_NAMES)} in that order, "
                f"got {list(self.keypoints)}"
            )
        t = self.time
        if t.ndim != 1 or t.shape[0] < 1:
            raise HumiError(f"time must have shape (T,) with T >= 1, got {t.shape}")
        n, k = t.shape[0], len(KEYPOINT_NAMES)
        for name, arr, shape in (
            ("pos", self.pos, (n, k, 3)),
            ("quat", self.quat, (n, k, 4)),
            ("valid", self.valid, (n, k)),
        ):
            if arr.shape != shape:
                raise HumiError(f"{name} must have shape {shape} (T={n}), got {arr.shape}")
        if not np.all(np.isfinite(t)):
            raise HumiError("time contains NaN or infinite values")
        if n > 1 and np.any(np.diff(t) <= 0):
            raise HumiError("time must be strictly increasing")
        v = self.valid
        bad = ~np.isfinite(self.pos).all(-1) | ~np.isfinite(self.quat).all(-1)
        if np.any(bad & v):
            f, kp = np.argwhere(bad & v)[0]
            raise HumiError(
                f"NaN or infinite target at frame {f} for {KEYPOINT_NAMES[kp]} "
                f"(mark it invalid instead)"
            )
        norms = np.linalg.norm(self.quat, axis=-1)
        if np.any(v & (np.abs(norms - 1.0) > 1e-3)):
            f, kp = np.argwhere(v & (np.abs(norms - 1.0) > 1e-3))[0]
            raise HumiError(f"quaternion at frame {f} for {KEYPOINT_NAMES[kp]} is not unit-norm")
        if not np.any(v):
            raise HumiError("no valid target in any frame")

    def in_robot_convention(self, pelvis_height_scale: float) -> KeypointTargets:
        """Demonstrator keypoints (calibrated, floor at z = 0) in the robot's convention
        (the module docstring): only the pelvis height scaled."""
        return self.with_pelvis_height_scaled(pelvis_height_scale, 0.0)

    def with_pelvis_height_scaled(self, scale: float, floor_height: float = 0.0) -> KeypointTargets:
        r"""Scale only the pelvis height above the floor: :math:`z' = z_f + s\,(z - z_f)`.

        HuMI keeps every tracker pose unscaled (the robot must reach the real objects);
        the pelvis height alone is scaled by robot over demonstrator standing height.
        """
        return replace(self, pos=scale_pelvis_height(self.pos, scale, floor_height))

    def resampled(self, fps: float) -> KeypointTargets:
        """Targets at a uniform rate over the same span (linear positions, slerp rotations).

        A keypoint is valid at a new sample only where the samples it is interpolated from
        were (both neighbours, or the one it coincides with).
        """
        if fps <= 0:
            raise HumiError(f"fps must be positive, got {fps}")
        t0, t1 = self.time[0], self.time[-1]
        n = int(np.floor((t1 - t0) * fps + 1e-9)) + 1
        new_t = t0 + np.arange(n) / fps
        if self.num_frames == 1:
            return replace(self, time=new_t[:1])
        hi = np.clip(np.searchsorted(self.time, new_t, side="right"), 1, self.num_frames - 1)
        lo = hi - 1
        frac = np.clip((new_t - self.time[lo]) / (self.time[hi] - self.time[lo]), 0.0, 1.0)
        f = frac[:, None, None]
        finite_pos = np.nan_to_num(self.pos)  # invalid samples carry NaN; weight 0 is not enough
        pos = (1.0 - f) * finite_pos[lo] + f * finite_pos[hi]
        quat = quat_slerp(
            np.nan_to_num(self.quat[lo], nan=0.5),
            np.nan_to_num(self.quat[hi], nan=0.5),
            np.broadcast_to(frac[:, None], (n, len(KEYPOINT_NAMES))),
        )
        # A sample that falls on an original one needs only that one to be valid.
        on_hi = (frac > 1.0 - 1e-9)[:, None]
        on_lo = (frac < 1e-9)[:, None]
        valid = (self.valid[lo] | on_hi) & (self.valid[hi] | on_lo)
        pos[~valid] = np.nan
        quat[~valid] = np.nan
        return KeypointTargets(new_t, pos, quat, valid, self.keypoints)

    def save(self, path: str | Path) -> None:
        """Write the keypoint-target ``.npz`` described in the module docstring."""
        np.savez(
            path,
            schema=SCHEMA,
            time=self.time,
            keypoints=np.array(self.keypoints),
            pos=self.pos,
            quat=self.quat,
            valid=self.valid,
        )

    @classmethod
    def load(cls, path: str | Path) -> KeypointTargets:
        """Read a keypoint-target ``.npz``; any defect is a :class:`HumiError`."""
        arrays = load_npz(path, ("time", "keypoints", "pos", "quat"), "keypoint-target file")
        names = tuple(str(n) for n in np.atleast_1d(arrays["keypoints"]))
        try:
            return cls.create(
                arrays["time"], arrays["pos"], arrays["quat"], arrays.get("valid"), names
            )
        except HumiError as exc:
            raise HumiError(f"{path}: {exc}") from None
