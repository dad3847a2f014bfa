"""Every command that writes routes each of its outputs through the one output mechanism
(``humi.cli.outputs``: ``output_file`` / ``output_dir``), and does so before any work.

The test walks every subcommand's parser for its output options (``--out``, ``--report``,
``--plot``, an ``MP4`` ``--video``, make-sample's ``OUT``), and runs each command once per
output with the mechanism's functions wrapped: the wrapper stops the command (an exception)
the moment that output is checked. A command that writes an output without the mechanism, or
works before checking it, never reaches the wrapper and fails the test; an output option with
no row below fails it too.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import pkgutil
from pathlib import Path

import pytest

from tests.conftest import REPO, SAMPLE_WALK

SAMPLE = REPO / "data" / "sample" / "session"
VIDEO = SAMPLE / "videos" / "C3441325107001" / "GX010001.MP4"
OUTPUT_DESTS = ("out", "report", "plot")
INPUTS = {("sync", "video")}
"""Options named like outputs that are inputs."""


def output_options() -> set[tuple[str, str]]:
    """``(command, option)`` for every output option of every subcommand."""
    from humi.cli.main import build_parser

    found = set()

    def walk(parser: argparse.ArgumentParser, command: str) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        for sub in subs:
            for name, child in sub.choices.items():
                walk(child, f"{command} {name}".strip())
        if subs:
            return
        for a in parser._actions:
            name = a.option_strings[0] if a.option_strings else a.dest
            output = a.dest in OUTPUT_DESTS or (a.dest == "video" and a.metavar == "MP4")
            if output and (command, a.dest) not in INPUTS:
                found.add((command, name))

    walk(build_parser(), "")
    return found


def rows(tmp: Path) -> dict[tuple[str, str], tuple[list[str], Path]]:
    """Per output option: the arguments (inputs real where the command reads them first)
    and the output path the mechanism must be asked about."""
    d, m, s = tmp / "d.zarr", tmp / "motions", tmp / "trackers.npz"
    o = tmp / "outputs"
    return {
        ("retarget", "--out"): (["retarget", str(SAMPLE), "--out", str(o / "r")], o / "r"),
        ("retarget", "--report"): (["retarget", str(SAMPLE_WALK), "--out", str(o / "r.npz"),
                                    "--report", str(o / "r.json")], o / "r.json"),
        ("telemetry", "--out"): (["telemetry", str(VIDEO), "--out", str(o / "imu.npz")],
                                 o / "imu.npz"),
        ("sync", "--plot"): (["sync", "--video", str(VIDEO), "--trackers", str(s), "--plot",
                              str(o / "sync.png")], o / "sync.png"),
        ("gripper-width", "--out"): (["gripper-width", str(VIDEO), "--out", str(o / "w.npz")],
                                     o / "w.npz"),
        ("gripper-width", "--plot"): (["gripper-width", str(VIDEO), "--out", str(o / "w.npz"),
                                       "--plot", str(o / "w.png")], o / "w.png"),
        ("gripper-calibrate", "--out"): (["gripper-calibrate", str(VIDEO), "--out",
                                          str(o / "c.json")], o / "c.json"),
        ("process", "--out"): (["process", str(SAMPLE), "--out", str(o / "ds")], o / "ds"),
        ("make-sample", "out"): (["make-sample", str(o / "sample")], o / "sample"),
        ("demo", "--out"): (["demo", "--no-serve", "--out", str(o / "demo")], o / "demo"),
        ("record", "--out"): (["record", "--source", f"bvh:{SAMPLE_WALK}", "--out",
                               str(o / "session"), "--duration", "1"], o / "session"),
        ("calibrate", "--out"): (["calibrate", "robot", "--backend", "sim", "--out",
                                  str(o / "robot.json")], o / "robot.json"),
        ("import humi-recordings", "--out"): (["import", "humi-recordings", str(tmp),
                                               "--out", str(o / "s")], o / "s"),
        ("import humi-ik", "--out"): (["import", "humi-ik", str(tmp), "--out", str(o / "m")],
                                      o / "m"),
        ("serve-trackers", "--out"): (["serve-trackers", "--source", f"bvh:{SAMPLE_WALK}",
                                       "--out", str(o / "rec"), "--duration", "1"],
                                      o / "rec"),
        ("train highlevel", "--out"): (["train", "highlevel", "--dataset", str(d), "--out",
                                        str(o / "hl")], o / "hl"),
        ("train lowlevel", "--out"): (["train", "lowlevel", "--motions", str(m), "--out",
                                       str(o / "ll")], o / "ll"),
        ("train lowlevel-student", "--out"): (["train", "lowlevel-student", "--motions",
                                               str(m), "--teacher", str(tmp / "t.pt"),
                                               "--out", str(o / "st")], o / "st"),
        ("eval sim2sim", "--video"): (["eval", "sim2sim", "--policy", str(tmp / "p.onnx"),
                                       "--motions", str(m), "--video", str(o / "v.mp4")],
                                      o / "v.mp4"),
        ("deploy keys", "--out"): (["deploy", "keys", "--out", str(o / "keys")], o / "keys"),
        ("export lowlevel", "--out"): (["export", "lowlevel", "--checkpoint",
                                        str(tmp / "s.pt"), "--out", str(o / "p.onnx")],
                                       o / "p.onnx"),
        ("export lerobot", "--out"): (["export", "lerobot", str(d), "--out", str(o / "lr")],
                                      o / "lr"),
        ("export openhlm", "--out"): (["export", "openhlm", str(d), "--out", str(o / "oh")],
                                      o / "oh"),
    }


class CheckedError(Exception):
    """The output was checked by the mechanism: the command stops here."""


def test_every_output_option_has_a_row(tmp_path):
    assert output_options() == set(rows(tmp_path)), (
        "an output option without a row here (or a row for none): "
        f"{output_options() ^ set(rows(tmp_path))}")


@pytest.mark.parametrize("option", sorted(output_options()), ids=" ".join)
def test_each_output_is_checked_by_the_mechanism_before_any_work(option, tmp_path,
                                                                 monkeypatch):
    import humi.cli
    from humi.cli import main, outputs

    argv, target = rows(tmp_path)[option]
    asked = []

    def wrapped(original):
        def check(out, *inputs, **kwargs):
            asked.append(Path(out))
            if Path(out).absolute() == target.absolute():
                raise CheckedError(out)
            return original(out, *inputs, **kwargs)
        return check

    originals = {name: getattr(outputs, name) for name in ("output_file", "output_dir")}
    for info in pkgutil.iter_modules(humi.cli.__path__):
        if info.name in ("__main__", "outputs"):  # __main__ runs the command line
            continue
        module = importlib.import_module(f"humi.cli.{info.name}")
        for name, original in originals.items():
            if getattr(module, name, None) is original:
                monkeypatch.setattr(module, name, wrapped(original))
    with (contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(
            err := io.StringIO()), pytest.raises(CheckedError)):
        main(argv)
    assert not target.exists(), f"humi {' '.join(argv)} wrote {target} before checking it"
    assert asked, err.getvalue()


def test_an_existing_file_is_replaced_only_with_force(tmp_path):
    from humi.cli import main

    out = tmp_path / "imu.npz"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(
            err := io.StringIO()):
        assert main(["telemetry", str(VIDEO), "--out", str(out)]) == 0
        first = out.read_bytes()
        assert main(["telemetry", str(VIDEO), "--out", str(out)]) == 2
        assert out.read_bytes() == first and "pass --force" in err.getvalue()
        out.write_bytes(b"stale")
        assert main(["telemetry", str(VIDEO), "--out", str(out), "--force"]) == 0
    assert out.read_bytes() == first
