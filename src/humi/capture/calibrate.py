r"""Calibrating a session: its :class:`~humi.capture.calibration.Calibration` from the
demonstrator's standing pose (``humi calibrate``, the preview's Calibrate control).

Each role's keypoint frame is its tracker's pose composed with a constant offset,
:math:`T_k = T_\mathrm{tracker} \, T_\mathrm{offset}`, then shifted so the floor is z = 0.

* **Floor**: both feet at rest, the foot trackers' mean height minus the tracker's height
  above the sole (``foot_tracker_height``), unless given.
* **Heading** of the standing demonstrator: the horizontal axis from the right foot tracker to
  the left one is the body's +y; +x (forward) = y × z.
* **Pelvis** (waist tracker): at the standing pose the pelvis frame is upright with that
  heading, at the waist tracker's position plus ``waist_to_pelvis`` (heading frame).
* **Soles** (foot trackers): upright with the heading, directly below the tracker on the floor
  (plus ``foot_to_sole`` in the heading frame).
* **Gripper TCPs**: from the mount geometry (``gripper_tcp_in_tracker``: position and wxyz
  rotation of the TCP in the tracker frame), not from the pose.
* **Standing pelvis height** above the floor, and the pelvis-height scale robot / human.
* **Role check**: feet lowest and near the floor, the waist 0.5 to 1.4 m up, the grippers in
  front of the body; left and right swapped show up as grippers behind the body.

The standing window is the calmest second of the recording (least tracker motion) unless
given.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from humi.capture.calibration import Calibration
from humi.capture.session import Session
from humi.errors import InputError
from humi.geometry import (
    quat_between,
    quat_conjugate,
    quat_multiply,
    quat_rotate,
)
from humi.robot import KEYPOINT_NAMES


@dataclass
class CalibrationConfig:
    foot_tracker_height: float = 0.07
    """Foot tracker (strapped on the instep) above the sole, metres."""
    floor_height: float | None = None
    """The floor's height on the tracker clock's z axis, metres, if known (None: from the
    feet)."""
    waist_to_pelvis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    foot_to_sole: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gripper_tcp_in_tracker: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = field(
        default_factory=lambda: {
            # The tracker sits on the gripper's top cover; the TCP is between the fingertips,
            # about 0.2 m ahead of it and 0.06 m below, on the tracker's -z axis side.
            # Measure your mount and pass it here.
            "left_gripper": ((0.0, -0.06, -0.2), (1.0, 0.0, 0.0, 0.0)),
            "right_gripper": ((0.0, -0.06, -0.2), (1.0, 0.0, 0.0, 0.0)),
        })
    standing: tuple[float, float] | None = None
    """(start, end) seconds of the standing pose on the tracker clock; None: automatic."""
    window: float = 1.0

    def with_mounts(self, path: str | Path) -> CalibrationConfig:
        """This configuration with the tracker mounts of a JSON file (``humi calibrate
        --mounts``): any of ``foot_tracker_height`` (m), ``waist_to_pelvis`` and
        ``foot_to_sole`` (``[x, y, z]``, m, heading frame), ``gripper_tcp_in_tracker`` (per
        gripper role ``[[x, y, z], [w, x, y, z]]``); what the file leaves out keeps its value.
        Measure them on your rig once and keep the file with it. Each must be plausible for a
        human body and a hand-held gripper (:data:`MOUNT_BOUNDS`, metres)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: cannot read the mounts ({exc})") from None
        known = ("foot_tracker_height", "waist_to_pelvis", "foot_to_sole",
                 "gripper_tcp_in_tracker")
        if not isinstance(data, dict) or set(data) - set(known):
            raise InputError(f"{path}: the mounts are a JSON object with some of {list(known)}"
                             + (f"; not {sorted(set(data) - set(known))}"
                                if isinstance(data, dict) else ""))
        values: dict = {}
        try:
            if "foot_tracker_height" in data:
                (height,) = _vector([data["foot_tracker_height"]], 1)
                values["foot_tracker_height"] = _bounded("foot_tracker_height", height)
            for key in ("waist_to_pelvis", "foot_to_sole"):
                if key in data:
                    values[key] = _vector(data[key], 3)
                    _bounded(key, float(np.linalg.norm(values[key])))
            if "gripper_tcp_in_tracker" in data:
                given = data["gripper_tcp_in_tracker"]
                if not isinstance(given, dict):
                    raise ValueError("gripper_tcp_in_tracker is {role: [[x, y, z], [w, x, y, "
                                     f"z]]}}, not {type(given).__name__}")
                tcp = dict(self.gripper_tcp_in_tracker)
                for role, (p, q) in given.items():
                    if role not in tcp:
                        raise ValueError(f"{role!r} is not a gripper role ({list(tcp)})")
                    tcp[role] = (_vector(p, 3), _vector(q, 4))
                    _bounded("gripper_tcp_in_tracker", float(np.linalg.norm(tcp[role][0])))
                    if abs(np.linalg.norm(tcp[role][1]) - 1.0) > 1e-3:
                        raise ValueError(f"{role}: {list(q)} is not a unit quaternion")
                values["gripper_tcp_in_tracker"] = tcp
        except (TypeError, ValueError, AttributeError) as exc:
            raise InputError(f"{path}: bad mounts ({exc})") from None
        return replace(self, **values)

    def mounts(self) -> dict:
        """The mounts as :meth:`with_mounts` reads them."""
        return {"foot_tracker_height": self.foot_tracker_height,
                "waist_to_pelvis": list(self.waist_to_pelvis),
                "foot_to_sole": list(self.foot_to_sole),
                "gripper_tcp_in_tracker": {r: [list(p), list(q)] for r, (p, q)
                                           in self.gripper_tcp_in_tracker.items()}}


