"""``humi retarget``: human motion (BVH, keypoint targets or a calibrated session) to G1
motion files, with a feasibility report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from humi.capture.mocap import MOCAP_CALIBRATED, MocapConfig
from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import add_force, output_dir, output_file
from humi.errors import ConfigError
from humi.retarget import RetargetConfig


def add_commands(sub: argparse._SubParsersAction) -> None:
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
    p.add_argument("input", type=Path, metavar="INPUT",
                   help=".bvh or keypoint .npz file, or a calibrated session folder")
    p.add_argument(
        "--out", type=Path, required=True, metavar="OUT.npz|DIR",
        help="motion file to write; for a session of several episodes a folder "
        "(DIR/episode_NNNN.npz)",
    )
    p.add_argument(
        "--report",
        type=Path,
        metavar="REPORT.json",
        help="write the feasibility report (residuals, collisions, limits) as JSON (for "
        "several episodes: beside each motion, episode_NNNN.report.json, instead)",
    )
    add_config_arguments(p, RetargetConfig, skip=("ik", "mocap"),
                         metavars=dict(fps="HZ", pelvis_height_scale="SCALE"))
    add_config_arguments(p, MocapConfig, skip=MOCAP_CALIBRATED,
                         aliases={"metres_per_unit": ("--bvh-scale",)},
                         metavars={"metres_per_unit": "M_PER_UNIT", "hand_to_tcp": "M"})
    p.add_argument(
        "--no-collision",
        action="store_true",
        help="drop the self-collision limit (faster, may self-intersect)",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    add_force(p)
    p.set_defaults(func=_run_retarget)


def _run_retarget(args: argparse.Namespace) -> int:
    from humi.retarget import format_summary, is_session, retarget, write_report

    config = config_from_args(RetargetConfig, args,
                              mocap=config_from_args(MocapConfig, args))
    config.ik.collision.enabled = not args.no_collision
    if is_session(args.input):
        return _retarget_session(args, config)
    if args.out.suffix != ".npz":
        raise ConfigError(f"--out must name a .npz file, got {args.out}")
    output_file(args.out, args.input, force=args.force)
    if args.report is not None:
        output_file(args.report, args.input, args.out, force=args.force)
    result = retarget(args.input, config, progress=not args.quiet and sys.stderr.isatty())
    result.motion.save(args.out)
    if args.report:
        write_report(result.report, args.report)
    if not args.quiet:
        print(format_summary(result.report))
        print(f"wrote {args.out}" + (f" and {args.report}" if args.report else ""))
    return 0


def _retarget_session(args: argparse.Namespace, config) -> int:
    """Each accepted episode of a session to a motion: ``--out FILE`` for one episode,
    ``--out DIR/episode_NNNN.npz`` for several, each with its summary."""
    from humi.retarget import format_summary, retarget_targets, session_episodes, write_report

    episodes = session_episodes(args.input)
    several = len(episodes) > 1
    if several and args.out.suffix == ".npz":
        raise ConfigError(f"{args.input} has {len(episodes)} episodes: give --out a folder "
                        "(each becomes FOLDER/episode_NNNN.npz)")
    if several and args.report is not None:
        raise ConfigError(f"--report names one file; {args.input} has {len(episodes)} episodes, "
                        "each report is written beside its motion (FOLDER/episode_NNNN"
                        ".report.json)")
    if several:
        output_dir(args.out, args.input)
        args.out.mkdir(exist_ok=True)
        outs = [(output_file(args.out / f"{name}.npz", force=args.force),
                 output_file(args.out / f"{name}.report.json", force=args.force))
                for name, _, _ in episodes]
    else:
        if args.out.suffix != ".npz":
            raise ConfigError(f"--out must name a .npz file for one episode, got {args.out}")
        report = (None if args.report is None else
                  output_file(args.report, args.input, args.out, force=args.force))
        outs = [(output_file(args.out, args.input, force=args.force), report)]
    for (name, targets, info), (out, report_path) in zip(episodes, outs, strict=True):
        result = retarget_targets(targets, info, f"{args.input}#{name}", config,
                                  progress=not args.quiet and sys.stderr.isatty())
        result.motion.prompt = info.get("label", "")
        result.motion.save(out)
        if report_path is not None:
            write_report(result.report, report_path)
        if not args.quiet:
            print(format_summary(result.report))
            print(f"wrote {out}" + (f" and {report_path}" if report_path else ""))
    return 0
