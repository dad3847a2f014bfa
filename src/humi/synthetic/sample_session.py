"""A synthetic but physically consistent recorded session, with its ground truth.

The bundled sample session (``data/sample/session``, ``humi make-sample``) and the
pipeline's end-to-end tests are made here. The body comes from real human motion capture
(a CMU clip): ``episodes`` passes of the clip, each followed by a pause, walked on from where
the last one ended. Each gripper's pose is the mocap hand's with a wrist wobble on top (a
person turns a gripper while using it; it also gives the sync something to lock on to). Per
episode and gripper, a GoPro clip starts ``lead`` seconds before the pass and stops ``tail``
seconds after it, as a demonstrator starts and stops the cameras:

* its picture stream shows that gripper's two finger tags at known widths
  (:func:`humi.synthetic.render.render_gripper_video`);
* its GPMF track (:mod:`humi.synthetic.gpmf_writer`, read back by GoPro's own parser) holds the
  camera's angular velocity and specific force, derived from the same gripper pose through
  a known camera-to-tracker mount, with gyro noise and bias, at the known clock offset.

The five tracker streams are sampled at 90 Hz with timing jitter and noise, through known
tracker-to-keypoint offsets. The session is calibrated as a user calibrates one: ``humi
calibrate`` on its standing pose with the rig's mounts (``mounts.json``), so its calibration
is what the command computes; ``ground_truth.json`` keeps the true offsets.

**As real hardware makes it.** Tracker times are Unix seconds (``clock_start`` onwards) and
the recording runs ``recording_lead`` seconds before the first clip and ``recording_tail``
after the last. Each camera writes its card as a GoPro does: ``GX01nnnn.MP4`` per recording,
numbered on from 1, the recording of episode ``chapter_episode`` cut into two chapter files
(``GX01nnnn``, ``GX02nnnn``); ``creation_time`` and ``timecode`` on the camera's own local
clock (UTC+1, off by ``camera_clock_error``), a GPS fix on the left camera only, the serial
in the user data. The cards are then added as a user would, by
:func:`humi.process.add_videos.add_videos`: roles come from the finger tags. Widths are the
finger opening (0 when closed); the tags are ``closed_separation`` apart when closed.
``ground_truth.json`` holds every recording's clock offset (Unix time of its video time 0),
each gripper's mount and every frame's opening.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np

from humi.capture.calibrate import CalibrationConfig, calibrate
from humi.capture.mocap import BVHSource
from humi.capture.session import Session, SessionWriter
from humi.errors import InputError
from humi.geometry import (
    angular_velocity,
    interpolate_poses,
    pose_compose,
    quat_between,
    quat_conjugate,
    quat_make_continuous,
    quat_multiply,
    quat_rotate,
    quat_slerp,
    so3_exp,
)
from humi.process.gripper_layout import PRESETS
from humi.robot import KEYPOINT_NAMES
from humi.synthetic.config import SampleConfig
from humi.synthetic.gpmf_writer import GoProFileInfo, write_gopro_mp4
from humi.synthetic.render import TagScene, render_gripper_video

GRIPPER_IDS = dict(PRESETS["umi"].grippers)
"""The sample's grippers: the ``umi`` layout (:mod:`humi.process.gripper_layout`)."""

CAMERAS = {
    "left_gripper": {"serial": "C3441325107001", "gps": True, "clock_error": 39.0},
    "right_gripper": {"serial": "C3441325107002", "gps": False, "clock_error": -12.0},
}
"""The two GoPros: serial, whether they have a GPS fix, how far their clocks are off (s)."""

GRAVITY = 9.81

