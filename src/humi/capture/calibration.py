r"""A session's calibration: what turns raw tracker poses into the five keypoint frames.

Each role's keypoint frame is its tracker's pose composed with a constant offset,
:math:`T_k = T_\mathrm{tracker} \, T_\mathrm{offset}`, then shifted so the floor is z = 0.
The standing pelvis height above that floor gives the robot's keypoint convention its scale
(:func:`humi.keypoints.pelvis_height_scale`).

The :class:`~humi.capture.session.Session` owns it: read and checked once when the session
opens (:attr:`Session.calibration <humi.capture.session.Session.calibration>`), written
through :meth:`Calibration.to_dict` by every producer (``humi calibrate``, the preview's
Calibrate control, ``humi import humi-recordings``, ``humi make-sample``). In
``session.json`` it is the ``calibration`` object:

=======================  ========================================================
key                      meaning
=======================  ========================================================
schema                   ``humi.calibration/1`` (absent in sessions written before it:
                         read as version 1)
offsets                  per role, ``[[x, y, z], [w, x, y, z]]``: the keypoint frame
                         in the tracker frame
floor_height             the floor on the tracker's z axis, metres
standing_pelvis_height   the demonstrator's, above the floor, metres
pelvis_height_scale      robot over demonstrator standing pelvis height
standing_window          ``[start, end]`` of the standing pose, tracker clock (Unix s)
=======================  ========================================================

How it is measured from a standing pose is :mod:`humi.capture.calibrate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from humi.errors import InputError
from humi.geometry import pose_compose
from humi.keypoints import pelvis_height_scale
from humi.robot import KEYPOINT_NAMES
from humi.schema import check_schema

SCHEMA = "humi.calibration/1"

Offset = tuple[tuple[float, float, float], tuple[float, float, float, float]]


@dataclass(frozen=True)
class Calibration:
    """Tracker-to-keypoint offsets, the floor and the standing pelvis height of a session."""

    offsets: dict[str, Offset]
    """Per role: (position, wxyz) of the keypoint frame in the tracker frame."""
    floor_height: float
    """The floor on the tracker clock's z axis, metres."""
    standing_pelvis_height: float
    """The demonstrator's standing pelvis height above the floor, metres."""
    pelvis_height_scale: float
    """Robot over demonstrator standing pelvis height: the robot's keypoint convention."""
    standing_window: tuple[float, float]
    """Start and end of the standing pose, on the tracker clock (Unix seconds)."""

    @classmethod
    def measured(cls, offsets: dict, floor_height: float, standing_pelvis_height: float,
                 standing_window: tuple[float, float],
                 robot_standing_pelvis_height: float | None = None) -> Calibration:
        """A calibration whose scale is the robot's (the G1 model's by default) over the
        measured standing pelvis height."""
        scale = pelvis_height_scale(standing_pelvis_height, robot_standing_pelvis_height)
        return cls.from_dict({"offsets": {r: [list(p), list(q)] for r, (p, q) in offsets.items()},
                              "floor_height": floor_height,
                              "standing_pelvis_height": standing_pelvis_height,
                              "pelvis_height_scale": scale,
                              "standing_window": list(standing_window)})

    def to_dict(self) -> dict:
        """The ``session.json`` object (the module docstring)."""
        return {"schema": SCHEMA,
                "offsets": {r: [list(p), list(q)] for r, (p, q) in self.offsets.items()},
                "floor_height": self.floor_height,
                "standing_pelvis_height": self.standing_pelvis_height,
                "pelvis_height_scale": self.pelvis_height_scale,
                "standing_window": list(self.standing_window)}

    @classmethod
    def from_dict(cls, data: object, where: str = "calibration") -> Calibration:
        """Read and check a stored calibration; any defect is an :class:`InputError` that
        names ``where`` and the field."""
        if not isinstance(data, dict):
            raise InputError(f"{where}: not a calibration (a JSON object), got {data!r}")
        check_schema(data.get("schema", SCHEMA), SCHEMA, where, "a calibration",
                     "run `humi calibrate` again")
        missing = [k for k in ("offsets", "floor_height", "standing_pelvis_height",
                               "pelvis_height_scale", "standing_window") if k not in data]
        if missing:
            raise InputError(f"{where}: incomplete, no {missing}; run `humi calibrate` again")
        return cls(_offsets(data["offsets"], where),
                   _number(data, "floor_height", where, -10.0, 10.0),
                   _number(data, "standing_pelvis_height", where, 0.2, 2.5),
                   _number(data, "pelvis_height_scale", where, 0.1, 10.0),
                   _window(data["standing_window"], where))

    def apply(self, role: str, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray,
                                                                            np.ndarray]:
        """Keypoint-frame poses (floor at z = 0) from raw tracker poses of ``role``."""
        offset_pos, offset_quat = self.offsets[role]
        p, q = pose_compose(pos, quat, np.asarray(offset_pos), np.asarray(offset_quat))
        p = np.array(p, dtype=float)
        p[..., 2] -= self.floor_height
        return p, q

    def apply_frame(self, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`apply` to a whole frame: ``(5, 3)`` and ``(5, 4)`` raw poses in
        ``KEYPOINT_NAMES`` order (new arrays; the inputs are left as they are)."""
        pos, quat = np.array(pos, float), np.array(quat, float)
        for k, role in enumerate(KEYPOINT_NAMES):
            pos[k], quat[k] = self.apply(role, pos[k], quat[k])
        return pos, quat


def _number(data: dict, key: str, where: str, lo: float, hi: float) -> float:
    try:  # a JSON true is no number (float(True) would read it as 1.0)
        value = float("nan") if isinstance(data[key], bool) else float(data[key])
    except (TypeError, ValueError):
        value = float("nan")
    if not lo <= value <= hi:
        raise InputError(f"{where}: {key} must be a number from {lo} to {hi}, got "
                         f"{data[key]!r}")
    return value


def _offsets(raw: object, where: str) -> dict[str, Offset]:
    if not isinstance(raw, dict) or sorted(raw) != sorted(KEYPOINT_NAMES):
        raise InputError(f"{where}: offsets must give each of {list(KEYPOINT_NAMES)}, got "
                         f"{sorted(raw) if isinstance(raw, dict) else raw!r}")
    out: dict[str, Offset] = {}
    for role in KEYPOINT_NAMES:
        try:
            p, q = (np.asarray(v, dtype=float) for v in raw[role])
        except (TypeError, ValueError):
            p = q = np.zeros(0)
        if p.shape != (3,) or q.shape != (4,) or not (np.isfinite(p).all() and np.isfinite(q)
                                                       .all()) or abs(np.linalg.norm(q) - 1) > 1e-3:
            raise InputError(f"{where}: offsets[{role!r}] must be [[x, y, z], [w, x, y, z]] "
                             f"with a unit quaternion, got {raw[role]!r}")
        out[role] = (tuple(float(x) for x in p), tuple(float(x) for x in q))  # type: ignore[misc]
    return out


def _window(raw: object, where: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in raw)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        lo = hi = float("nan")
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise InputError(f"{where}: standing_window must be [start, end] with start < end, "
                         f"got {raw!r}")
    return lo, hi
