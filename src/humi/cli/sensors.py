"""The sensor subcommands: ``humi telemetry``, ``humi sync``, ``humi gripper-width``,
``humi gripper-calibrate``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import add_force, output_file
from humi.errors import ConfigError, InputError
from humi.parsers import positive_float, utc_offset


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
    add_force(p)
    p.set_defaults(func=_run_telemetry)


def _run_telemetry(args: argparse.Namespace) -> int:
    import json

    from humi.process.telemetry import read_telemetry

    output_file(args.out, args.video, force=args.force)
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
    p.add_argument("--max-offset", type=positive_float, default=None,
                   help="bound the search to this many seconds around the video's start by "
                   "its metadata (GPS, else the camera clock); default: the tracker "
                   "recording's whole span")
    add_camera_utc_offset(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", type=Path, metavar="SYNC.png",
                   help="write both speeds aligned and the correlation curve")
    add_force(p)
    p.set_defaults(func=_run_sync)


def _load_tracker(path: Path, role: str):
    import numpy as np

    if path.is_dir():
        from humi.capture.session import Session

        session = Session.open(path)
        if role not in session.streams:
            raise InputError(f"{path}: no {role} stream (roles: {sorted(session.streams)})")
        stream = session.streams[role]
        return stream.time, stream.quat, stream.valid
    from humi.io import load_npz

    data = load_npz(path, ("time", "quat"), "tracker stream")
    time, quat = data["time"].astype(float), data["quat"].astype(float)
    valid = data["valid"].astype(bool) if "valid" in data else np.ones(len(time), bool)
    if quat.shape != (len(time), 4) or valid.shape != (len(time),):
        raise InputError(f"{path}: quat must be (N, 4) and valid (N,) for time (N,)")
    return time, quat, valid


def _run_sync(args: argparse.Namespace) -> int:
    import json

    from humi.process.clock_prior import video_prior
    from humi.process.sync import SyncConfig, synchronize
    from humi.process.telemetry import Telemetry, read_telemetry

    if args.plot is not None:
        output_file(args.plot, args.video, args.trackers, force=args.force)
    tel = (Telemetry.load(args.video) if args.video.suffix == ".npz"
           else read_telemetry(args.video))
    time, quat, valid = _load_tracker(args.trackers, args.role)
    prior = video_prior(args.video, tel.gps_start_utc, args.camera_utc_offset)
    if args.max_offset is not None and prior is None and abs(float(time[0])) > 1e8:
        raise ConfigError(f"--max-offset needs the video's start time, and {args.video.name} "
                        "has neither GPS time nor a timecode; leave --max-offset out")
    result = synchronize(tel.gyro.time, tel.gyro.data, time, quat, valid,
                         SyncConfig(max_offset=args.max_offset), prior)
    if args.plot:
        from humi.process.plots import plot_sync

        plot_sync(args.plot, result, tel.gyro.time, tel.gyro.data, time, quat, valid,
                  title=f"{args.video.name} vs {args.role}: offset {result.offset_s:+.4f} s, "
                  f"drift {result.drift_ppm:+.1f} ppm, confidence {result.confidence:.2f}")
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        from humi.process.sync import format_time

        print(f"tracker time = video time {result.offset_s:+.4f} s "
              f"{result.drift_ppm:+.1f} ppm (video starts {format_time(result.offset_s)}); "
              f"confidence {result.confidence:.2f}; "
              f"camera-to-tracker rotation (wxyz) "
              f"{[round(x, 4) for x in summary['camera_to_tracker_quat']]}")
        if result.note:
            print(f"note: {result.note}")
    return 0


def add_camera_utc_offset(p: argparse.ArgumentParser,
                          use: str = "to read its timecode as a time; used only to rank sync "
                          "candidates when the camera had no GPS fix (default: zone unknown, "
                          "the prior only tells the day)") -> None:
    """The one ``--camera-utc-offset`` option (checked by :func:`humi.parsers.utc_offset`);
    ``use``: what the command does with it, for the help."""
    p.add_argument("--camera-utc-offset", default=None, metavar="±HH:MM|ZONE",
                   type=utc_offset,
                   help=f"the GoPro clock's UTC offset (e.g. +01:00 or Europe/Zurich), {use}")


WIDTH_OPTIONS = ("gripper_id", "workers")
"""GripperWidthConfig's fields the gripper commands offer."""


