"""The capture subcommands: ``humi record``, ``humi session info``, ``humi preview``,
``humi calibrate``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import output_dir
from humi.cli.sensors import add_camera_utc_offset
from humi.errors import ConfigError, HumiError, InputError
from humi.parsers import positive_float
from humi.preview.config import ServeConfig


def _add_capture(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser(
        "record",
        help="record a session headless from a source",
        description="Record every role of SOURCE (openvr[:MAP.json], bvh:FILE played at real "
        "time, replay:SESSION, humi-rpc:tcp://HOST:4242 for the public HuMI recorder, which "
        "then records the episode too) into a new session directory, as one episode. Writes are "
        "append-only: a crash or kill -9 loses at most the last quarter second and leaves the "
        "episode marked incomplete.",
    )
    r.add_argument("--source", required=True, metavar="SRC")
    r.add_argument("--out", type=Path, required=True, metavar="SESSION")
    r.add_argument("--duration", type=positive_float, required=True, metavar="SECONDS")
    _add_prompt_arguments(r)
    r.set_defaults(func=_run_record)
    s = sub.add_parser("session", help="inspect a recorded session, add its GoPro videos")
    ssub = s.add_subparsers(dest="session_command", metavar="COMMAND")
    info = ssub.add_parser("info", help="samples, rates, validity and episodes of a session")
    info.add_argument("session", type=Path, metavar="SESSION")
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=_run_session_info)
    add = ssub.add_parser(
        "add-videos", help="add GoPro cards' MP4s to a session (chapters joined, roles from "
        "the finger tags)",
        description="For each GoPro card folder: group the chapter files of each recording "
        "(GX01nnnn, GX02nnnn, ...), read the camera serial, find which gripper the camera "
        "rides on from the finger tags it sees (under the session's gripper layout), skip "
        "clips whose clock puts them outside the session's tracker recording, and link (or "
        "copy) the files into SESSION/videos/<serial>/. Skipped files and the reasons are "
        "printed and kept in session.json for the processing report.")
    add.add_argument("session", type=Path, metavar="SESSION")
    add.add_argument("folders", type=Path, nargs="+", metavar="DIR",
                     help="a card's folder of MP4s (e.g. DCIM/100GOPRO), or a copy of it")
    add.add_argument("--role", choices=("left_gripper", "right_gripper"), default=None,
                     help="every recording in these folders rides on this gripper (default: "
                     "found from the finger tags)")
    add.add_argument("--gripper-layout", default=None, metavar="PRESET",
                     help="which gripper id is which hand: umi (gripper 0 left, humi's "
                     "default) or humi-openhlm (gripper 0 right, the public HuMI pipeline's); "
                     "stored in the session")
    add_camera_utc_offset(add, "to tell another day's clip from this session's when the "
                          "camera had no GPS fix")
    add.add_argument("--copy", action="store_true",
                     help="copy the files even where a hard link is possible")
    add.set_defaults(func=_run_add_videos)


def _add_prompt_arguments(p: argparse.ArgumentParser) -> None:
    """``--prompt`` / ``--prompt-file`` (see :mod:`humi.capture.prompts`)."""
    p.add_argument("--prompt", default=None, metavar="TEXT",
                   help="the episodes' language prompt (the task in words)")
    p.add_argument("--prompt-file", type=Path, default=None, metavar="FILE",
                   help="one prompt a line: episode N takes line N, wrapping")


def _add_preview(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "preview",
        help="live IK preview in the browser: the G1 following the demonstrator",
        description="Stream SOURCE through the whole-body IK and show the G1, the tracker "
        "targets (red: unreachable, grey: tracking lost) and warnings in a browser (viser). "
        "Record / stop marks episodes in the session; accept or discard the last one.",
    )
    p.add_argument("--source", required=True, metavar="SRC",
                   help="openvr[:MAP.json], bvh:FILE, replay:SESSION or "
                   "humi-rpc:tcp://HOST:4242[#PRESET] (the public HuMI recorder's link; its "
                   "Record/Stop/Discard follow the page's)")
    p.add_argument("--session", type=Path, default=None, metavar="OUT",
                   help="session directory to record into (default: sessions/<time> on the "
                   "first Record)")
    add_config_arguments(p, ServeConfig, metavars={"port": "PORT", "host": "ADDRESS"})
    p.add_argument("--speed", type=positive_float, default=1.0,
                   help="replay/BVH playback speed (default real time)")
    _add_prompt_arguments(p)
    p.set_defaults(func=_run_preview)


def _run_preview(args: argparse.Namespace) -> int:
    from humi.capture.prompts import Prompts
    from humi.cli.sources import make_source
    from humi.preview.app import PreviewApp

    prompts = Prompts.from_args(args.prompt, args.prompt_file)
    source = make_source(args.source, speed=args.speed)
    app = PreviewApp(source, args.session, port=args.port, host=args.host,
                     source_name=args.source, prompts=prompts)
    print(f"humi preview: open {app.url}", flush=True)
    app.serve_until_interrupted()
    return 0


CALIBRATION_OPTIONS = ("foot_tracker_height", "floor_height")
"""CalibrationConfig's fields ``humi calibrate`` offers (--standing is given in session
seconds and converted)."""


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="tracker-to-frame offsets, floor and standing height from a session's standing "
        "pose; `humi calibrate robot`: the robot's pelvis tracker",
        description="Find the calmest second of SESSION (or --standing), where the "
        "demonstrator stands upright with the feet apart, and derive the floor height, each "
        "tracker's offset to its keypoint frame (with the rig's mounts: --mounts), the "
        "standing pelvis height and the pelvis-height scale; check which tracker is on which "
        "limb; store it all in session.json.",
    )
    p.add_argument("session", type=Path, metavar="SESSION|robot",
                   help="a recorded session folder, or the word robot (the robot-side "
                   "pelvis tracker; see its options below)")
    before = set(p._actions)
    p.add_argument("--standing", default=None, metavar="START:END",
                   help="seconds from the start of the session where the demonstrator stands "
                   "still (default: the calmest second)")
    from humi.capture.calibrate import CalibrationConfig
    from humi.cli.deploy import add_robot_calibration_arguments

    p.add_argument("--mounts", type=Path, default=None, metavar="FILE",
                   help="the rig's tracker mounts, JSON: any of foot_tracker_height, "
                   "waist_to_pelvis and foot_to_sole ([x, y, z] m, body heading frame), "
                   "gripper_tcp_in_tracker (per gripper [[x, y, z], [w, x, y, z]]); "
                   "docs/capture.md (default: humi's, the waist tracker on the pelvis, the "
                   "TCP 0.2 m ahead of a gripper tracker)")
    add_config_arguments(p, CalibrationConfig, only=CALIBRATION_OPTIONS,
                         metavars={"foot_tracker_height": "M", "floor_height": "Z"})
    session_only = [a for a in p._actions if a not in before]
    p.add_argument("--json", action="store_true", help="print the calibration as JSON")

    robot_only = add_robot_calibration_arguments(p)
    p.set_defaults(func=_run_calibrate, mode_options={"session": session_only,
                                                      "robot": robot_only})


def _refuse_other_mode(args: argparse.Namespace, mode: str) -> None:
    """An option of the other calibration (a session's, the robot's) given: an error, not
    silently ignored."""
    other = "robot" if mode == "session" else "session"
    given = [a.option_strings[0] for a in args.mode_options[other]
             if getattr(args, a.dest) != a.default]
    if given:
        raise InputError(f"{', '.join(given)}: only for humi calibrate "
                        f"{'robot' if other == 'robot' else 'SESSION'}, not for calibrating "
                        f"{'the robot' if mode == 'robot' else 'a session'}")


def _run_calibrate(args: argparse.Namespace) -> int:
    import json

    from humi.capture.calibrate import CalibrationConfig, calibrate
    from humi.capture.session import Session

    robot = str(args.session) == "robot" and not args.session.is_dir()
    _refuse_other_mode(args, "robot" if robot else "session")
    if robot:
        from humi.cli.deploy import run_calibrate_robot

        return run_calibrate_robot(args)
    standing = None
    if args.standing:
        try:
            a, b = (float(x) for x in args.standing.split(":"))
        except ValueError:
            raise ConfigError(
                f"--standing must be START:END in seconds, got {args.standing!r}") from None
        standing = (a, b)
    session = Session.open(args.session, read_calibration=False)  # replaced: damaged is fine
    first = session.streams["pelvis"].time[0] if len(session.streams["pelvis"].time) else 0.0
    if standing is not None:
        standing = (first + standing[0], first + standing[1])
    config = config_from_args(CalibrationConfig, args, only=CALIBRATION_OPTIONS,
                              standing=standing)
    if args.mounts is not None:
        mounted = config.with_mounts(args.mounts)
        if (args.foot_tracker_height != CalibrationConfig.foot_tracker_height
                and mounted.foot_tracker_height != config.foot_tracker_height):
            raise ConfigError(f"--foot-tracker-height {config.foot_tracker_height:g} and --mounts "
                            f"{mounted.foot_tracker_height:g}: give the foot tracker's height once")
        config = mounted
    calibration = calibrate(session, config)
    session.write_calibration(calibration)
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
    from humi.capture.prompts import Prompts
    from humi.capture.session import SessionWriter
    from humi.cli.sources import make_source

    output_dir(args.out)
    prompt = Prompts.from_args(args.prompt, args.prompt_file).for_episode(1)
    source = make_source(args.source)
    writer = SessionWriter(args.out, source=args.source,
                           serial_to_role=getattr(source, "serial_to_role", None))
    # The duration is measured on the source's clock (the frames' own times), so that time
    # spent opening the session's files does not lengthen the recording.
    end, frames, lost = None, 0, 0
    try:
        for frame in source.frames():
            if end is None:
                writer.start_episode(frame.time, prompt)
                end = frame.time + args.duration
                _remote(source, "start_recording", args.out, prompt)  # the HuMI recorder too
            writer.add_frame(frame.time, frame.pos, frame.quat, frame.valid)
            frames += 1
            lost += not frame.valid.all()
            if frame.time >= end:
                writer.stop_episode(frame.time)
                _remote(source, "stop_recording", args.out, lost=(lost, frames))
                break
    finally:
        writer.close()
        source.close()
    if lost:
        print(f"warning: {lost} of {frames} frames had a tracker without a pose (kept, marked "
              "invalid)", file=sys.stderr)
    print(f"recorded {args.duration:g} s from {args.source} into {args.out}")
    return 0


def _remote(source, method: str, out: Path, *params, lost: tuple[int, int] = (0, 0)) -> None:
    """Drive the source's own recorder too, where it has one (``humi-rpc``: the HuMI
    recorder writes its episode files); a failure names what humi's own session kept."""
    hook = getattr(source, method, None)
    if hook is None:
        return
    try:
        hook(*params)
    except HumiError as exc:
        kept = (f"; {lost[0]} of its {lost[1]} frames had no pose" if lost[0] else "")
        raise InputError(f"the remote recorder's {method} failed ({exc}); humi's own session "
                        f"{out} is kept{kept}") from None


