"""``humi demo``: the main job on the bundled sample, end to end. It spans two stages, so it
lives with the command line: ``humi process`` on the sample session (or ``--session``), its
summary and report, then the browser preview replaying the processed episodes on the G1."""

from __future__ import annotations

import argparse
from pathlib import Path

from humi.bundled import SAMPLE_SESSION
from humi.cli.config_arguments import add_config_arguments
from humi.cli.process import add_process_options, run_process
from humi.errors import ConfigError
from humi.preview.config import ServeConfig


def add_commands(sub: argparse._SubParsersAction) -> None:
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
    add_config_arguments(d, ServeConfig, metavars={"port": "PORT", "host": "ADDRESS"})
    add_process_options(d)
    d.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    if not (args.session / "session.json").is_file():
        raise ConfigError(f"{args.session}: no session here (the bundled sample is "
                        f"{SAMPLE_SESSION}; pass --session, or write one with humi "
                        "make-sample)")
    if not args.no_serve:  # before the minutes of processing, not after
        from humi.preview.app import check_can_serve

        check_can_serve(args.host, args.port)
    result = run_process(args, args.session, args.out)
    if args.no_serve:
        return 0
    return _serve_episodes(args, result)


def _serve_episodes(args: argparse.Namespace, result) -> int:
    """The preview replaying every kept episode's keypoint targets, in a loop."""
    import numpy as np

    from humi.capture.source import PacedSource
    from humi.datasets import Motion
    from humi.keypoints import KeypointTargets
    from humi.preview.app import PreviewApp

    parts, start = [], 0.0
    for e in result.kept:
        m = Motion.load(args.out / "motions" / e["motion"])
        t = np.arange(len(m.joint_pos)) / m.fps
        parts.append((start + t, m.keypoint_pos_w, m.keypoint_quat_w, m.keypoint_valid))
        start += t[-1] + 1.0 / m.fps
    targets = KeypointTargets.create(*(np.concatenate(x) for x in zip(*parts, strict=True)))
    # The motion files hold the targets as solved: in the robot's convention already.
    source = PacedSource(targets, loop=True, name="processed episodes")
    app = PreviewApp(source, None, port=args.port, host=args.host,
                     source_name=f"{len(result.kept)} processed episode(s)")
    print(f"humi demo: the preview replays the processed episodes at {app.url} (Ctrl-C ends)",
          flush=True)
    app.serve_until_interrupted()
    return 0
