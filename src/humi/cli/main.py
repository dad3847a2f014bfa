"""The ``humi`` command line: one program, a subcommand per job.

Every bad input ends with one line, ``humi: error: ...``, and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from humi import __version__
from humi.cli import capture, demo, deploy, highlevel, interop, lowlevel, process, retarget, sensors
from humi.cli.outputs import settle_made_folders
from humi.errors import HumiError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="humi",
        description="HuMI: teach a Unitree G1 whole-body manipulation from robot-free human "
        "demonstrations (capture, process, learn, deploy).",
    )
    parser.add_argument("--version", action="version", version=f"humi {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    retarget.add_commands(sub)
    sensors.add_commands(sub)
    process.add_commands(sub)
    demo.add_commands(sub)
    capture.add_commands(sub)
    interop.add_commands(sub)
    train = sub.add_parser("train", help="train a policy (highlevel, lowlevel, "
                           "lowlevel-student)")
    train_sub = train.add_subparsers(dest="train_command", metavar="POLICY")
    highlevel.add_train(train_sub)
    lowlevel.add_train(train_sub)
    evaluate = sub.add_parser("eval", help="evaluate a trained policy (highlevel, lowlevel, "
                              "sim2sim, hierarchy)")
    eval_sub = evaluate.add_subparsers(dest="eval_command", metavar="POLICY")
    highlevel.add_eval(eval_sub)
    lowlevel.add_eval(eval_sub)
    deploy.add_eval(eval_sub)
    deploy.add_commands(sub)
    export = sub.add_parser("export", help="export a trained policy for deployment (lowlevel), "
                            "or a dataset for another pipeline (lerobot, openhlm)")
    export_sub = export.add_subparsers(dest="export_command", metavar="FORMAT")
    lowlevel.add_export(export_sub)
    interop.add_export(export_sub)
    return parser


EXTRA_OF_MODULE: dict[str, str] = {
    # mjlab (humi's G1 model, torch) comes with capture, process and learn: capture is the
    # least that brings it.
    **dict.fromkeys(("mjlab", "mink", "daqp", "viser", "tqdm"), "capture"),
    **dict.fromkeys(("av", "cv2", "yaml", "zarr", "matplotlib", "py_gpmf_parser"),
                    "process"),
    **dict.fromkeys(("torch", "rsl_rl", "warp", "tensordict", "timm", "onnx"), "learn"),
    **dict.fromkeys(("lerobot", "datasets"), "lerobot"),
    "cyclonedds": "robot",
    "openvr": "robot",
}
"""Which extra of pyproject.toml brings a module that the base (robot) install lacks."""


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    code = 1
    try:
        code = _run(args.func, args)
    finally:
        settle_made_folders(succeeded=code == 0)
    return code


def _run(func, args: argparse.Namespace) -> int:
    """``func(args)``, every expected failure rendered as one line on stderr (exit 2)."""
    try:
        return int(func(args))
    except HumiError as exc:
        print(f"humi: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an unreadable input, an unwritable output, a full disk
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"humi: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # a workstation command on a lean (robot) install
        extra = EXTRA_OF_MODULE.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        print(f"humi: error: this command needs the {extra!r} extra, which is not installed "
              f"here (no module {exc.name!r}): pip install 'humi[{extra}]'", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("humi: interrupted", file=sys.stderr)
        return 130