def _run_add_videos(args: argparse.Namespace) -> int:
    from humi.process.add_videos import AddVideosConfig, add_videos

    result = add_videos(args.session, args.folders, AddVideosConfig(
        role=args.role, camera_utc_offset=args.camera_utc_offset,
        gripper_layout=args.gripper_layout, copy=args.copy))
    for r in result.added:
        chapters = ", ".join(Path(c).name for c in r.chapters)
        print(f"added {r.name} ({r.role}; {r.role_source}): {chapters}")
    for s in result.skipped:
        print(f"skipped {s['file']}: {s['reason']}")
    print(f"{len(result.added)} recording(s) added to {args.session}, "
          f"{len(result.skipped)} skipped")
    if not result.added and result.skipped:
        raise InputError("no recording was added (see the reasons above)")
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
        flagged = (f" (flagged valid {100 * r['flagged_valid_fraction']:.1f}%: the rest hold "
                   "no finite pose)" if r["flagged_valid_fraction"] != r["valid_fraction"]
                   else "")
        print(f"  {role:<14} {r['samples']:>7} samples {r['rate_hz']:7.1f} Hz "
              f"{100 * r['valid_fraction']:6.1f}% valid {r['duration_s']:8.2f} s{flagged}")
    for e in info["episodes"]:
        state = "complete" if e["complete"] else "INCOMPLETE"
        verdict = {True: "accepted", False: "discarded", None: "undecided"}[e["accepted"]]
        print(f"  episode {e['episode']}: {state}, {verdict}, prompt {e['label']!r}")
    for r in info["recordings"]:
        gone = (f"; MISSING {', '.join(r['missing_files'])} (under {info['path']}/videos)"
                if r["missing_files"] else "")
        print(f"  recording {r['name']} ({r['role']}; {r['role_source']}): "
              f"{len(r['chapters'])} chapter(s){gone}")
    for s in info["skipped_videos"]:
        print(f"  skipped video {s['file']}: {s['reason']}")
    if not info["recordings"]:
        print(f"  no videos yet: humi session add-videos {info['path']} CARD_DIR")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    _add_capture(sub)
    _add_preview(sub)
    _add_calibrate(sub)
