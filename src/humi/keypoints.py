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
convention ()          optional; the keypoint convention as JSON (below); absent: the
                       demonstrator's
=========  ==========  ==================================================

**The robot's keypoint convention** (what the high level learns, the motion files hold and
the low-level student consumes): every keypoint pose as the trackers put it, unscaled (the
robot must reach the real objects), except the pelvis height above the floor (z = 0 after
``humi calibrate``), scaled by the robot's over the demonstrator's standing pelvis height
(:meth:`KeypointTargets.in_robot_convention`). ``humi process`` converts once, before the IK
and the high-level dataset, so both hold the same poses; nothing downstream scales again.

The scale is computed in one function, :func:`pelvis_height_scale`, and applied in one,
:meth:`KeypointTargets.in_robot_convention`. Targets carry their convention
(:attr:`KeypointTargets.pelvis_height_scale`: None for the demonstrator's keypoints, the scale
once converted), so converting twice is a :class:`~humi.errors.ConventionError`, and the
formats store it as :meth:`KeypointTargets.convention` writes it: ``{"frame": "demonstrator"}``
or ``{"frame": "robot", "pelvis_height_scale": s}`` (a target file's ``convention`` entry, the
high-level dataset's ``keypoints_convention``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from humi.errors import ConfigError, ConventionError, HumiError, InputError
from humi.geometry import quat_make_continuous, quat_slerp
from humi.io import load_npz
from humi.robot import KEYPOINT_NAMES
from humi.schema import check_schema

SCHEMA = "humi.keypoint_targets/1"


def pelvis_height_scale(demonstrator_standing: float,
                        robot_standing: float | None = None) -> float:
    r"""The robot's keypoint convention's one number, :math:`s = h_\mathrm{robot} /
    h_\mathrm{demonstrator}`: standing pelvis heights above the floor, the robot's by default
    the G1 model's (:attr:`humi.robot.G1Robot.standing_pelvis_height`)."""
    if robot_standing is None:
        from humi.robot import default_robot

        robot_standing = default_robot().standing_pelvis_height
    for name, h in (("demonstrator", demonstrator_standing), ("robot", robot_standing)):
        if not (np.isfinite(h) and 0.2 < h < 2.5):
            raise InputError(f"the {name}'s standing pelvis height must be 0.2 to 2.5 m above "
                             f"the floor, got {h}")
    return float(robot_standing) / float(demonstrator_standing)


def convention_of(pelvis_height_scale: float | None) -> dict:
    """The stored form of a keypoint convention (the module docstring): the demonstrator's
    (None) or the robot's with its pelvis height scale."""
    if pelvis_height_scale is None:
        return {"frame": "demonstrator"}
    return {"frame": "robot", "pelvis_height_scale": float(pelvis_height_scale)}


def _check_scale(scale: float) -> float:
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"pelvis height scale must be positive, got {scale}")
    return float(scale)