# Where each tracker sits on its body part: (position, wxyz) of the keypoint frame in the
# tracker frame, as `humi calibrate` records them (the gripper one is the default mount of
# humi.capture.calibration, turned a little so the rotation part is exercised too).
TRACKER_TO_KEYPOINT = {
    "pelvis": ((-0.10, 0.0, -0.02), (1.0, 0.0, 0.0, 0.0)),
    "left_foot": ((-0.05, 0.0, -0.07), (1.0, 0.0, 0.0, 0.0)),
    "right_foot": ((-0.05, 0.0, -0.07), (1.0, 0.0, 0.0, 0.0)),
    "left_gripper": ((0.0, -0.06, -0.2), tuple(so3_exp([0.0, 0.25, 0.0]))),
    "right_gripper": ((0.0, 0.06, -0.2), tuple(so3_exp([0.0, 0.25, 0.0]))),
}
SAMPLE_MOUNTS = CalibrationConfig(
    foot_tracker_height=-TRACKER_TO_KEYPOINT["left_foot"][0][2],
    waist_to_pelvis=TRACKER_TO_KEYPOINT["pelvis"][0],
    foot_to_sole=(TRACKER_TO_KEYPOINT["left_foot"][0][0], 0.0, 0.0),
    gripper_tcp_in_tracker={r: TRACKER_TO_KEYPOINT[r] for r in ("left_gripper", "right_gripper")})
"""The rig's mounts as its owner would measure them (``mounts.json`` in the session): what
``humi calibrate`` needs besides the standing pose."""
CAMERA_TO_TRACKER = {
    "left_gripper": tuple(so3_exp([0.2, -1.0, 0.4])),
    "right_gripper": tuple(so3_exp([-0.3, 0.9, 2.2])),
}
"""wxyz R with omega_tracker = R omega_camera (the convention of humi.process.sync)."""


def _wobble(times: np.ndarray, rng: np.random.Generator, amplitude_deg: float) -> np.ndarray:
    """(N, 4) a smooth wrist wobble: a few sinusoids per axis, 0.2 to 1.6 Hz."""
    rotvec = np.zeros((len(times), 3))
    for axis in range(3):
        for _ in range(4):
            freq, phase = rng.uniform(0.2, 1.6), rng.uniform(0, 2 * np.pi)
            rotvec[:, axis] += np.radians(amplitude_deg) / 4 * np.sin(
                2 * np.pi * freq * times + phase)
    return so3_exp(rotvec)


