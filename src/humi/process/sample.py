"""A synthetic but physically consistent recorded session, with its ground truth.

For the processing pipeline's end-to-end test and the bundled sample: two gripper "GoPro"
videos that carry the **real GPMF track** of a GoPro recording (so telemetry and sync run on
real gyro data) next to rendered finger tags of known width, and the five tracker streams of
a session: the grippers' orientations follow the camera gyro through known mounts on the
tracker clock (known offsets), their positions and the body's come from a real mocap clip.

Both cameras share the one real gyro (each with its own mount and clock offset); the tracker
streams are on a 90 Hz clock with jitter and noise like real Vive data.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from humi.capture.mocap import BVHSource
from humi.capture.session import SessionWriter
from humi.errors import HumiError
from humi.geometry import quat_conjugate, quat_multiply, so3_exp
from humi.process.render import TagScene, render_gripper_video
from humi.process.simulate import simulate_tracker
from humi.process.telemetry import read_telemetry
from humi.robot import KEYPOINT_NAMES, default_robot

VIDEO_ROLES = {"left_gripper.mp4": "left_gripper", "right_gripper.mp4": "right_gripper"}
GRIPPER_IDS = {"left_gripper": 0, "right_gripper": 1}
"""UMI numbers its grippers; humi's convention: the left gripper is 0, the right one 1."""


def remux_with_gpmf(video: Path, gopro: Path, out: Path) -> None:
    """``video``'s picture stream with ``gopro``'s GPMF ("GoPro MET") track, one MP4.

    Packets are muxed interleaved in dts order: writing all video packets first and the data
    packets after leaves GPMF payloads the parser cannot read.
    """
    import av

    with av.open(str(gopro)) as src, av.open(str(video)) as pictures, \
            av.open(str(out), "w", format="mov") as dst:
        met = [s for s in src.streams if s.type == "data"
               and "GoPro MET" in s.metadata.get("handler_name", "")]
        if not met:
            raise HumiError(f"{gopro}: no GoPro MET track to copy")
        video_out = dst.add_stream_from_template(pictures.streams.video[0])
        data_out = dst.add_stream_from_template(met[0])
        packets = [(float(p.dts * p.time_base), 0, p)
                   for p in pictures.demux(pictures.streams.video[0]) if p.dts is not None]
        packets += [(float(p.dts * p.time_base), 1, p)
                    for p in src.demux(met[0]) if p.dts is not None]
        for _, kind, packet in sorted(packets, key=lambda x: (x[0], x[1])):
            packet.stream = video_out if kind == 0 else data_out
            dst.mux(packet)


def build_sample_session(out: str | Path, gopro: str | Path, bvh: str | Path,
                         resolution: tuple[int, int] = (672, 504), seed: int = 0) -> dict:
    """Write the session to ``out``; return the ground truth (offsets, mounts, widths)."""
    out = Path(out)
    if out.exists():
        raise HumiError(f"{out}: exists; choose a new path")
    rng = np.random.default_rng(seed)
    telemetry = read_telemetry(gopro)
    gyro_t, gyro = telemetry.gyro.time, telemetry.gyro.data
    frames = len(telemetry.frame_times)
    fps = (frames - 1) / (telemetry.frame_times[-1] - telemetry.frame_times[0])
    clip = BVHSource(Path(bvh))
    body = clip.targets()
    truth: dict = {"offset_s": {}, "mount_wxyz": {}, "width": {}, "frame_times": {}}
    offsets = {"left_gripper": 1.234, "right_gripper": 1.867}
    mounts = {"left_gripper": so3_exp([0.2, -1.0, 0.4]),
              "right_gripper": so3_exp([-0.3, 0.9, 2.2])}
    writer = SessionWriter(out, source="synthetic sample")
    writer.meta["videos"] = VIDEO_ROLES
    writer.write_meta()
    tmp = out / "videos" / "render"
    tmp.mkdir()
    streams = {}
    for name, role in VIDEO_ROLES.items():
        phase = rng.uniform(0, 2 * np.pi)
        t = np.arange(frames) / fps
        widths = 0.03 + 0.025 * (1 - np.cos(2 * np.pi * t / 3.1 + phase))
        render_gripper_video(tmp / name, widths, fps=fps, resolution=resolution,
                             scene=TagScene(gripper_id=GRIPPER_IDS[role]),
                             seed=int(rng.integers(1 << 30)))
        remux_with_gpmf(tmp / name, Path(gopro), out / "videos" / name)
        streams[role] = simulate_tracker(gyro_t, gyro, mounts[role], offset=offsets[role],
                                         seed=int(rng.integers(1 << 30)))
        truth["offset_s"][role] = offsets[role]
        truth["mount_wxyz"][role] = mounts[role].tolist()
        truth["width"][role] = widths.tolist()
    shutil.rmtree(tmp)
    # Body roles on a 90 Hz clock spanning both videos; each gripper on its own simulated
    # tracker timestamps (resampling them would shift the orientations against their times).
    t0 = min(s[0][0] for s in streams.values())
    t1 = max(s[0][-1] for s in streams.values())
    clock = np.arange(t0, t1, 1.0 / 90.0)
    loop = body.time[-1] - body.time[0]

    def body_index(times: np.ndarray) -> np.ndarray:
        src = body.time[0] + np.mod(times - t0, loop)
        return np.clip(np.searchsorted(body.time, src), 0, body.num_frames - 1)

    writer.start_episode(float(clock[0] + 0.5), "sample")
    idx = body_index(clock)
    for role in ("pelvis", "left_foot", "right_foot"):
        k = KEYPOINT_NAMES.index(role)
        for i, t in enumerate(clock):
            writer.add(role, float(t), body.pos[idx[i], k], body.quat[idx[i], k], True)
    for role, (st, sq, sv) in streams.items():
        k = KEYPOINT_NAMES.index(role)
        idx = body_index(st)
        for i, t in enumerate(st):
            writer.add(role, float(t), body.pos[idx[i], k], np.nan_to_num(sq[i]), bool(sv[i]))
    # Calibration: body trackers sit on their frames; each gripper tracker's offset turns its
    # (gyro-driven) orientation into the hand's at mid-recording, so the gripper frames are
    # where the mocap hands are then and otherwise rotate as the real camera did.
    offsets = {r: ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])
               for r in ("pelvis", "left_foot", "right_foot")}
    for role, (st, sq, _) in streams.items():
        k = KEYPOINT_NAMES.index(role)
        mid = len(st) // 2
        hand = body.quat[body_index(st[mid:mid + 1])[0], k]
        offsets[role] = ([0.0, 0.0, 0.0], quat_multiply(quat_conjugate(sq[mid]), hand).tolist())
    standing = clip.calibration.standing_pelvis_height
    writer.set_calibration({
        "offsets": offsets, "floor_height": 0.0, "standing_pelvis_height": standing,
        "pelvis_height_scale": default_robot().standing_pelvis_height / standing,
        "standing_window": [float(clock[0]), float(clock[0] + 1.0)],
    })
    writer.stop_episode(float(clock[-1] - 0.5))
    writer.mark_last(True)
    writer.close()
    (out / "ground_truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    return truth