@dataclass(frozen=True)
class KeypointTargets:
    """World poses of the five keypoint frames over time (already offset to robot frames)."""

    time: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    valid: np.ndarray
    keypoints: tuple[str, ...] = KEYPOINT_NAMES
    pelvis_height_scale: float | None = None
    """The convention: None for the demonstrator's keypoints (calibrated, floor at z = 0),
    the scale applied once they are in the robot's (:meth:`in_robot_convention`)."""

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
        pelvis_height_scale: float | None = None,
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
            pelvis_height_scale,
        )

    @property
    def num_frames(self) -> int:
        return int(self.time.shape[0])

    def check(self) -> None:
        """Raise :class:`HumiError` naming the first problem found."""
        if tuple(self.keypoints) != KEYPOINT_NAMES:
            raise InputError(
                f"keypoints must be {list(KEYPOINT_NAMES)} in that order, "
                f"got {list(self.keypoints)}"
            )
        t = self.time
        if t.ndim != 1 or t.shape[0] < 1:
            raise InputError(f"time must have shape (T,) with T >= 1, got {t.shape}")
        n, k = t.shape[0], len(KEYPOINT_NAMES)
        for name, arr, shape in (
            ("pos", self.pos, (n, k, 3)),
            ("quat", self.quat, (n, k, 4)),
            ("valid", self.valid, (n, k)),
        ):
            if arr.shape != shape:
                raise InputError(f"{name} must have shape {shape} (T={n}), got {arr.shape}")
        if not np.all(np.isfinite(t)):
            raise InputError("time contains NaN or infinite values")
        if n > 1 and np.any(np.diff(t) <= 0):
            raise InputError("time must be strictly increasing")
        v = self.valid
        bad = ~np.isfinite(self.pos).all(-1) | ~np.isfinite(self.quat).all(-1)
        if np.any(bad & v):
            f, kp = np.argwhere(bad & v)[0]
            raise InputError(
                f"NaN or infinite target at frame {f} for {KEYPOINT_NAMES[kp]} "
                f"(mark it invalid instead)"
            )
        norms = np.linalg.norm(self.quat, axis=-1)
        if np.any(v & (np.abs(norms - 1.0) > 1e-3)):
            f, kp = np.argwhere(v & (np.abs(norms - 1.0) > 1e-3))[0]
            raise InputError(f"quaternion at frame {f} for {KEYPOINT_NAMES[kp]} is not unit-norm")
        if not np.any(v):
            raise InputError("no valid target in any frame")

    def in_robot_convention(self, pelvis_height_scale: float) -> KeypointTargets:
        r"""The demonstrator's keypoints (calibrated, floor at z = 0) in the robot's convention:
        only the pelvis height scaled, :math:`z'_\mathrm{pelvis} = s\,z_\mathrm{pelvis}`.

        HuMI keeps every other pose unscaled (the robot must reach the real objects). Targets
        already in the robot's convention raise :class:`~humi.errors.ConventionError`: the
        pelvis would be scaled twice.
        """
        if self.pelvis_height_scale is not None:
            raise ConventionError(
                f"these keypoints are in the robot's convention already (pelvis height scaled "
                f"by {self.pelvis_height_scale:.4f}); scaling again would lower the pelvis twice")
        scale = _check_scale(pelvis_height_scale)
        pos = np.array(self.pos, dtype=float)
        pos[:, KEYPOINT_NAMES.index("pelvis"), 2] *= scale
        return replace(self, pos=pos, pelvis_height_scale=scale)

    def convention(self) -> dict:
        """The convention as the formats store it (the module docstring)."""
        return convention_of(self.pelvis_height_scale)

    @staticmethod
    def scale_of(convention: object, where: str = "keypoint convention") -> float | None:
        """:attr:`pelvis_height_scale` from a stored :meth:`convention`."""
        if isinstance(convention, dict) and convention.get("frame") == "demonstrator":
            return None
        if isinstance(convention, dict) and convention.get("frame") == "robot":
            try:
                return _check_scale(float(convention["pelvis_height_scale"]))
            except (KeyError, TypeError, ValueError, InputError):
                pass
        raise InputError(f"{where}: {convention!r} is not a keypoint convention "
                         '({"frame": "demonstrator"} or {"frame": "robot", '
                         '"pelvis_height_scale": s})')

    def resampled(self, fps: float) -> KeypointTargets:
        """Targets at a uniform rate over the same span (linear positions, slerp rotations).

        A keypoint is valid at a new sample only where the samples it is interpolated from
        were (both neighbours, or the one it coincides with).
        """
        if fps <= 0:
            raise ConfigError(f"fps must be positive, got {fps}")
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
        return replace(self, time=new_t, pos=pos, quat=quat, valid=valid)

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
            convention=json.dumps(self.convention()),
        )

    @classmethod
    def load(cls, path: str | Path) -> KeypointTargets:
        """Read a keypoint-target ``.npz``; any defect is a :class:`HumiError`."""
        arrays = load_npz(path, ("time", "keypoints", "pos", "quat"), "keypoint-target file")
        if "schema" in arrays:  # hand-made keypoint files may carry none
            check_schema(str(arrays["schema"]), SCHEMA, path, "a keypoint-target file",
                         "write it anew with humi.keypoints.KeypointTargets.save")
        names = tuple(str(n) for n in np.atleast_1d(arrays["keypoints"]))
        try:
            scale = None
            if "convention" in arrays:
                try:
                    stored = json.loads(str(arrays["convention"]))
                except ValueError:
                    stored = str(arrays["convention"])
                scale = cls.scale_of(stored, "its convention")
            return cls.create(
                arrays["time"], arrays["pos"], arrays["quat"], arrays.get("valid"), names, scale
            )
        except HumiError as exc:
            raise InputError(f"{path}: {exc}") from None
