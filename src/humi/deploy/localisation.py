r"""The robot's pelvis in the world: a Vive tracker on the pelvis, calibrated, with the IMU.

The student needs the pelvis pose in the demonstration's world (floor at :math:`z = 0`) and
its base velocity; the robot itself knows only its joints and its IMU. A tracker on the
pelvis gives :math:`T_{wt}` (its own pose in the tracker world); the calibration gives the
mount :math:`T_{pt}` (the tracker in the pelvis frame) and the floor height :math:`z_f` in the
tracker world, so that

.. math:: T_{wp} = T_{wt}\,T_{pt}^{-1}, \qquad p_{wp} \leftarrow p_{wp} - z_f\,e_z .

**Calibration** (``humi calibrate robot``, :func:`calibrate_pelvis_tracker`): the robot stands
in its default pose, feet flat on the floor. Forward kinematics of the measured joint angles
gives the pelvis height above the soles :math:`h` and the pelvis tilt relative to the feet
:math:`R_{tilt}` (the ankle-roll links are level when the feet are flat). One static pose
cannot tell the mount's yaw from the way the robot faces, nor its horizontal offset from
where the robot stands: those two come from the mount's design (:class:`PelvisMount`), and
the tilt and the height are measured:

.. math:: R_{wp} = R_z(\psi)\,R_{tilt}, \quad \psi = \operatorname{heading}(R_{wt} R_{0}^\top),
   \qquad p_{wp} = \big(p_{wt} - R_{wp}\,p_0\big)_{xy} + (z_f + h)\,e_z,

with :math:`(p_0, R_0)` the nominal mount, then :math:`T_{pt} = T_{wp}^{-1} T_{wt}`. The IMU's
gravity is checked against the kinematic tilt (they disagree when a foot is not flat).

**At run time** (:class:`Localiser`): roll and pitch from the robot's IMU (what its gravity
estimate measures best), heading and position from the calibrated tracker, the base linear
velocity as the calibrated pelvis point's finite difference, exponentially smoothed and
rotated into the pelvis frame; the angular velocity is the IMU's gyro, unchanged.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from humi.errors import InputError
from humi.geometry import (
    heading,
    quat_conjugate,
    quat_from_euler,
    quat_mean,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
    with_heading,
)
from humi.robot.kinematic_model import KinematicModel
from humi.schema import check_schema

SCHEMA = "humi.robot_calibration/1"
SIDES = ("left", "right")


@dataclass(frozen=True)
class PelvisMount:
    """The pelvis tracker's mount as designed: the tracker's pose in the pelvis frame."""

    pos: tuple[float, float, float] = (-0.10, 0.0, 0.05)
    """Tracker position in the pelvis frame, m: on the back of the pelvis (only x and y are
    taken from here; the height is measured)."""
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    """Tracker orientation in the pelvis frame, wxyz (only its heading is taken from here;
    the tilt is measured)."""

    @classmethod
    def parse(cls, text: str | None) -> PelvisMount:
        """From ``X,Y,Z,ROLL,PITCH,YAW`` (m, deg; :func:`humi.deploy.config.mount_text`);
        None: the designed mount."""
        if text is None:
            return cls()
        values = [float(v) for v in text.split(",")]
        quat = quat_from_euler(values[3:], "xyz", degrees=True)
        return cls(tuple(values[:3]), tuple(float(v) for v in quat))


@dataclass
class PelvisTrackerCalibration:
    """What ``humi calibrate robot`` stores (JSON, :data:`SCHEMA`)."""

    tracker_pos: list[float]
    """The tracker's position in the pelvis frame, m."""
    tracker_quat: list[float]
    """The tracker's orientation in the pelvis frame, wxyz."""
    floor_z: float
    """The floor's height in the tracker world, m (subtracted from the pelvis height)."""
    standing_height: float = 0.0
    """Pelvis height above the soles in the calibration pose, m."""
    imu_tilt_disagreement_deg: float | None = None
    """Angle between the IMU's and the kinematics' up directions at calibration."""
    tracker: str = ""
    """The tracker's serial (or ``sim``)."""
    schema: str = field(default=SCHEMA)

    def pelvis_pose(self, tracker_pos: np.ndarray, tracker_quat: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """The pelvis pose (floor at z = 0) from one tracker pose."""
        q_pt = np.asarray(self.tracker_quat, float)
        quat = quat_normalize(quat_multiply(tracker_quat, quat_conjugate(q_pt)))
        pos = np.asarray(tracker_pos, float) - quat_rotate(quat, self.tracker_pos)
        return pos - [0.0, 0.0, self.floor_z], quat

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> PelvisTrackerCalibration:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: not a robot calibration ({exc})") from None
        check_schema(data.get("schema") if isinstance(data, dict) else None, SCHEMA, path,
                     "a robot calibration", "write one with humi calibrate robot")
        try:
            out = cls(**data)
            values = [*out.tracker_pos, *out.tracker_quat, out.floor_z]
        except TypeError as exc:
            raise InputError(f"{path}: malformed robot calibration ({exc})") from None
        if (len(out.tracker_pos) != 3 or len(out.tracker_quat) != 4
                or not np.isfinite(values).all()
                or abs(np.linalg.norm(out.tracker_quat) - 1.0) > 1e-3):
            raise InputError(f"{path}: the mount must be 3 finite metres and a unit wxyz "
                            "quaternion, the floor a finite height")
        return out


def standing_pelvis(model: KinematicModel, joint_names: tuple[str, ...], joint_pos: np.ndarray
                    ) -> tuple[float, np.ndarray]:
    """Pelvis height above the soles and the pelvis tilt (wxyz, heading zero) with both feet
    flat, from the joint angles (in ``joint_names`` order): the pelvis frame as seen from the
    mean ankle-roll frame."""
    m = model.model
    data = mujoco.MjData(m)
    # The pelvis at the origin, upright.
    data.qpos[:] = model.qpos(model.joint_qpos_adr(joint_names), joint_pos, np.zeros(3),
                              np.array([1.0, 0.0, 0.0, 0.0]))
    mujoco.mj_kinematics(m, data)
    tilts, soles = [], []
    for side in SIDES:
        ankle = data.xquat[model.body_id(f"{side}_ankle_roll_link")]
        tilts.append(quat_conjugate(ankle))  # pelvis in the (level) ankle frame
        r = quat_to_matrix(ankle)
        for g in range(m.ngeom):
            name = m.geom(g).name.removeprefix(model.prefix)
            if name.startswith(f"{side}_foot") and name.endswith("_collision"):
                # The capsule's lowest point, along the ankle frame's down axis.
                soles.append(r.T @ data.geom_xpos[g] - m.geom_size[g, 0] * np.array(
                    [0, 0, 1.0]))
    if not soles:
        raise InputError("the robot model has no foot collision geometry to stand on")
    tilt = quat_mean(np.stack(tilts))
    tilt = with_heading(tilt, 0.0)
    sole_in_ankle_z = np.mean([s[2] for s in soles])
    # The pelvis origin's height above the sole plane, measured along the level ankle z.
    height = -float(sole_in_ankle_z)
    return height, tilt


def calibrate_pelvis_tracker(tracker_pos: np.ndarray, tracker_quat: np.ndarray,
                             joint_pos: np.ndarray, model: KinematicModel,
                             joint_names: tuple[str, ...], floor_z: float = 0.0,
                             mount: PelvisMount | None = None,
                             imu_quat: np.ndarray | None = None,
                             tracker: str = "") -> PelvisTrackerCalibration:
    """The mount and the floor from a still window (see the module docstring):
    ``tracker_pos`` (N, 3) and ``tracker_quat`` (N, 4) in the tracker world, the joint angles
    (N, 29) in ``joint_names`` order, optionally the IMU orientation (N, 4)."""
    mount = mount or PelvisMount()
    if len(tracker_pos) < 2:
        raise InputError("the calibration needs a still window of tracker samples, got "
                        f"{len(tracker_pos)}")
    p_wt, q_wt = np.asarray(tracker_pos, float).mean(axis=0), quat_mean(tracker_quat)
    spread = float(np.linalg.norm(np.asarray(tracker_pos) - p_wt, axis=1).max())
    if spread > 0.02:
        raise InputError(f"the pelvis tracker moved {100 * spread:.1f} cm during the "
                        "calibration: the robot must stand still")
    height, tilt = standing_pelvis(model, joint_names, np.mean(joint_pos, axis=0))
    psi = heading(quat_multiply(q_wt, quat_conjugate(mount.quat)))
    q_wp = with_heading(tilt, psi)
    p_wp = p_wt - quat_rotate(q_wp, mount.pos)
    p_wp[2] = floor_z + height
    q_pt = quat_normalize(quat_multiply(quat_conjugate(q_wp), q_wt))
    p_pt = quat_rotate(quat_conjugate(q_wp), p_wt - p_wp)
    disagreement = None
    if imu_quat is not None:
        q_imu = quat_mean(imu_quat)
        up_imu, up_fk = quat_rotate(q_imu, [0, 0, 1.0]), quat_rotate(q_wp, [0, 0, 1.0])
        disagreement = float(np.degrees(np.arccos(np.clip(up_imu @ up_fk, -1.0, 1.0))))
    return PelvisTrackerCalibration(
        tracker_pos=[float(v) for v in p_pt], tracker_quat=[float(v) for v in q_pt],
        floor_z=float(floor_z), standing_height=height,
        imu_tilt_disagreement_deg=disagreement, tracker=tracker)


class Localiser:
    """The pelvis pose and base velocity each control step, from the calibrated tracker and
    the IMU (see the module docstring)."""

    def __init__(self, calibration: PelvisTrackerCalibration, smoothing: float = 0.2) -> None:
        """``smoothing``: the exponential filter's weight of each new velocity estimate."""
        self.calibration = calibration
        self.alpha = smoothing
        self._last: tuple[float, np.ndarray] | None = None
        self.velocity_w = np.zeros(3)

    def __call__(self, now: float, tracker_pos: np.ndarray, tracker_quat: np.ndarray,
                 imu_quat: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pelvis position, orientation (wxyz) and linear velocity in the pelvis frame."""
        pos, quat = self.calibration.pelvis_pose(tracker_pos, tracker_quat)
        if imu_quat is not None:  # roll and pitch from the IMU, heading from the tracker
            quat = with_heading(np.asarray(imu_quat, float), heading(quat))
        if self._last is not None and now > self._last[0]:
            raw = (pos - self._last[1]) / (now - self._last[0])
            self.velocity_w = (1 - self.alpha) * self.velocity_w + self.alpha * raw
        self._last = (now, pos)
        return pos, quat, quat_rotate(quat_conjugate(quat), self.velocity_w)


def record_standing(backend, read_tracker, control_dt: float, seconds: float = 1.0,
                    pace: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``seconds`` of tracker poses, joint angles and IMU orientations, one per control step
    (``pace``: at the wall clock's rate, for a real robot). Nothing is commanded: the robot
    stands by itself (Unitree's own stand mode, or the simulation at rest)."""
    import time

    pos, quat, joints, imu = [], [], [], []
    start = time.monotonic()
    for k in range(max(2, round(seconds / control_dt))):
        if pace:
            time.sleep(max(0.0, start + k * control_dt - time.monotonic()))
        p, q = read_tracker()
        state = backend.read(k * control_dt)
        pos.append(np.array(p, float))
        quat.append(np.array(q, float))
        joints.append(state.joint_pos)
        imu.append(backend.imu_quat())
    return np.stack(pos), np.stack(quat), np.stack(joints), np.stack(imu)
