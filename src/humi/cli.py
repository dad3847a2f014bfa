"""The ``humi`` command line: one program, a subcommand per job.

Every bad input ends with one line, ``humi: error: ...``, and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from humi import __version__
from humi.errors import HumiError
from humi.highlevel import commands as highlevel_commands
from humi.lowlevel import commands as lowlevel_commands
from humi.process import commands as process_commands


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return value


def _add_retarget(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "retarget",
        help="human motion (BVH or keypoint targets) to a G1 motion file, with a feasibility "
        "report",
        description=(
            "Solve the G1 whole-body IK on the five keypoints (pelvis, grippers, feet) of a "
            "clip, unscaled except for the pelvis height, and write a low-level motion file in "
            "mjlab's format (all 30 bodies, depth-first order) with the keypoint targets. "
            "INPUT is a .bvh file (hips, hands and feet are found for the CMU cgspeed and "
            "iClone skeletons) or a keypoint .npz with time (T), keypoints (5 names), "
            "pos (T,5,3) and quat (T,5,4, wxyz): world poses of the robot frames."
        ),
        epilog="example: humi retarget walk.bvh --out walk_motion.npz --report walk.json",
    )
    p.add_argument("input", type=Path, metavar="INPUT", help=".bvh or keypoint .npz file")
    p.add_argument(
        "--out", type=Path, required=True, metavar="OUT.npz", help="motion file to write"
    )
    p.add_argument(
        "--report",
        type=Path,
        metavar="REPORT.json",
        help="write the feasibility report (residuals, collisions, limits) as JSON",
    )
    p.add_argument(
        "--fps",
        type=_positive_float,
        default=50.0,
        help="output rate in Hz (default 50, the low-level controller's rate)",
    )
    p.add_argument(
        "--mode",
        choices=("batch", "streaming"),
        default="batch",
        help="batch: every frame iterated to tolerance (default); "
        "streaming: the live preview's fixed budget",
    )
    p.add_argument(
        "--pelvis-scale",
        type=_positive_float,
        default=None,
        help="pelvis height scale (default: robot over demonstrator standing "
        "pelvis height for BVH, 1 for keypoint files)",
    )
    p.add_argument(
        "--hand-to-tcp",
        type=float,
        default=None,
        metavar="M",
        help="BVH only: wrist joint to gripper TCP distance in metres (default 0.18)",
    )
    p.add_argument(
        "--no-collision",
        action="store_true",
        help="drop the self-collision limit (faster, may self-intersect)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=_run_retarget)


def _run_retarget(args: argparse.Namespace) -> int:
    from humi.retarget import RetargetConfig, format_summary, retarget, write_report

    config = RetargetConfig(fps=args.fps, mode=args.mode, pelvis_height_scale=args.pelvis_scale)
    config.ik.collision.enabled = not args.no_collision
    if args.hand_to_tcp is not None:
        config.mocap.hand_to_tcp = args.hand_to_tcp
    if args.out.suffix != ".npz":
        raise HumiError(f"--out must name a .npz file, got {args.out}")
    result = retarget(args.input, config, progress=not args.quiet and sys.stderr.isatty())
    result.motion.save(args.out)
    if args.report:
        write_report(result.report, args.report)
    if not args.quiet:
        print(format_summary(result.report))
        print(f"wrote {args.out}" + (f" and {args.report}" if args.report else ""))
    return 0


def _add_telemetry(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "telemetry",
        help="GoPro gyro and accelerometer (GPMF) of a video, on the video's clock",
        description="Read the GPMF telemetry track of a GoPro MP4 (or a raw GPMF payload): "
        "GYRO (rad/s) and ACCL (m/s^2) in humi's camera frame (x right/left, y forward/back, "
        "z up/down) with per-sample times on the video's presentation clock, and the video "
        "frame times.",
    )
    p.add_argument("video", type=Path, metavar="VIDEO")
    p.add_argument("--out", type=Path, required=True, metavar="IMU.npz")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=_run_telemetry)


def _run_telemetry(args: argparse.Namespace) -> int:
    import json

    from humi.process.telemetry import read_telemetry

    tel = read_telemetry(args.video)
    tel.save(args.out)
    summary = {
        "camera": tel.camera,
        "gyro_samples": len(tel.gyro.time),
        "gyro_rate_hz": tel.gyro.rate,
        "gyro_axis_order": tel.gyro.axis_order,
        "accl_samples": 0 if tel.accl is None else len(tel.accl.time),
        "video_frames": 0 if tel.frame_times is None else len(tel.frame_times),
        "video_duration_s": tel.duration,
        "warnings": list(tel.warnings),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{args.video}: {tel.camera}, {summary['gyro_samples']} GYRO samples at "
              f"{tel.gyro.rate:.1f} Hz, {summary['video_frames']} video frames; wrote {args.out}")
        for warning in tel.warnings:
            print(f"warning: {warning}")
    return 0


def _add_sync(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sync",
        help="map a gripper video's clock to the tracker clock from its gyro",
        description="Cross-correlate the GoPro gyro's angular speed with the gripper tracker's "
        "for a coarse offset, refine it on the angular-velocity vectors with the "
        "camera-to-tracker rotation, and estimate clock drift on long recordings. "
        "tracker time = video time + offset + drift * video time.",
    )
    p.add_argument("--video", type=Path, required=True, help="GoPro MP4 (or a telemetry .npz "
                   "written by `humi telemetry`)")
    p.add_argument("--trackers", type=Path, required=True, metavar="TRACKERS",
                   help="a recorded session directory (its --role stream is used) or a "
                   "single-tracker .npz with time (N), quat (N,4 wxyz), valid (N)")
    p.add_argument("--role", default="right_gripper",
                   help="which gripper tracker the camera rides on (default right_gripper)")
    p.add_argument("--max-offset", type=_positive_float, default=60.0,
                   help="search window in seconds (default 60)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", type=Path, metavar="SYNC.png",
                   help="write both speeds aligned and the correlation curve")
    p.set_defaults(func=_run_sync)


def _load_tracker(path: Path, role: str):
    import numpy as np

    if path.is_dir():
        from humi.capture.session import Session

        session = Session.open(path)
        if role not in session.streams:
            raise HumiError(f"{path}: no {role} stream (roles: {sorted(session.streams)})")
        stream = session.streams[role]
        return stream.time, stream.quat, stream.valid
    from humi.io import load_npz

    data = load_npz(path, ("time", "quat"), "tracker stream")
    time, quat = data["time"].astype(float), data["quat"].astype(float)
    valid = data["valid"].astype(bool) if "valid" in data else np.ones(len(time), bool)
    if quat.shape != (len(time), 4) or valid.shape != (len(time),):
        raise HumiError(f"{path}: quat must be (N, 4) and valid (N,) for time (N,)")
    return time, quat, valid


def _run_sync(args: argparse.Namespace) -> int:
    import json

    from humi.process.sync import SyncConfig, synchronize
    from humi.process.telemetry import Telemetry, read_telemetry

    tel = (Telemetry.load(args.video) if args.video.suffix == ".npz"
           else read_telemetry(args.video))
    time, quat, valid = _load_tracker(args.trackers, args.role)
    result = synchronize(tel.gyro.time, tel.gyro.data, time, quat, valid,
                         SyncConfig(max_offset=args.max_offset))
    if args.plot:
        from humi.process.plots import plot_sync

        plot_sync(args.plot, result, tel.gyro.time, tel.gyro.data, time, quat, valid,
                  title=f"{args.video.name} vs {args.role}: offset {result.offset_s:+.4f} s, "
                  f"drift {result.drift_ppm:+.1f} ppm, confidence {result.confidence:.2f}")
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"tracker time = video time {result.offset_s:+.4f} s "
              f"{result.drift_ppm:+.1f} ppm; confidence {result.confidence:.2f}; "
              f"camera-to-tracker rotation (wxyz) "
              f"{[round(x, 4) for x in summary['camera_to_tracker_quat']]}")
    return 0


def _add_gripper(sub: argparse._SubParsersAction) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("video", type=Path, metavar="VIDEO")
    common.add_argument("--intrinsics", type=Path, default=None, metavar="JSON",
                        help="UMI fisheye intrinsics JSON (default: UMI's GoPro 2.7k Max Lens "
                        "Mod file, scaled to the video)")
    common.add_argument("--aruco-config", type=Path, default=None, metavar="YAML",
                        help="UMI ArUco config (default: UMI's, DICT_4X4_50, 16 mm finger tags)")
    common.add_argument("--gripper-id", type=int, default=0, metavar="N",
                        help="gripper N has finger tags 6N (left) and 6N+1 (right); default 0")
    common.add_argument("--workers", type=int, default=0,
                        help="decode/detect processes (default: all cores)")
    p = sub.add_parser(
        "gripper-width", parents=[common],
        help="gripper width per video frame from the ArUco finger tags",
        description="Detect the two finger tags in every frame (region of interest tracked "
        "frame to frame, decoding in parallel), pose them through the fisheye model, keep tags "
        "within the depth gate, and write time (video clock), width (m) and valid per frame. "
        "Short gaps are interpolated and flagged; long gaps stay invalid.",
    )
    p.add_argument("--out", type=Path, required=True, metavar="WIDTH.npz")
    p.add_argument("--calibration", type=Path, default=None, metavar="JSON",
                   help="from `humi gripper-calibrate`; without it widths are the raw tag "
                   "separation")
    p.add_argument("--json", action="store_true",
                   help="print valid fraction and frames per second as JSON")
    p.add_argument("--plot", type=Path, metavar="WIDTH.png")
    p.set_defaults(func=_run_gripper_width)
    c = sub.add_parser(
        "gripper-calibrate", parents=[common],
        help="closed and open tag separations of one gripper, from a video that closes and "
        "fully opens it",
    )
    c.add_argument("--out", type=Path, required=True, metavar="CALIBRATION.json")
    c.add_argument("--closed-width", type=float, default=0.0,
                   help="physical width when closed, m (default 0)")
    c.add_argument("--open-width", type=float, default=None,
                   help="physical width when fully open, m (default: the measured travel)")
    c.set_defaults(func=_run_gripper_calibrate)


def _measure(args: argparse.Namespace, calibration=None):
    from humi.process.camera import ArucoConfig, FisheyeIntrinsics
    from humi.process.gripper import GripperWidthConfig, measure_gripper_widths

    intrinsics = FisheyeIntrinsics.from_umi_json(args.intrinsics) if args.intrinsics else None
    aruco = ArucoConfig.from_umi_yaml(args.aruco_config) if args.aruco_config else None
    config = GripperWidthConfig(gripper_id=args.gripper_id, workers=args.workers)
    return measure_gripper_widths(args.video, intrinsics, aruco, config, calibration,
                                  progress=sys.stderr.isatty())


def _run_gripper_width(args: argparse.Namespace) -> int:
    import json

    from humi.process.gripper import GripperCalibration

    calibration = GripperCalibration.load(args.calibration) if args.calibration else None
    if calibration is not None and calibration.gripper_id != args.gripper_id:
        raise HumiError(f"{args.calibration} is for gripper {calibration.gripper_id}, not "
                        f"{args.gripper_id}")
    widths = _measure(args, calibration)
    widths.save(args.out)
    for message in widths.messages:
        print(f"humi: warning: {message}", file=sys.stderr)
    if args.plot:
        from humi.process.plots import plot_gripper_widths

        plot_gripper_widths(args.plot, widths, title=f"{args.video.name}, gripper "
                            f"{args.gripper_id}: valid {100 * widths.valid_fraction:.1f}%")
    summary = {"frames": len(widths.time), "valid_fraction": widths.valid_fraction,
               "interpolated_frames": int(widths.interpolated.sum()),
               "frames_per_second": widths.frames_per_second}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{args.video}: {summary['frames']} frames, valid {100 * widths.valid_fraction:.1f}%"
              f" ({summary['interpolated_frames']} interpolated), "
              f"{widths.frames_per_second:.0f} frames/s; wrote {args.out}")
    return 0


def _run_gripper_calibrate(args: argparse.Namespace) -> int:
    from humi.process.gripper import calibrate_gripper

    widths = _measure(args)
    calibration = calibrate_gripper(widths, args.gripper_id, args.closed_width, args.open_width)
    calibration.save(args.out)
    print(f"gripper {args.gripper_id}: closed {1000 * calibration.closed_raw:.1f} mm, open "
          f"{1000 * calibration.open_raw:.1f} mm (tag separation); wrote {args.out}")
    return 0


def _add_capture(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser(
        "record",
        help="record a session headless from a source",
        description="Record every role of SOURCE (openvr[:MAP.json], bvh:FILE played at real "
        "time, replay:SESSION) into a new session directory, as one episode. Writes are "
        "append-only: a crash or kill -9 loses at most the last quarter second and leaves the "
        "episode marked incomplete.",
    )
    r.add_argument("--source", required=True, metavar="SRC")
    r.add_argument("--out", type=Path, required=True, metavar="SESSION")
    r.add_argument("--duration", type=_positive_float, required=True, metavar="SECONDS")
    r.add_argument("--label", default="", help="task label of the episode")
    r.set_defaults(func=_run_record)
    s = sub.add_parser("session", help="inspect a recorded session")
    ssub = s.add_subparsers(dest="session_command", metavar="COMMAND")
    info = ssub.add_parser("info", help="samples, rates, validity and episodes of a session")
    info.add_argument("session", type=Path, metavar="SESSION")
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=_run_session_info)


def _add_preview(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "preview",
        help="live IK preview in the browser: the G1 following the demonstrator",
        description="Stream SOURCE through the whole-body IK and show the G1, the tracker "
        "targets (red: unreachable, grey: tracking lost) and warnings in a browser (viser). "
        "Record / stop marks episodes in the session; accept or discard the last one.",
    )
    p.add_argument("--source", required=True, metavar="SRC",
                   help="openvr[:MAP.json], bvh:FILE or replay:SESSION")
    p.add_argument("--session", type=Path, default=None, metavar="OUT",
                   help="session directory to record into (default: sessions/<time> on the "
                   "first Record)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (0.0.0.0 to reach it from another device)")
    p.add_argument("--speed", type=_positive_float, default=1.0,
                   help="replay/BVH playback speed (default real time)")
    p.set_defaults(func=_run_preview)


def _run_preview(args: argparse.Namespace) -> int:
    from humi.capture.sources import make_source
    from humi.preview import PreviewApp

    source = make_source(args.source, speed=args.speed)
    app = PreviewApp(source, args.session, port=args.port, host=args.host,
                     source_name=args.source)
    print(f"humi preview: open {app.url}", flush=True)
    app.serve_until_interrupted()
    return 0


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="tracker-to-frame offsets, floor and standing height from a session's standing "
        "pose",
        description="Find the calmest second of SESSION (or --standing), where the "
        "demonstrator stands upright with the feet apart, and derive the floor height, the "
        "waist-to-pelvis and foot-to-sole offsets, the standing pelvis height and the "
        "pelvis-height scale; check which tracker is on which limb; store it all in "
        "session.json.",
    )
    p.add_argument("session", type=Path, metavar="SESSION")
    p.add_argument("--standing", default=None, metavar="START:END",
                   help="seconds from the start of the session where the demonstrator stands "
                   "still (default: the calmest second)")
    p.add_argument("--foot-tracker-height", type=float, default=0.07,
                   help="foot tracker height above the sole, m (default 0.07)")
    p.add_argument("--floor-height", type=float, default=None,
                   help="floor height on the tracker clock's z axis, if known (else from "
                   "the feet)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_run_calibrate)


def _run_calibrate(args: argparse.Namespace) -> int:
    import json

    from humi.capture.calibration import CalibrationConfig, calibrate
    from humi.capture.session import Session

    standing = None
    if args.standing:
        try:
            a, b = (float(x) for x in args.standing.split(":"))
        except ValueError:
            raise HumiError(
                f"--standing must be START:END in seconds, got {args.standing!r}") from None
        standing = (a, b)
    session = Session.open(args.session)
    first = session.streams["pelvis"].time[0] if len(session.streams["pelvis"].time) else 0.0
    if standing is not None:
        standing = (first + standing[0], first + standing[1])
    calibration = calibrate(session, CalibrationConfig(
        foot_tracker_height=args.foot_tracker_height, floor_height=args.floor_height,
        standing=standing))
    meta = dict(session.meta)
    meta["calibration"] = calibration.to_dict()
    tmp = args.session / "session.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2) + "\n")
    tmp.replace(args.session / "session.json")
    if args.json:
        print(json.dumps(calibration.to_dict(), indent=2))
    else:
        lo, hi = (t - first for t in calibration.standing_window)
        print(f"standing pose {lo:.2f}-{hi:.2f} s into the session: "
              f"floor {calibration.floor_height:+.3f} m, "
              f"standing pelvis height {calibration.standing_pelvis_height:.3f} m, pelvis "
              f"scale {calibration.pelvis_height_scale:.3f}; written to "
              f"{args.session / 'session.json'}")
    return 0


def _run_record(args: argparse.Namespace) -> int:
    import time

    from humi.capture.session import SessionWriter
    from humi.capture.sources import make_source

    source = make_source(args.source)
    writer = SessionWriter(args.out, source=args.source,
                           serial_to_role=getattr(source, "serial_to_role", None))
    end = None
    try:
        for frame in source.frames():
            if end is None:
                writer.start_episode(frame.time, args.label)
                end = time.monotonic() + args.duration
            writer.add_frame(frame.time, frame.pos, frame.quat, frame.valid)
            if time.monotonic() >= end:
                writer.stop_episode(frame.time)
                break
    finally:
        writer.close()
        source.close()
    print(f"recorded {args.duration:g} s from {args.source} into {args.out}")
    return 0


def _run_session_info(args: argparse.Namespace) -> int:
    import json

    from humi.capture.session import Session

    info = Session.open(args.session).info()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"{info['path']} ({info['source']}, created {info['created']})")
    for role, r in info["roles"].items():
        print(f"  {role:<14} {r['samples']:>7} samples {r['rate_hz']:7.1f} Hz "
              f"{100 * r['valid_fraction']:6.1f}% valid {r['duration_s']:8.2f} s")
    for e in info["episodes"]:
        state = "complete" if e["complete"] else "INCOMPLETE"
        verdict = {True: "accepted", False: "discarded", None: "undecided"}[e["accepted"]]
        print(f"  episode {e['episode']}: {state}, {verdict}, label {e['label']!r}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="humi",
        description="HuMI: teach a Unitree G1 whole-body manipulation from robot-free human "
        "demonstrations (capture, process, learn, deploy).",
    )
    parser.add_argument("--version", action="version", version=f"humi {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_retarget(sub)
    _add_telemetry(sub)
    _add_sync(sub)
    _add_gripper(sub)
    process_commands.add_commands(sub)
    _add_capture(sub)
    _add_preview(sub)
    _add_calibrate(sub)
    train = sub.add_parser("train", help="train a policy (highlevel, lowlevel)")
    train_sub = train.add_subparsers(dest="train_command", metavar="POLICY")
    highlevel_commands.add_train(train_sub)
    lowlevel_commands.add_train(train_sub)
    evaluate = sub.add_parser("eval", help="evaluate a trained policy (highlevel, lowlevel)")
    eval_sub = evaluate.add_subparsers(dest="eval_command", metavar="POLICY")
    highlevel_commands.add_eval(eval_sub)
    lowlevel_commands.add_eval(eval_sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except HumiError as exc:
        print(f"humi: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("humi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
