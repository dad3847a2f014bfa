"""The processing stage's subcommands: ``humi process``, ``humi make-sample``, ``humi demo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from humi.cliutil import fraction, nonnegative_int, output_dir, tcp_port
from humi.errors import HumiError
from humi.process.sensor_commands import add_camera_utc_offset

REPO = Path(__file__).resolve().parents[3]
SAMPLE_SESSION = REPO / "data" / "sample" / "session"
SAMPLE_BVH = REPO / "data" / "sample" / "cmu_12_01_walk.bvh"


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
        "videos added with `humi session add-videos`. Report: DATASET/report/index.html.",
    )
    p.add_argument("session", type=Path, metavar="SESSION")
    p.add_argument("--out", type=Path, required=True, metavar="DATASET_DIR")
    _add_process_options(p)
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
                   help=f"mocap clip (default {SAMPLE_BVH.relative_to(REPO)})")
    s.add_argument("--episodes", type=int, default=3)
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=_run_make_sample)

    d = sub.add_parser(
        "demo",
        help="process the bundled sample session, print the summary, serve the preview",
        description="Runs `humi process` on the bundled sample session (or --session), "
        "prints what came out, writes the report, then serves the browser preview replaying "
        "the processed episodes on the G1 (Ctrl-C ends it; --no-serve to stop after the "
        "report).",
    )
    d.add_argument("--session", type=Path, default=SAMPLE_SESSION,
                   help="session to process (default: the bundled sample)")
    d.add_argument("--out", type=Path, default=Path("demo_out/dataset"), metavar="DATASET_DIR")
    d.add_argument("--no-serve", action="store_true", help="do not serve the preview")
    d.add_argument("--port", type=tcp_port, default=8080)
    d.add_argument("--host", default="127.0.0.1")
    _add_process_options(d)
    d.set_defaults(func=_run_demo)


def _add_process_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=nonnegative_int, default=0,
                   help="worker processes (default 0: one per core)")
    p.add_argument("--force", action="store_true",
                   help="ignore the cache, redo everything (and replace a dataset even by one "
                   "with fewer episodes)")
    p.add_argument("--min-feasible", type=fraction, default=0.5, metavar="FRACTION",
                   help="reject episodes the robot can follow for less than this fraction of "
                   "the frames (default 0.5)")
    p.add_argument("--uncalibrated", action="store_true",
                   help="process a session without `humi calibrate` (raw tracker poses); the "
                   "dataset records that it is uncalibrated")
    p.add_argument("--no-gripper-calibration", action="store_true",
                   help="keep raw finger-tag separations instead of calibrating each camera "
                   "from its first clip (flagged in the report and the dataset)")
    p.add_argument("--calibration-clip", action="append", default=[], metavar="RECORDING",
                   help="calibrate this recording's camera from it (a name from the report, "
                   "e.g. C3353424500199/GX010001) instead of from its first clip; repeatable")
    add_camera_utc_offset(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _process(args: argparse.Namespace, session: Path, out: Path):
    from humi.process.pipeline import ProcessConfig, process_session

    output_dir(out, session)
    config = ProcessConfig(workers=args.workers, force=args.force,
                           min_feasible_fraction=args.min_feasible,
                           uncalibrated=args.uncalibrated,
                           gripper_calibration=not args.no_gripper_calibration,
                           calibration_clips=tuple(args.calibration_clip),
                           camera_utc_offset=args.camera_utc_offset,
                           progress=not args.no_progress and sys.stderr.isatty())
    result = process_session(session, out, config)
    print_summary(result, out)
    return result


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
        raise HumiError(f"no episode was kept (see the reasons above){kept}")


def _run_process(args: argparse.Namespace) -> int:
    _process(args, args.session, args.out)
    return 0


def _run_make_sample(args: argparse.Namespace) -> int:
    from humi.process.sample import SampleConfig, build_sample_session

    if args.episodes < 1:
        raise HumiError("--episodes must be at least 1")
    output_dir(args.out, args.bvh)
    truth = build_sample_session(args.out, args.bvh,
                                 SampleConfig(episodes=args.episodes, seed=args.seed))
    print(f"wrote {args.out}: {args.episodes} episode(s), {len(truth['recordings'])} recordings; "
          f"ground truth in {args.out / 'ground_truth.json'}")
    return 0


def _run_demo(args: argparse.Namespace) -> int:
    if not (args.session / "session.json").is_file():
        raise HumiError(f"{args.session}: no session here (the bundled sample lives in the "
                        "repository's data/sample/session; pass --session, or write one with "
                        "humi make-sample)")
    if not args.no_serve:  # before the minutes of processing, not after
        from humi.preview.app import check_can_serve

        check_can_serve(args.host, args.port)
    result = _process(args, args.session, args.out)
    if args.no_serve:
        return 0
    return _serve_episodes(args, result)


def _serve_episodes(args: argparse.Namespace, result) -> int:
    """The preview replaying every kept episode's keypoint targets, in a loop."""
    import numpy as np

    from humi.capture.sources import PacedSource
    from humi.datasets import Motion
    from humi.ik import KeypointTargets
    from humi.preview import PreviewApp

    parts, start = [], 0.0
    for e in result.kept:
        m = Motion.load(args.out / "motions" / e["motion"])
        t = np.arange(len(m.joint_pos)) / m.fps
        parts.append((start + t, m.keypoint_pos_w, m.keypoint_quat_w, m.keypoint_valid))
        start += t[-1] + 1.0 / m.fps
    targets = KeypointTargets.create(*(np.concatenate(x) for x in zip(*parts, strict=True)))
    # The motion files hold the targets as solved (pelvis height already scaled).
    source = PacedSource(targets, loop=True, name="processed episodes", pelvis_height_scale=1.0)
    app = PreviewApp(source, None, port=args.port, host=args.host,
                     source_name=f"{len(result.kept)} processed episode(s)")
    print(f"humi demo: the preview replays the processed episodes at {app.url} (Ctrl-C ends)",
          flush=True)
    app.serve_until_interrupted()
    return 0
