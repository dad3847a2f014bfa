r"""The public HuMI recorder's files (``record-pose`` in ``packages/htc_interface``) as a humi
session: ``humi import humi-recordings DIR --out SESSION``.

**Their files.** One episode per ``recording_%Y.%m.%d_%H.%M.%S.%f.json`` (named by its start,
local time): ``{"episode": [{"timestamp": Unix s, "<role>_pose": {"position": [m],
"quaternion_wxyz": [...]}}, ...], "prompt": str}`` at 120 Hz, roles ``root``, ``left_hand``,
``right_hand``, ``left_foot``, ``right_foot``. The recorder has already put every pose in
their robot world (SteamVR's standing universe turned z-up: robot x, y, z = OpenVR z, x, y)
and through a fixed per-role tracker transform (``htc/pose_common.py``):

* ``left_hand`` / ``right_hand``: their ``hand_site``, the wrist-yaw link plus
  (0.235, 0, −0.0425) m with its axes (:data:`HAND_SITE_IN_WRIST_YAW`);
* ``root``, ``left_foot``, ``right_foot``: the trackers' own frames (waist, shoes), turned.

**Their calibration** (``ikumi/solver.py``, at each episode's first frame), which this import
follows so that their recordings mean here what they mean there:

* feet: the ankle-pitch link is ``foot_tracker_x_offset`` behind the foot tracker along the
  foot's x axis, the foot level with the feet midpoint's heading at the first frame:
  :math:`T_{ankle} = T_{tracker} (R_f^\top R_{t,0},\ (x_f, 0, 0))^{-1}`,
  :math:`R_f = R_z(\operatorname{yaw}(\operatorname{slerp}(R_{l,0}, R_{r,0}, ½)))`;
* pelvis: ``root_tracker_x_offset`` behind the waist tracker along the tracker's x axis,
  level at the first frame but for the preset's ``standing_pelvis_pitch``:
  :math:`T_{pelvis} = T_{tracker} (R_{t,0}^\top R_z(\psi_0) R_y(\theta),\ (-x_r, 0, 0))`.

Those offsets differ per task, hence ``--preset`` (their ``ikumi/config.py`` task configs,
:data:`PRESETS`). Their IK then scales the pelvis height to the preset's standing height
(0.763 m ``default``, 0.793 m ``pick``, 0.6 m ``pick-low``: a low-crouching task is retargeted
lower); so does humi: the session's calibration records the scale as the preset's height over
the demonstrator's standing pelvis height (median over the episodes' first frames), which
every later stage applies as it applies ``humi calibrate``'s. The floor is where the feet
stand at the first frames.

**The session.** Streams in humi's keypoint frames (the gripper TCP, the sole site, the
pelvis), on their Unix clock as recorded; the calibration's offsets are identity (each
episode's own calibration is already applied); one episode per file, labelled with its
prompt, accepted. A file that cannot be read (a missing role, time going back, a non-unit
quaternion, no frames) is named with the frame and skipped; the others still import.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.errors import ConfigError, HumiError, InputError
from humi.geometry import (
    heading,
    pose_compose,
    quat_conjugate,
    quat_from_euler,
    quat_multiply,
    quat_rotate,
    quat_slerp,
)
from humi.robot import DEFAULT_GRIPPER_TCP_OFFSET, KEYPOINT_NAMES, G1Robot

ROLES = {"root": "pelvis", "left_hand": "left_gripper", "right_hand": "right_gripper",
         "left_foot": "left_foot", "right_foot": "right_foot"}
"""Their role name to humi's keypoint."""
HAND_SITE_IN_WRIST_YAW = DEFAULT_GRIPPER_TCP_OFFSET
"""Their ``hand_site``, in the wrist-yaw link (their ``g1_29dof_rev_1_0.xml``; no rotation):
humi's gripper TCP is theirs, so their hand poses are humi's TCP poses unless a G1Config gives
another, measured TCP (tests/test_robot.py reads it from their model file)."""
FILE_GLOB = "recording_*.json"
QUAT_NORM_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Preset:
    """One of their IK task configs, as far as the tracker calibration goes."""

    root_tracker_x_offset: float = 0.10
    """Pelvis behind the waist tracker along the tracker's x axis, m."""
    foot_tracker_x_offset: float = 0.10
    """Ankle (pitch link) behind the foot tracker along the foot's x axis, m."""
    standing_pelvis_pitch: float = 0.0
    """Pelvis pitch taken as the first frame's, rad."""
    standing_pelvis_height: float = 0.763
    """The robot's standing pelvis height their IK scales the pelvis to, m."""