class _Performance:
    """The demonstrator's keypoint poses at any tracker time (the whole session)."""

    def __init__(self, clip: BVHSource, config: SampleConfig, rng: np.random.Generator):
        self.body = clip.targets()
        self.config = config
        self.length = float(self.body.time[-1] - self.body.time[0])
        pelvis = KEYPOINT_NAMES.index("pelvis")
        step = self.body.pos[-1, pelvis] - self.body.pos[0, pelvis]
        self.advance = np.array([step[0], step[1], 0.0])
        self.period = self.length + config.pause
        self.start = config.recording_lead + config.lead + 0.5
        """Time of the first pass from the recording's start (relative clock)."""
        self.duration = (self.start + config.episodes * self.period + config.tail + 0.5
                         + config.recording_tail)
        self.wobble_seed = int(rng.integers(1 << 30))
        self.stance_end = config.recording_lead / 2
        self.stance = _calibration_stance(self.body.pos[0], self.body.quat[0],
                                          clip.calibration.standing_pelvis_height)

    def pass_span(self, k: int) -> tuple[float, float]:
        s = self.start + k * self.period
        return s, s + self.length

    def poses(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 5, 3) positions and (N, 5, 4) orientations of the keypoint frames.

        First the calibration stance (:func:`_calibration_stance`) until ``stance_end``, then
        a smooth blend into the first pass's first frame; in a pause: a smooth blend from the
        pass's last frame into the next pass's first one (no jump for the IMU to feel).
        """
        k = np.clip(np.floor((times - self.start) / self.period), 0,
                    self.config.episodes - 1).astype(int)
        phase = times - self.start - k * self.period
        pos, quat = self._clip_at(k, np.clip(phase, 0.0, self.length))
        blend = (phase > self.length) & (k < self.config.episodes - 1)
        if blend.any():
            u = np.clip((phase[blend] - self.length) / self.config.pause, 0.0, 1.0)
            u = u * u * (3 - 2 * u)
            p1, q1 = self._clip_at(k[blend] + 1, np.zeros(int(blend.sum())))
            pos[blend] = (1 - u)[:, None, None] * pos[blend] + u[:, None, None] * p1
            quat[blend] = quat_slerp(quat[blend], q1, np.repeat(u[:, None], 5, axis=1))
        # Standing still to calibrate, the grippers held still too; then into the walk.
        u = np.clip((times - self.stance_end) / (self.start - self.stance_end), 0.0, 1.0)
        u = u * u * (3 - 2 * u)
        before = u < 1.0
        if before.any():
            n, ub = int(before.sum()), u[before]
            sp, sq = (np.broadcast_to(x, (n, *x.shape)) for x in self.stance)
            pos[before] = (1 - ub)[:, None, None] * sp + ub[:, None, None] * pos[before]
            quat[before] = quat_slerp(sq, quat[before], np.repeat(ub[:, None], 5, axis=1))
        rng = np.random.default_rng(self.wobble_seed)
        still = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (len(times), 4))
        for role in GRIPPER_IDS:
            j = KEYPOINT_NAMES.index(role)
            wobble = quat_slerp(still, _wobble(times, rng, self.config.wobble_deg), u)
            quat[:, j] = quat_multiply(quat[:, j], wobble)
        return pos, quat

    def _clip_at(self, k: np.ndarray, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        clip_t = self.body.time[0] + phase
        pos = np.empty((len(phase), 5, 3))
        quat = np.empty((len(phase), 5, 4))
        for j in range(5):
            p, q, _ = interpolate_poses(self.body.time, self.body.pos[:, j],
                                        self.body.quat[:, j], self.body.valid[:, j], clip_t,
                                        max_gap=np.inf)
            pos[:, j], quat[:, j] = p + k[:, None] * self.advance, q
        return pos, quat


def _calibration_stance(pos: np.ndarray, quat: np.ndarray, standing_pelvis_height: float
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The pose a demonstrator calibrates in, made from the clip's first frame: upright at the
    performer's standing pelvis height, the feet side by side 0.22 m apart under the hips,
    flat on the floor and facing the pelvis's heading; the grippers held as in that frame (in
    front of the body)."""
    pelvis, left, right = (KEYPOINT_NAMES.index(r) for r in ("pelvis", "left_foot",
                                                                "right_foot"))
    forward = quat_rotate(quat[pelvis], [1.0, 0.0, 0.0])
    forward[2] = 0.0
    heading = quat_between([1.0, 0.0, 0.0], forward)
    lateral = quat_rotate(heading, [0.0, 1.0, 0.0])
    out_pos, out_quat = np.array(pos, float), np.array(quat, float)
    out_quat[pelvis] = heading
    out_pos[pelvis, 2] = standing_pelvis_height
    for k, side in ((left, 1.0), (right, -1.0)):
        out_pos[k] = pos[pelvis] + side * 0.11 * lateral
        out_pos[k, 2] = 0.0  # soles on the floor
        out_quat[k] = heading
    return out_pos, out_quat