MOUNT_BOUNDS: dict[str, float] = {
    "foot_tracker_height": 0.3,
    "waist_to_pelvis": 0.5,
    "foot_to_sole": 0.3,
    "gripper_tcp_in_tracker": 0.5,
}
"""The most each mount may measure, metres: a foot tracker's height above the sole, the
waist tracker's offset to the pelvis and the foot tracker's to the sole (their lengths), and
a gripper's TCP from its tracker (a hand-held gripper is under half a metre long)."""


def _bounded(key: str, length: float) -> float:
    if not 0.0 <= length <= MOUNT_BOUNDS[key]:
        raise ValueError(f"{key}: {length:.3g} m is not a plausible mount (0 to "
                         f"{MOUNT_BOUNDS[key]} m)")
    return length


def _vector(value: object, n: int) -> tuple[float, ...]:
    if isinstance(value, str | bytes | dict) or any(
            isinstance(x, bool) for x in value):  # type: ignore[union-attr]
        raise ValueError(f"{value!r} is not {n} numbers")
    v = tuple(float(x) for x in value)  # type: ignore[union-attr]
    if len(v) != n or not all(np.isfinite(v)):
        raise ValueError(f"{value!r} is not {n} finite numbers")
    return v


def _standing_windows(session: Session, config: CalibrationConfig) -> list[tuple[float, float]]:
    """Candidate standing windows, calmest first: ``config.standing`` alone when given, else
    every ``window``-long stretch (stepped by a quarter) where all five trackers are valid and
    the waist is within 10 cm of its usual top height (its 95th percentile), ordered by how
    little they move."""
    if config.standing is not None:
        return [config.standing]
    ref = session.streams[KEYPOINT_NAMES[0]]
    if len(ref.time) < 10:
        raise InputError(f"{session.path}: too few samples to calibrate")
    t0, t1 = ref.time[0], ref.time[-1]
    starts = np.arange(t0, max(t0, t1 - config.window) + 1e-9, config.window / 4)
    # Standing is (nearly) the highest the waist gets: a still kneel or squat is no candidate.
    upright = np.percentile(ref.pos[ref.valid, 2], 95) - 0.10 if ref.valid.any() else -np.inf
    scored = []
    for s in starts:
        near = (ref.time >= s) & (ref.time < s + config.window) & ref.valid
        if near.any() and ref.pos[near, 2].mean() < upright:
            continue
        motion = 0.0
        for role in KEYPOINT_NAMES:
            st = session.streams[role]
            sel = (st.time >= s) & (st.time < s + config.window) & st.valid
            if sel.sum() < 5:
                motion = np.inf
                break
            motion += float(np.linalg.norm(st.pos[sel].std(axis=0)))
        if np.isfinite(motion):
            scored.append((motion, float(s)))
    if not scored:
        raise InputError(f"{session.path}: no window where all five trackers are valid")
    return [(s, s + config.window) for _, s in sorted(scored)]


