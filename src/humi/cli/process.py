"""The processing stage's subcommands: ``humi process`` and ``humi make-sample``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from humi.bundled import SAMPLE_BVH
from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import output_dir
from humi.cli.sensors import add_camera_utc_offset
from humi.errors import HumiError
from humi.process.config import ProcessConfig
from humi.synthetic.config import SampleConfig


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "process",
        help="a recorded session to the high-level zarr dataset and low-level motion files",
        description="Per video (in parallel): telemetry, sync to its gripper tracker, gripper "
        "width and the dataset's frames, in one decode. Per episode: the videos that cover it, "
        "keypoints, widths and frames at 20 Hz into DATASET/highlevel.zarr, the batch IK at "
        "50 Hz into DATASET/motions/episode_NNNN.npz. Every step is cached under DATASET/cache, "
        "so a rerun redoes only what changed. Tracker times are Unix seconds as recorded; each "
        "video recording (its chapters joined) is found anywhere in the tracker recording by "
        "its gyro. Widths are finger openings in metres, calibrated per camera from its first "
        "clip. Bad input (a video without telemetry, a truncated file, a failed sync, a gripper "
        "never seen, an episode the robot cannot follow) rejects the episode, with its reason, "
        "not the session. The session needs `humi calibrate` first (or --uncalibrated) and its "
        "videos added with `humi session add-videos`. Report: DATASET/report/index.html. "
        "Several sessions make one dataset: each is processed into DATASET/sessions/NAME with "
        "its own calibration and cameras, and their episodes are merged, numbered over the "
        "dataset, the motion files named NAME_episode_NNNN.npz; to add a session, run the same "
        "command with it added (the others come from their caches); to take one out, leave it "
        "out and pass --remove NAME (docs/process.md).",
    )
    p.add_argument("session", type=Path, nargs="+", metavar="SESSION",
                   help="one recorded session, or several for one dataset")
    p.add_argument("--out", type=Path, required=True, metavar="DATASET_DIR")
    p.add_argument("--remove", action="append", default=[], metavar="NAME",
                   help="take this session (by its name in DATASET/sessions.json) out of a "
                   "dataset of several sessions; repeat for more")
    add_process_options(p)
    p.set_defaults(func=_run_process)

    s = sub.add_parser(
        "make-sample",
        help="write a synthetic session with ground truth (the bundled sample's recipe)",
        description="Body and gripper poses from a BVH clip (passes of it, a pause after "
        "each), a wrist wobble on the grippers; per episode and gripper a GoPro-format MP4 with "
        "rendered finger tags at known widths and a GPMF gyro/accelerometer track consistent "
        "with the gripper tracker at a known clock offset; trackers at 90 Hz with noise; "
        "ground_truth.json beside it. The bundled data/sample/session is `humi make-sample "
        "data/sample/session` with the defaults.",
    )
    s.add_argument("out", type=Path, metavar="OUT")
    s.add_argument("--bvh", type=Path, default=SAMPLE_BVH,
                   help="mocap clip (default the bundled CMU 12_01 walk)")
    add_config_arguments(s, SampleConfig, only=SAMPLE_OPTIONS)
    s.set_defaults(func=_run_make_sample)


SAMPLE_OPTIONS = ("episodes", "seed")
"""The recipe's fields ``humi make-sample`` offers (the others stay the bundled sample's)."""


def add_process_options(p: argparse.ArgumentParser) -> None:
    """What ``humi process`` and ``humi demo`` take (:class:`ProcessConfig`'s fields)."""
    add_config_arguments(p, ProcessConfig, skip=("progress", "camera_utc_offset"), metavars={
        "min_feasible_fraction": "FRACTION", "calibration_clips": "RECORDING"})
    add_camera_utc_offset(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run_process(args: argparse.Namespace, session: Path, out: Path):
    """Process ``session`` into ``out`` with the options of :func:`add_process_options`,
    print the summary; the result."""
    from humi.process.pipeline import process_session

    output_dir(out, session)
    config = _config(args)
    result = process_session(session, out, config)
    print_summary(result, out)
    return result


def _config(args: argparse.Namespace) -> ProcessConfig:
    return config_from_args(ProcessConfig, args, camera_utc_offset=args.camera_utc_offset,
                            progress=not args.no_progress and sys.stderr.isatty())


def print_summary(result, out: Path) -> None:
    from humi.process.sync import format_time

    for r in result.recordings:
        state = r.error or (f"starts {format_time(r.offset_s)}, drift {r.drift_ppm:+.1f} ppm, "
                            f"confidence {r.confidence:.2f}, widths valid "
                            f"{100 * r.valid_width_fraction:.0f}%")
        chapters = f", {len(r.chapters)} chapters" if len(r.chapters) > 1 else ""
        print(f"{r.name} ({r.role}{chapters}): {state}")
    for c in result.gripper_calibrations:
        state = (f"closed {1000 * c['closed_raw']:.1f} mm, open {1000 * c['open_raw']:.1f} mm"
                 if c["calibrated"] else f"UNCALIBRATED ({c.get('reason', '')})")
        print(f"  gripper calibration, camera {c['camera']} from {c['clip']}: {state}")
    for s in result.skipped_videos:
        print(f"  skipped when added: {s['file']}: {s['reason']}")
    if not result.tracker_calibrated:
        print("  trackers UNCALIBRATED (--uncalibrated): the dataset records it")
    for e in result.kept:
        print(f"  episode {e['episode']} kept: {e['seconds']:.1f} s, feasible "
              f"{100 * e['feasible_fraction']:.0f}%, mean IK residual "
              f"{e['mean_position_error_mm']:.0f} mm -> motions/{e['motion']}")
    for e in result.rejected:
        print(f"  episode {e['episode']} rejected: {e['reason']}")
    report = out / ("report-of-failed-run" if result.kept_previous else "report")
    print(f"episodes kept {len(result.kept)}, rejected {len(result.rejected)}; video steps "
          f"{result.computed_steps} computed, {result.cached_steps} from the cache; "
          f"{result.seconds:.1f} s; report in {report / 'index.html'}")
    if not result.kept:
        kept = (f"; the dataset's {result.kept_previous} earlier episode(s) are left as they "
                "were (--force replaces them)" if result.kept_previous else "")
        if not kept and not (out / "highlevel.zarr").exists():
            kept = (f"; no dataset was written (the report and the video cache are in {out}, "
                    "and a rerun reuses the cache)")
        raise HumiError(f"no episode was kept (see the reasons above){kept}")


def _run_process(args: argparse.Namespace) -> int:
    sessions = args.session
    if len(sessions) == 1 and not args.remove and not (args.out / "sessions.json").exists():
        run_process(args, sessions[0], args.out)
    else:
        run_sessions(args, sessions, args.out, tuple(args.remove))
    return 0


def run_sessions(args: argparse.Namespace, sessions: list[Path], out: Path,
                 remove: tuple[str, ...]):
    """Several sessions into one dataset (:mod:`humi.process.session_set`), summarised."""
    from humi.process.session_set import process_sessions

    output_dir(out, *sessions)
    config = _config(args)
    result = process_sessions(sessions, out, config, remove)
    if result.kept_previous:
        raise HumiError(f"no session kept an episode; the dataset's {result.kept_previous} "
                        "earlier episode(s) are left as they were (--force replaces them)")
    for e in result.kept:
        print(f"  episode {e['episode']} ({e['session']} episode {e['session_episode']}) kept: "
              f"{e['seconds']:.1f} s, feasible {100 * e['feasible_fraction']:.0f}% -> "
              f"motions/{e['motion']}")
    for e in result.rejected:
        print(f"  {e['session']} episode {e['session_episode']} rejected: {e['reason']}")
    removed = f"; removed {', '.join(result.removed)}" if result.removed else ""
    print(f"dataset of {len(result.sessions)} session(s): episodes kept {len(result.kept)}, "
          f"rejected {len(result.rejected)}{removed}; {result.seconds:.1f} s; report in "
          f"{out / 'report' / 'index.html'}")
    return result


def _run_make_sample(args: argparse.Namespace) -> int:
    from humi.synthetic.sample_session import build_sample_session

    output_dir(args.out, args.bvh)
    truth = build_sample_session(args.out, args.bvh, config_from_args(SampleConfig, args,
                                                                        only=SAMPLE_OPTIONS))
    print(f"wrote {args.out}: {args.episodes} episode(s), {len(truth['recordings'])} recordings; "
          f"ground truth in {args.out / 'ground_truth.json'}")
    return 0