PRESETS: dict[str, Preset] = {
    "default": Preset(),
    "proposal": Preset(),
    "walk": Preset(standing_pelvis_height=0.793),
    "squat_pick_ground": Preset(standing_pelvis_pitch=0.1),
    "pick-low": Preset(root_tracker_x_offset=-0.3, standing_pelvis_pitch=0.1,
                       standing_pelvis_height=0.6),
    "toss": Preset(),
    "unsheathe": Preset(standing_pelvis_height=0.793),
    "pick": Preset(root_tracker_x_offset=-0.22, foot_tracker_x_offset=0.18,
                   standing_pelvis_height=0.793),
    "shelf": Preset(root_tracker_x_offset=-0.22, foot_tracker_x_offset=0.18,
                    standing_pelvis_height=0.793),
}
"""Their ``ikumi/config.py`` task configs (``default`` is their ``IKConfig()``)."""


@dataclass
class Recording:
    """One of their episode files, read and checked."""

    path: Path
    time: np.ndarray
    """(T,) Unix seconds."""
    pos: dict[str, np.ndarray]
    """Per their role, (T, 3) metres."""
    quat: dict[str, np.ndarray]
    """Per their role, (T, 4) wxyz."""
    prompt: str


def episode_json(path: Path, what: str) -> tuple[dict, list]:
    """Their episode file's JSON object and its non-empty ``episode`` list of frames (the
    recorder's and the offline IK's share the shape)."""
    from humi.spans import check_file_size

    check_file_size(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a {what} ({exc})") from None
    frames = data.get("episode") if isinstance(data, dict) else None
    if not isinstance(frames, list) or not frames:
        raise InputError(f"{path}: no frames (expected {{\"episode\": [frame, ...]}})")
    return data, frames


def read_recording(path: str | Path) -> Recording:
    """One file, every frame checked; :class:`HumiError` names the file and the frame."""
    path = Path(path)
    data, frames = episode_json(path, "HuMI recording")
    n = len(frames)
    time = np.empty(n)
    pos = {r: np.empty((n, 3)) for r in ROLES}
    quat = {r: np.empty((n, 4)) for r in ROLES}
    for i, frame in enumerate(frames):
        try:
            time[i] = float(frame["timestamp"])
            for role in ROLES:
                pose = frame.get(f"{role}_pose")
                if pose is None:
                    raise InputError(f"{path}: frame {i} has no {role}_pose")
                pos[role][i] = pose["position"]
                quat[role][i] = pose["quaternion_wxyz"]
        except HumiError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{path}: frame {i} is malformed ({type(exc).__name__}: {exc})"
                            ) from None
    _check(path, time, pos, quat)
    prompt = data.get("prompt") or ""
    return Recording(path, time, pos, quat, str(prompt))


def _check(path: Path, time: np.ndarray, pos: dict, quat: dict) -> None:
    from humi.spans import check_span

    bad = ~np.isfinite(time)
    if bad.any():
        raise InputError(f"{path}: frame {int(np.argmax(bad))}: timestamp is not finite")
    back = np.flatnonzero(np.diff(time) <= 0)
    if len(back):
        i = int(back[0]) + 1
        raise InputError(f"{path}: frame {i}: time goes back ({time[i]:.6f} after "
                        f"{time[i - 1]:.6f})")
    if len(time) < 2:
        raise InputError(f"{path}: one frame is no episode")
    check_span(float(time[0]), float(time[-1]), str(path))
    for role in ROLES:
        finite = np.isfinite(pos[role]).all(axis=1) & np.isfinite(quat[role]).all(axis=1)
        if not finite.all():
            raise InputError(f"{path}: frame {int(np.argmax(~finite))}: {role} pose is not "
                            "finite")
        norm = np.linalg.norm(quat[role], axis=1)
        off = np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE
        if off.any():
            i = int(np.argmax(off))
            raise InputError(f"{path}: frame {i}: {role} quaternion has norm {norm[i]:.4f}, "
                            "not 1")