def _window_pose(session: Session, lo: float, hi: float
                 ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each role's mean position and rotation over ``lo..hi``."""
    pose: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for role in KEYPOINT_NAMES:
        st = session.streams[role]
        sel = (st.time >= lo) & (st.time <= hi) & st.valid
        if sel.sum() < 3:
            raise InputError(f"{role}: no valid samples in the standing window {lo:.2f}-{hi:.2f} s")
        q = st.quat[sel]
        q = q * np.sign(np.sum(q * q[:1], axis=1, keepdims=True))
        mean_q = q.mean(axis=0)
        pose[role] = (st.pos[sel].mean(axis=0), mean_q / np.linalg.norm(mean_q))
    return pose


def _standing_frame(pose: dict[str, tuple[np.ndarray, np.ndarray]], config: CalibrationConfig
                    ) -> tuple[float, np.ndarray, list[str]]:
    """Floor height, the upright heading (+y towards the left foot) and what is wrong with
    ``pose`` as a standing pose (nothing, when it is one)."""
    lf, rf = pose["left_foot"][0], pose["right_foot"][0]
    floor = (config.floor_height if config.floor_height is not None
             else 0.5 * (lf[2] + rf[2]) - config.foot_tracker_height)
    lateral = lf - rf
    lateral[2] = 0.0
    if np.linalg.norm(lateral) < 0.05:
        return floor, np.array([1.0, 0, 0, 0]), [
            "the feet are less than 5 cm apart: stand with the feet hip-width apart"]
    heading = quat_between([0.0, 1.0, 0.0], lateral)
    forward = quat_rotate(heading, [1.0, 0.0, 0.0])
    return floor, heading, _role_problems(pose, floor, forward)


def calibrate(session: Session, config: CalibrationConfig | None = None) -> Calibration:
    """Tracker-to-frame offsets, floor and standing height from a session's standing pose:
    the calmest window that is a standing pose (or ``config.standing``)."""
    config = config or CalibrationConfig()
    missing = [r for r in KEYPOINT_NAMES if r not in session.streams]
    if missing:
        raise InputError(f"{session.path}: no stream for {missing}")
    first_problems = None
    for lo, hi in _standing_windows(session, config):
        pose = _window_pose(session, lo, hi)
        floor, heading, problems = _standing_frame(pose, config)
        if not problems:
            break
        first_problems = first_problems or (lo, hi, problems)
    else:
        lo, _, problems = first_problems
        start = session.streams[KEYPOINT_NAMES[0]].time[0]
        where = ("" if config.standing is not None else " (no calm window is a standing "
                 f"pose; the calmest, {lo - start:.1f} s in, has these problems)")
        raise InputError("role check failed" + where + ": " + "; ".join(problems))

    def offset(role: str, frame_pos: np.ndarray) -> tuple[list[float], list[float]]:
        tp, tq = pose[role]
        inv = quat_conjugate(tq)
        return (quat_rotate(inv, frame_pos - tp).tolist(), quat_multiply(inv, heading).tolist())

    offsets = {"pelvis": offset("pelvis", pose["pelvis"][0] + quat_rotate(
        heading, config.waist_to_pelvis))}
    for role in ("left_foot", "right_foot"):
        sole = pose[role][0].copy()
        sole[2] = floor
        offsets[role] = offset(role, sole + quat_rotate(heading, config.foot_to_sole))
    for role in ("left_gripper", "right_gripper"):
        p, q = config.gripper_tcp_in_tracker[role]
        offsets[role] = (list(p), list(q))
    standing = float(pose["pelvis"][0][2] + quat_rotate(heading, config.waist_to_pelvis)[2]
                     - floor)
    return Calibration.measured(offsets, float(floor), standing, (lo, hi))


def _role_problems(pose: dict[str, tuple[np.ndarray, np.ndarray]], floor: float,
                   forward: np.ndarray) -> list[str]:
    problems = []
    heights = {r: float(p[0][2] - floor) for r, p in pose.items()}
    for role in ("left_foot", "right_foot"):
        if heights[role] > 0.25:
            problems.append(f"{role} tracker is {heights[role]:.2f} m above the floor (expected "
                            "on a foot)")
    if not 0.5 <= heights["pelvis"] <= 1.4:
        problems.append(f"waist tracker is {heights['pelvis']:.2f} m above the floor "
                        "(expected 0.5 to 1.4 m)")
    waist = pose["pelvis"][0]
    for role in ("left_gripper", "right_gripper"):
        ahead = float((pose[role][0] - waist) @ forward)
        if ahead < -0.05:
            problems.append(f"{role} is {-ahead:.2f} m behind the body: left and right trackers "
                            "(feet or grippers) look swapped, or this is not a standing pose")
    return problems + side_problems({r: p[0] for r, p in pose.items()}, forward)


def side_problems(positions: dict[str, np.ndarray], forward: np.ndarray) -> list[str]:
    """Left and right swapped at a standing pose: each ``left_*`` keypoint must be left of its
    ``right_*`` one, seen along ``forward`` (the body's heading, z up)."""
    lateral = np.cross([0.0, 0.0, 1.0], forward)
    problems = []
    for part in ("gripper", "foot"):
        side = float((positions[f"left_{part}"] - positions[f"right_{part}"]) @ lateral)
        if side < 0.0:
            problems.append(f"the left {part} is right of the right {part}: the {part} "
                            "trackers look swapped")
    return problems
