"""``humi import humi-recordings``, ``humi import humi-ik``, ``humi serve-trackers``, ``humi
export lerobot`` and ``humi export openhlm``."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import output_dir
from humi.errors import ConfigError, InputError, OutputError
from humi.interop.config import LeRobotExportConfig, OpenHLMExportConfig, TrackerServerConfig


def add_commands(sub: argparse._SubParsersAction) -> None:
    from humi.interop.humi_recordings import PRESETS

    imp = sub.add_parser("import", help="bring other HuMI pipelines' data into humi "
                         "(humi-recordings, humi-ik)")
    imp_sub = imp.add_subparsers(dest="import_command", metavar="FORMAT")
    p = imp_sub.add_parser(
        "humi-recordings",
        help="the public HuMI recorder's episode files (record-pose) as one humi session",
        description="Every recording_*.json of DIR (the HuMI4OpenHLM recorder's episodes: "
        "Unix timestamps, five role poses at 120 Hz, a prompt) becomes one episode of a new "
        "humi session, labelled with its prompt, on its Unix clock. Poses are converted to "
        "humi's keypoint frames by that pipeline's own first-frame calibration (hand site to "
        "gripper TCP, the pelvis behind the waist tracker, the ankles behind the foot "
        "trackers: --preset picks the task's offsets); the session is calibrated (floor, "
        "pelvis-height scale), so humi process, humi retarget SESSION and the preview take "
        "it as it is. A file with a missing role, time going back or a non-unit quaternion "
        "is named with its frame and skipped; the others import.",
        epilog="example: humi import humi-recordings data/recordings_htc --out sessions/pick "
        "--preset pick --tracker-config tracker_config.json")
    p.add_argument("directory", type=Path, metavar="DIR")
    p.add_argument("--out", type=Path, required=True, metavar="SESSION",
                   help="the new session folder (must not hold a session)")
    p.add_argument("--preset", choices=tuple(PRESETS), default="default",
                   help="their IK task config whose tracker offsets apply (default: their "
                   "IKConfig() defaults, 0.10 m for the waist and the feet)")
    p.add_argument("--tracker-config", type=Path, default=None, metavar="FILE",
                   help="their tracker_config.json ({role: serial}), to keep the serials")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_run_recordings)
    p = imp_sub.add_parser(
        "humi-ik",
        help="the public HuMI pipeline's offline-IK output as humi motion files",
        description="Every IK JSON of DIR (offline-ik's output: per frame the G1 "
        "configuration q, 7 base + 29 joints) becomes DIR_OUT/episode_NNNN.npz, resampled to "
        "50 Hz with every body's pose and velocity from humi's G1, beside episode_NNNN.json "
        "(source file, prompt); humi train lowlevel takes the folder.")
    p.add_argument("directory", type=Path, metavar="DIR")
    p.add_argument("--out", type=Path, required=True, metavar="MOTIONS")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_run_ik)
    p = sub.add_parser(
        "serve-trackers",
        help="serve the public HuMI recorder's tracker RPC from a humi source",
        description="Serve SOURCE's poses over that recorder's ZeroMQ RPC (ROUTER; ping, "
        "get_pose_data, start_recording, stop_recording, delete_last_episode, is_recording) "
        "in its role frames, so its clients, and humi's --source humi-rpc:, take humi's "
        "sources. Recordings started over the RPC are written in its episode format into "
        "--out. Keypoint sources (bvh:, replay: of a calibrated session) are served as "
        "they are; raw trackers (openvr) need --calibration, a session humi calibrate has "
        "calibrated with these trackers.")
    add_config_arguments(p, TrackerServerConfig,
                         metavars={"source": "SRC", "port": "PORT", "bind": "ADDRESS",
                                   "out": "DIR", "calibration": "SESSION",
                                   "duration": "SECONDS"})
    p.set_defaults(func=_run_serve)


def add_export(export_sub: argparse._SubParsersAction) -> None:
    """``humi export openhlm`` and ``humi export lerobot`` (under ``humi export``)."""

    p = export_sub.add_parser(
        "lerobot",
        help="a humi process dataset as a LeRobot v3 dataset (lerobot's own writer, offline)",
        description="Each episode of DATASET_DIR (humi process's output, or its "
        "highlevel.zarr) becomes a LeRobot episode at the dataset's rate (20 Hz), its prompt "
        "the task: the wrist cameras as videos (observation.images.left_wrist, "
        "right_wrist), observation.state = the 29 joints, the two gripper openings and the "
        "five keypoint poses (x y z qw qx qy qz, world), action = the next step's poses of "
        "the --keypoints and the two openings. --layout openhlm writes the public HuMI "
        "pipeline's openpi layout instead, to co-train with their data: what their "
        "convert_g1_data_to_lerobot_multi.py makes of humi export openhlm (30 fps; "
        "head_image_left black, left_wrist_image, right_wrist_image 224x224; state and "
        "actions 34-D: arms and hands, legs, waist, root roll, pitch, yaw rate; binary hand "
        "actions 0.2 s later). Written by lerobot's LeRobotDataset, read back with "
        "LeRobotDataset(REPO_ID, root=DIR); the hub is never contacted.",
        epilog="examples: humi export lerobot demo_out/dataset --out demo_out/lerobot "
        "--repo-id humi/demo; humi export lerobot demo_out/dataset --layout openhlm "
        "--out demo_out/lerobot_openpi --repo-id humi/g1_demo")
    p.add_argument("dataset", type=Path, metavar="DATASET_DIR")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="a new (or empty) folder for the LeRobot dataset")
    add_config_arguments(p, LeRobotExportConfig, metavars={"repo_id": "USER/NAME"})
    p.set_defaults(func=_run_export_lerobot)

    p = export_sub.add_parser(
        "openhlm",
        help="a humi process dataset as the public HuMI pipeline's final_data episodes",
        description="Each episode of DATASET_DIR (humi process's output, or its "
        "highlevel.zarr) becomes DIR/episode_NNNN/{data.json, videos/wrist_rgb_left.mp4, "
        "videos/wrist_rgb_right.mp4} as that pipeline's generate_final.py writes them "
        "(at their 30 Hz; state_body: the IK's root roll, pitch, yaw rate and the 29 joints; "
        "hands as opening fractions of each gripper's calibrated range; actions --delay "
        "later; the prompt as goal and desc), so its openpi conversion takes humi data. "
        "DIR must be new or empty; a dataset without gripper calibration is refused, as "
        "theirs refuses it.")
    p.add_argument("dataset", type=Path, metavar="DATASET_DIR")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    add_config_arguments(p, OpenHLMExportConfig,
                         metavars={"delay": "S", "hand_threshold": "FRACTION", "fps": "HZ"})
    p.set_defaults(func=_run_export)


def _run_export_lerobot(args: argparse.Namespace) -> int:
    from humi.interop.lerobot_export import export_lerobot

    config = config_from_args(LeRobotExportConfig, args)
    output_dir(args.out, args.dataset, fresh="a LeRobot dataset")
    report = export_lerobot(args.dataset, args.out, config, progress=sys.stderr.isatty())
    frames = sum(e["frames"] for e in report["episodes"])
    print(f"{report['out']}: LeRobot dataset {report['repo_id']} ({report['layout']} layout), "
          f"{len(report['episodes'])} episode(s), {frames} frames at {report['fps']} Hz")
    return 0


def _run_export(args: argparse.Namespace) -> int:
    from humi.interop.openhlm_export import export_openhlm

    output_dir(args.out, args.dataset, fresh="their final_data")
    report = export_openhlm(args.dataset, args.out, config_from_args(OpenHLMExportConfig, args),
                            progress=sys.stderr.isatty())
    frames = sum(e["frames"] for e in report["episodes"])
    print(f"{report['out']}: {len(report['episodes'])} episode(s), {frames} steps at "
          f"{report['fps']:g} Hz")
    for e in report["episodes"]:
        session = (f" ({e['session']} episode {e['session_episode']})" if "session" in e
                   else "")
        print(f"  {e['episode']}: {e['source']}{session}, {e['frames']} steps "
              f"({e['seconds']:.2f} s)"
              + (f", {e['repeated_images']} images repeated (the dataset is at "
                 f"{report['dataset_fps']:g} Hz: humi process --fps {report['fps']:g} gives "
                 "each step its own)" if e["repeated_images"] else ""))
    return 0


def _run_recordings(args: argparse.Namespace) -> int:
    from humi.interop.humi_recordings import import_recordings

    output_dir(args.out, args.directory)
    if (args.out / "session.json").exists():
        raise OutputError(f"{args.out}: a session already exists there; choose a new path")
    report = import_recordings(args.directory, args.out, args.preset, args.tracker_config)
    seconds = sum(e["seconds"] for e in report.episodes)
    return _report(args, asdict(report), f"{report.session}: {len(report.episodes)} "
                   f"episode(s), {seconds:.1f} s, preset {report.preset}, pelvis-height scale "
                   f"{report.pelvis_height_scale:.3f}")


def _report(args: argparse.Namespace, report: dict, line: str) -> int:
    """Skipped files on stderr, then the report as JSON or one line."""
    for skipped in report["skipped"]:
        print(f"humi import: skipped {skipped}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{line}; {len(report['skipped'])} file(s) skipped")
    return 0


def _run_ik(args: argparse.Namespace) -> int:
    from humi.interop.humi_ik import import_ik

    output_dir(args.out, args.directory, fresh="the imported motions")
    report = import_ik(args.directory, args.out, progress=sys.stderr.isatty())
    for m in report["motions"]:
        worst = max(r["p95"] for r in m["tcp_residual_m"].values())
        if worst > RESOLVE_WARNING_M:
            print(f"humi import: warning: {m['motion']} ({m['source']}): humi's grippers are "
                  f"{1000 * worst:.1f} mm (95th percentile) from where their IK put the hands "
                  "(their wrist-yaw joints are wrists; humi's drive the grippers)",
                  file=sys.stderr)
    return _report(args, report, f"{report['out']}: {len(report['motions'])} motion(s), "
                   "re-solved with humi's G1; TCP residual p95 " + ", ".join(
                       f"{1000 * max(r['p95'] for r in m['tcp_residual_m'].values()):.1f} mm"
                       for m in report["motions"]))


RESOLVE_WARNING_M = 0.005
"""A re-solved hand farther than this (95th percentile) from theirs is warned about."""


def _run_serve(args: argparse.Namespace) -> int:
    from humi.cli.sources import make_source
    from humi.interop.humi_rpc import TrackerServer

    config = config_from_args(TrackerServerConfig, args)
    output_dir(config.out)
    source = make_source(config.source)
    if getattr(source, "raw_trackers", False):
        source = _calibrated(source, config.calibration, config.source)
    elif config.calibration is not None:
        raise ConfigError(f"--calibration: {config.source} already gives keypoint frames")
    server = TrackerServer(source, f"tcp://{config.bind}:{config.port}", config.out)
    print(f"humi serve-trackers: {config.source} on {server.endpoint} (no authentication); "
          f"recordings into {config.out}", file=sys.stderr)
    try:
        server.serve(config.duration)
    finally:
        server.close()
    print(json.dumps({"served": server.served}))
    return 0


def _calibrated(source, session_dir: Path | None, spec: str):
    """A raw-tracker source seen through a session's calibration (keypoint frames)."""
    from humi.capture.session import Session
    from humi.capture.source import PoseFrame, Source

    if session_dir is None:
        source.close()
        raise ConfigError(f"{spec} gives raw tracker poses: pass --calibration SESSION (a "
                        "session humi calibrate has calibrated with these trackers)")
    calibration = Session.open(session_dir).calibration
    if calibration is None:
        source.close()
        raise InputError(f"{session_dir}: not calibrated (run humi calibrate {session_dir})")

    class Calibrated(Source):
        rate = source.rate

        def frames(self):
            for f in source.frames():
                yield PoseFrame(f.time, *calibration.apply_frame(f.pos, f.quat), f.valid)

        def stop(self) -> None:
            stop = getattr(source, "stop", None)
            if stop is not None:
                stop()

        def close(self) -> None:
            source.close()

    return Calibrated()