@dataclass(frozen=True)
class RoleCalibration:
    r"""Their calibration as one fixed offset per role: humi's keypoint frame in the role's
    frame, :math:`T_k = T_{role}\,T_{offset}` (see the module docstring)."""

    offsets: dict[str, tuple[np.ndarray, np.ndarray]]
    """Per their role: (position, wxyz) of the humi keypoint in the role frame."""

    @classmethod
    def from_first_frame(cls, quat: dict[str, np.ndarray], preset: Preset, robot: G1Robot
                         ) -> RoleCalibration:
        """Their IK's calibration from the role orientations at an episode's first frame
        (the demonstrator standing, body frames level)."""
        feet_yaw = heading(quat_slerp(quat["left_foot"], quat["right_foot"], 0.5))
        foot_level = quat_from_euler([0.0, 0.0, feet_yaw], "xyz")
        # (scipy's extrinsic "xyz": R_z(yaw) R_y(pitch) R_x(roll).)
        pelvis = quat_from_euler([0.0, preset.standing_pelvis_pitch, heading(quat["root"])],
                                 "xyz")
        mounts = {"root": quat_multiply(quat_conjugate(quat["root"]), pelvis)}
        for foot in ("left_foot", "right_foot"):
            # foot-to-tracker rotation R_f^T R_t0; its inverse is the tracker-to-foot one.
            mounts[foot] = quat_conjugate(quat_multiply(quat_conjugate(foot_level), quat[foot]))
        return cls.with_mounts(mounts, preset, robot)

    @classmethod
    def nominal(cls, preset: Preset, robot: G1Robot) -> RoleCalibration:
        """Trackers mounted square to the body (what ``humi serve-trackers`` serves from
        keypoint frames)."""
        identity = np.array([1.0, 0.0, 0.0, 0.0])
        return cls.with_mounts({r: identity for r in ("root", "left_foot", "right_foot")},
                               preset, robot)

    @classmethod
    def with_mounts(cls, mounts: dict[str, np.ndarray], preset: Preset, robot: G1Robot
                    ) -> RoleCalibration:
        """The offsets for given tracker-to-body rotations of the waist and foot trackers."""
        identity = np.array([1.0, 0.0, 0.0, 0.0])
        # Grippers: their hand site to humi's TCP (both in the wrist-yaw link at yaw zero).
        tcp = np.asarray(robot.config.gripper_tcp_offset) - HAND_SITE_IN_WRIST_YAW
        offsets = {"left_hand": (tcp, identity), "right_hand": (tcp, identity),
                   "root": (np.array([-preset.root_tracker_x_offset, 0.0, 0.0]),
                            np.asarray(mounts["root"], float))}
        for foot in ("left_foot", "right_foot"):
            # The tracker is at (x_f, 0, 0) in the foot (ankle-pitch) frame.
            t_to_f = np.asarray(mounts[foot], float)
            t_to_f_pos = -quat_rotate(t_to_f, [preset.foot_tracker_x_offset, 0.0, 0.0])
            # Then the ankle-pitch link to humi's sole site (the ankle-roll joint at zero).
            offsets[foot] = pose_compose(t_to_f_pos, t_to_f, _ankle_pitch_to_sole(robot, foot),
                                         identity)
        return cls({r: (np.asarray(p, float), np.asarray(q, float))
                    for r, (p, q) in offsets.items()})

    def apply(self, pos: dict[str, np.ndarray], quat: dict[str, np.ndarray]
              ) -> tuple[np.ndarray, np.ndarray]:
        """Role poses (each ``(..., 3)``, ``(..., 4)``) to humi's keypoints, stacked in
        :data:`humi.robot.KEYPOINT_NAMES` order on the second-to-last axis."""
        out_pos, out_quat = [], []
        for name in KEYPOINT_NAMES:
            role = THEIR_ROLE[name]
            p, q = self.offsets[role]
            kp, kq = pose_compose(pos[role], quat[role], np.broadcast_to(p, pos[role].shape),
                                  np.broadcast_to(q, quat[role].shape))
            out_pos.append(kp)
            out_quat.append(kq)
        return np.stack(out_pos, axis=-2), np.stack(out_quat, axis=-2)

    def roles(self, pos: np.ndarray, quat: np.ndarray
              ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The inverse: humi keypoints ``(..., 5, 3)``, ``(..., 5, 4)`` to role poses."""
        out_pos, out_quat = {}, {}
        for k, name in enumerate(KEYPOINT_NAMES):
            role = THEIR_ROLE[name]
            p, q = self.offsets[role]
            q_inv = quat_conjugate(q)
            p_inv = -quat_rotate(q_inv, p)
            out_pos[role], out_quat[role] = pose_compose(
                pos[..., k, :], quat[..., k, :], np.broadcast_to(p_inv, pos[..., k, :].shape),
                np.broadcast_to(q_inv, quat[..., k, :].shape))
        return out_pos, out_quat


THEIR_ROLE = {v: k for k, v in ROLES.items()}
"""humi's keypoint to their role name."""


def keypoints(recording: Recording, preset: Preset, robot: G1Robot
              ) -> tuple[np.ndarray, np.ndarray]:
    """``(T, 5, 3)`` positions and ``(T, 5, 4)`` orientations of humi's keypoints
    (:data:`humi.robot.KEYPOINT_NAMES`) in their world, by their first-frame calibration
    (see the module docstring)."""
    first = {role: q[0] for role, q in recording.quat.items()}
    return RoleCalibration.from_first_frame(first, preset, robot).apply(recording.pos,
                                                                        recording.quat)


def _ankle_pitch_to_sole(robot: G1Robot, foot: str) -> np.ndarray:
    """humi's foot keypoint (a site on the ankle-roll link) in the ankle-pitch link's frame
    with the ankle-roll joint at zero; the model's offsets, no rotation between them."""
    m = robot.model
    link = robot.keypoint_links[foot]
    roll = m.body(link.link)
    side = foot.split("_")[0]
    if m.body(int(roll.parentid[0])).name != f"{side}_ankle_pitch_link":
        raise InputError("the G1 model's foot keypoint is not on the ankle-roll link")
    return np.asarray(roll.pos) + quat_rotate(roll.quat, link.pos)


@dataclass
class ImportReport:
    """What ``humi import humi-recordings`` did."""

    session: str
    episodes: list[dict]
    """Per imported file: its name, frames, seconds, prompt."""
    skipped: list[str]
    """One line per file that did not import, naming the file and the frame."""
    preset: str
    pelvis_height_scale: float
    floor_height: float


def recording_files(directory: Path) -> list[Path]:
    files = sorted(Path(directory).glob(FILE_GLOB))
    if not files:
        raise InputError(f"{directory}: no {FILE_GLOB} files (the HuMI recorder's episodes)")
    return files


def import_recordings(directory: str | Path, out: str | Path, preset: str = "default",
                      tracker_config: str | Path | None = None,
                      robot: G1Robot | None = None) -> ImportReport:
    """Every recording of ``directory`` into one new humi session at ``out`` (see the module
    docstring); files that cannot be read are skipped and reported."""
    from humi.capture.calibration import Calibration
    from humi.capture.session import SessionWriter
    from humi.robot import default_robot

    if preset not in PRESETS:
        raise ConfigError(f"--preset {preset!r}: one of {', '.join(PRESETS)}")
    robot = robot or default_robot()
    serial_to_role = _serials(tracker_config) if tracker_config is not None else {}
    readable, skipped = [], []
    for path in recording_files(Path(directory)):
        try:
            readable.append(read_recording(path))
        except HumiError as exc:
            skipped.append(str(exc))
    readable.sort(key=lambda r: r.time[0])
    kept: list[Recording] = []
    for rec in readable:
        if kept and rec.time[0] <= kept[-1].time[-1]:
            skipped.append(f"{rec.path}: starts at {rec.time[0]:.3f}, inside "
                           f"{kept[-1].path.name} (ends {kept[-1].time[-1]:.3f})")
            continue
        kept.append(rec)
    if not kept:
        raise InputError(f"{directory}: no recording could be imported:\n  " +
                        "\n  ".join(skipped))
    converted = []
    for rec in kept:
        pos, quat = keypoints(rec, PRESETS[preset], robot)
        problems = _first_frame_sides(pos, quat)
        if problems:
            skipped.append(f"{rec.path}: frame 0: {'; '.join(problems)} (check "
                           "tracker_config.json)")
            continue
        converted.append((rec, pos, quat))
    if not converted:
        raise InputError(f"{directory}: no recording could be imported:\n  " +
                        "\n  ".join(skipped))
    kept = [rec for rec, _, _ in converted]
    floor, pelvis = _standing(converted)
    t0 = float(kept[0].time[0])
    identity = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    # Their IK scales to its own target height (the preset's), so the import does too.
    calibration = Calibration.measured(
        dict.fromkeys(KEYPOINT_NAMES, identity), floor, pelvis,
        (t0, min(t0 + 1.0, float(kept[0].time[-1]))), PRESETS[preset].standing_pelvis_height)
    writer = SessionWriter(out, source=f"humi-recordings:{Path(directory).resolve()}",
                           serial_to_role=serial_to_role)
    try:
        for rec, pos, quat in converted:
            for k, role in enumerate(KEYPOINT_NAMES):
                writer.add_many(role, rec.time, pos[:, k], quat[:, k],
                                np.ones(len(rec.time), bool))
        for rec, _, _ in converted:
            writer.start_episode(float(rec.time[0]), rec.prompt)
            writer.stop_episode(float(rec.time[-1]))
            writer.mark_last(True)
        writer.set_calibration(calibration)
        writer.meta["imported"] = {
            "from": "HuMI4OpenHLM record-pose", "preset": preset,
            "files": [rec.path.name for rec in kept], "skipped": skipped,
            "calibration": "each episode's first frame (their IK's convention)"}
        writer.write_meta()
    finally:
        writer.close()
    episodes = [{"file": rec.path.name, "frames": len(rec.time),
                 "seconds": float(rec.time[-1] - rec.time[0]), "prompt": rec.prompt}
                for rec in kept]
    return ImportReport(str(out), episodes, skipped, preset, calibration.pelvis_height_scale,
                        float(floor))


def _first_frame_sides(pos: np.ndarray, quat: np.ndarray) -> list[str]:
    """Left and right swapped at the episode's standing start (humi calibrate's check), seen
    along the pelvis keypoint's heading."""
    from humi.capture.calibrate import side_problems

    pelvis = KEYPOINT_NAMES.index("pelvis")
    forward = quat_rotate(quat[0, pelvis], np.array([1.0, 0.0, 0.0]))
    forward[2] = 0.0
    return side_problems({k: pos[0, i] for i, k in enumerate(KEYPOINT_NAMES)},
                         forward / max(np.linalg.norm(forward), 1e-9))


def _standing(converted) -> tuple[float, float]:
    """The floor (where the soles are at the episodes' first frames) and the demonstrator's
    standing pelvis height above it, medians over the episodes."""
    feet = [KEYPOINT_NAMES.index("left_foot"), KEYPOINT_NAMES.index("right_foot")]
    pelvis = KEYPOINT_NAMES.index("pelvis")
    floors = [float(pos[0, feet, 2].mean()) for _, pos, _ in converted]
    floor = float(np.median(floors))
    heights = [float(pos[0, pelvis, 2]) - floor for _, pos, _ in converted]
    height = float(np.median(heights))
    if not 0.3 < height < 1.5:
        raise InputError(f"the pelvis stands {height:.2f} m above the feet at the episodes' "
                        "first frames: not a standing start (wrong --preset, or roles?)")
    return floor, height


def _serials(path: str | Path) -> dict[str, str]:
    """Their ``tracker_config.json`` (``{role: serial}``) as humi's serial-to-keypoint map."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a tracker config ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a tracker config is {{role: serial}}")
    out = {}
    for role, serial in data.items():
        if role in ROLES:
            out[str(serial)] = ROLES[role]
    return out