def _add_gripper(sub: argparse._SubParsersAction) -> None:
    from humi.process.gripper_width import GripperCalibration, GripperWidthConfig

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("video", type=Path, metavar="VIDEO")
    common.add_argument("--intrinsics", type=Path, default=None, metavar="JSON",
                        help="UMI fisheye intrinsics JSON (default: UMI's GoPro 2.7k Max Lens "
                        "Mod file, scaled to the video)")
    common.add_argument("--aruco-config", type=Path, default=None, metavar="YAML",
                        help="UMI ArUco config (default: UMI's, DICT_4X4_50, 16 mm finger tags)")
    add_config_arguments(common, GripperWidthConfig, only=WIDTH_OPTIONS,
                         metavars={"gripper_id": "N", "workers": "N"})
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
    add_force(p)
    p.set_defaults(func=_run_gripper_width)
    c = sub.add_parser(
        "gripper-calibrate", parents=[common],
        help="closed and open tag separations of one gripper, from a video that closes and "
        "fully opens it",
    )
    c.add_argument("--out", type=Path, required=True, metavar="CALIBRATION.json")
    add_config_arguments(c, GripperCalibration, only=("closed_width", "open_width"),
                         metavars={"closed_width": "M", "open_width": "M"})
    add_force(c)
    c.set_defaults(func=_run_gripper_calibrate)


def _measure(args: argparse.Namespace, calibration=None):
    from humi.camera import ArucoConfig, FisheyeIntrinsics
    from humi.process.gripper_width import GripperWidthConfig, measure_gripper_widths

    intrinsics = FisheyeIntrinsics.from_umi_json(args.intrinsics) if args.intrinsics else None
    aruco = ArucoConfig.from_umi_yaml(args.aruco_config) if args.aruco_config else None
    config = config_from_args(GripperWidthConfig, args, only=WIDTH_OPTIONS)
    return measure_gripper_widths(args.video, intrinsics, aruco, config, calibration,
                                  progress=sys.stderr.isatty())


def _run_gripper_width(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from humi.process.gripper_width import GripperCalibration

    output_file(args.out, args.video, args.calibration, force=args.force)
    if args.plot is not None:
        output_file(args.plot, args.video, args.calibration, args.out, force=args.force)
    calibration = GripperCalibration.load(args.calibration) if args.calibration else None
    if calibration is not None and calibration.gripper_id != args.gripper_id:
        raise InputError(f"{args.calibration} is for gripper {calibration.gripper_id}, not "
                        f"{args.gripper_id}")
    widths = _measure(args, calibration)
    if not np.isfinite(widths.raw_width).any():  # nothing measured: say so, write nothing
        raise InputError(f"{args.video}: {widths.messages[0]}")
    if args.plot:  # first: a plot that cannot be written leaves no widths behind either
        from humi.process.plots import plot_gripper_widths

        plot_gripper_widths(args.plot, widths, title=f"{args.video.name}, gripper "
                            f"{args.gripper_id}: valid {100 * widths.valid_fraction:.1f}%")
    try:
        widths.save(args.out)
    except BaseException:
        if args.plot:
            Path(args.plot).unlink(missing_ok=True)
        raise
    for message in widths.messages:
        print(f"humi: warning: {message}", file=sys.stderr)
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
    from humi.process.gripper_width import calibrate_gripper

    output_file(args.out, args.video, force=args.force)
    widths = _measure(args)
    calibration = calibrate_gripper(widths, args.gripper_id, args.closed_width, args.open_width)
    calibration.save(args.out)
    print(f"gripper {args.gripper_id}: closed {1000 * calibration.closed_raw:.1f} mm, open "
          f"{1000 * calibration.open_raw:.1f} mm (tag separation); wrote {args.out}")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    _add_telemetry(sub)
    _add_sync(sub)
    _add_gripper(sub)