def _tracker_poses(role: str, pos: np.ndarray, quat: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Tracker poses whose calibrated keypoint pose is (pos, quat): T_tracker = T_kp T_off^-1."""
    offset_pos, offset_quat = (np.asarray(x, dtype=float) for x in TRACKER_TO_KEYPOINT[role])
    inv_q = quat_conjugate(offset_quat)
    return pose_compose(pos, quat, -quat_rotate(inv_q, offset_pos), inv_q)


def _local_clock(unix: float, config: SampleConfig, error: float) -> tuple[str, str]:
    """(date-time ISO with a ``Z`` as GoPro writes it, time of day) of a camera's local clock."""
    from datetime import UTC, datetime

    local = datetime.fromtimestamp(unix + 3600.0 * config.camera_utc_offset_hours + error, UTC)
    return local.strftime("%Y-%m-%dT%H:%M:%S.%fZ"), local.strftime("%H:%M:%S")


def _write_clip(card: Path, names: list[str], widths: np.ndarray, gyro: np.ndarray,
                accl: np.ndarray, start_unix: float, role: str, config: SampleConfig,
                rng: np.random.Generator, tmp: Path) -> None:
    """One GoPro recording (one or two chapter files) onto a card folder."""
    camera = CAMERAS[role]
    frames = len(widths)
    bounds = [0, frames]
    if len(names) == 2:  # a chapter cut on a frame whose time is a whole number of samples
        bounds = [0, frames // 2 // 3 * 3, frames]
    card.mkdir(parents=True, exist_ok=True)
    for c, name in enumerate(names):
        a, b = bounds[c], bounds[c + 1]
        t0 = a / config.fps
        g0, g1 = round(t0 * config.gyro_rate), round(b / config.fps * config.gyro_rate)
        created, _ = _local_clock(start_unix + b / config.fps, config, camera["clock_error"])
        _, day = _local_clock(start_unix + t0, config, camera["clock_error"])
        frame_of_second = int((start_unix + t0 + camera["clock_error"]) % 1.0 * config.fps)
        info = GoProFileInfo(
            serial=camera["serial"], creation_time=created,
            timecode=f"{day}:{frame_of_second:02d}",
            gps_start_utc=start_unix + t0 + 0.4 if camera["gps"] else None)
        render_gripper_video(tmp / name, config.closed_separation + widths[a:b], fps=config.fps,
                             resolution=config.resolution,
                             scene=TagScene(gripper_id=GRIPPER_IDS[role]),
                             seed=int(rng.integers(1 << 30)), crf=config.crf,
                             texture_noise=config.texture_noise, bitrate=config.bitrate)
        write_gopro_mp4(tmp / name, card / name, gyro[g0:g1], config.gyro_rate, accl[g0:g1],
                        config.gyro_rate, device=info.model, info=info)
        (tmp / name).unlink()


def build_sample_session(out: str | Path, bvh: str | Path,
                         config: SampleConfig | None = None) -> dict:
    """Write the session to ``out``; return the ground truth (offsets, mounts, widths)."""
    from humi.process.add_videos import add_videos

    config = config or SampleConfig()
    out = Path(out)
    if out.exists():
        raise InputError(f"{out}: exists; choose a new path")
    rng = np.random.default_rng(config.seed)
    clip = BVHSource(Path(bvh))
    act = _Performance(clip, config, rng)
    t0 = config.clock_start
    writer = SessionWriter(out, source=f"synthetic sample from {Path(bvh).name}")
    # Trackers: 90 Hz with jitter on exact timestamps, position and orientation noise.
    clock = np.arange(0.0, act.duration, 1.0 / config.tracker_rate)
    clock = np.sort(clock + rng.uniform(-1e-3, 1e-3, len(clock)))
    pos, quat = act.poses(clock)
    for j, role in enumerate(KEYPOINT_NAMES):
        tp, tq = _tracker_poses(role, pos[:, j], quat[:, j])
        tp = tp + rng.normal(0, 5e-4, tp.shape)
        tq = quat_multiply(tq, so3_exp(rng.normal(0, 2e-4, (len(clock), 3))))
        for i, t in enumerate(clock):
            writer.add(role, t0 + float(t), tp[i], tq[i], True)
    truth: dict = {"config": asdict(config), "recordings": {},
                   "camera_to_tracker": {r: list(q) for r, q in CAMERA_TO_TRACKER.items()}}
    tmp = out.parent / f".{out.name}-render"
    shutil.rmtree(tmp, ignore_errors=True)
    cards = {role: tmp / "cards" / role / "DCIM" / "100GOPRO" for role in GRIPPER_IDS}
    for k in range(config.episodes):
        first, last = act.pass_span(k)
        writer.start_episode(t0 + first + config.mark_inset, f"{config.prompt} {k + 1}")
        writer.stop_episode(t0 + last - config.mark_inset)
        writer.mark_last(True)
        for role in GRIPPER_IDS:
            number = f"{k + 1:04d}"
            names = [f"GX01{number}.MP4"]
            if k + 1 == config.chapter_episode:
                names.append(f"GX02{number}.MP4")
            offset = first - config.lead + float(rng.uniform(-0.2, 0.2))
            duration = config.lead + (last - first) + config.tail
            frames = int(duration * config.fps)
            frame_t = np.arange(frames) / config.fps
            widths = 0.025 * (1 - np.cos(2 * np.pi * frame_t / rng.uniform(2.5, 4.0)
                                         + rng.uniform(0, 2 * np.pi)))
            gyro, accl = _camera_imu(act, role, offset, duration, config.gyro_rate, rng)
            _write_clip(cards[role], names, widths, gyro, accl, t0 + offset, role, config, rng,
                        tmp)
            name = f"{CAMERAS[role]['serial']}/{Path(names[0]).stem}"
            truth["recordings"][name] = {"role": role, "episode": k + 1,
                                         "offset_s": t0 + offset, "chapters": names,
                                         "width": widths.tolist()}
    writer.close()
    try:
        added = add_videos(out, [cards[role] for role in GRIPPER_IDS])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wrong = {r.name: r.role for r in added.added
             if truth["recordings"].get(r.name, {}).get("role") != r.role}
    if wrong or len(added.added) != len(truth["recordings"]):
        raise InputError(f"the sample's videos were not added as made: {wrong or added.skipped}")
    # Calibrated as a user calibrates it: `humi calibrate SESSION --mounts SESSION/mounts.json`
    # (the rig's measured mounts), on the session's own clock.
    mounts = out / "mounts.json"
    mounts.write_text(json.dumps(SAMPLE_MOUNTS.mounts(), indent=1) + "\n")
    session = Session.open(out)
    session.write_calibration(calibrate(session, CalibrationConfig().with_mounts(mounts)))
    truth["tracker_to_keypoint"] = {r: [list(p), list(q)] for r, (p, q)
                                    in TRACKER_TO_KEYPOINT.items()}
    truth["standing_pelvis_height"] = clip.calibration.standing_pelvis_height
    (out / "ground_truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    return truth


def _camera_imu(act: _Performance, role: str, offset: float, duration: float, rate: float,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """GYRO (rad/s) and ACCL (m/s^2) of the gripper's camera, in its own frame and clock.

    The camera's orientation is the tracker's times the mount (q_C = q_T R, so that
    omega_T = R omega_C); its clock reads tracker time minus ``offset``.
    """
    j = KEYPOINT_NAMES.index(role)
    video_t = np.arange(int(duration * rate)) / rate
    pos, quat = act.poses(video_t + offset)
    tp, tq = _tracker_poses(role, pos[:, j], quat[:, j])
    q_cam = quat_make_continuous(quat_multiply(tq, np.asarray(CAMERA_TO_TRACKER[role])))
    gyro = angular_velocity(q_cam, 1.0 / rate, frame="body")
    gyro += rng.normal(0, 0.004, gyro.shape) + rng.normal(0, 0.005, 3)  # noise and bias
    # Specific force: acceleration minus gravity, in the camera frame (smoothed a little,
    # since differentiating positions twice amplifies their interpolation kinks).
    kernel = np.ones(9) / 9
    smooth = np.stack([np.convolve(tp[:, i], kernel, mode="same") for i in range(3)], axis=1)
    acc = np.gradient(np.gradient(smooth, 1.0 / rate, axis=0), 1.0 / rate, axis=0)
    accl = quat_rotate(quat_conjugate(q_cam), acc + np.array([0.0, 0.0, GRAVITY]))
    accl += rng.normal(0, 0.05, accl.shape)
    return gyro, np.clip(accl, -75.0, 75.0)  # the sensor saturates (about 8 g)
