"""Argument types shared by the subcommands of every stage."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from humi.errors import HumiError


def _checked(text: str, kind: type, ok: Callable[[float], bool], what: str):
    """``text`` as a ``kind`` (int or float) for which ``ok`` holds, else an argparse error
    saying it ``what``."""
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"must be {what}: {text!r}")
    return value


def positive_float(text: str) -> float:
    return _checked(text, float, lambda v: v > 0, "positive")


def finite_float(text: str) -> float:
    return _checked(text, float, lambda v: True, "finite")


def nonnegative_float(text: str) -> float:
    return _checked(text, float, lambda v: v >= 0, "0 or more")


def unit_fraction(text: str) -> float:
    return _checked(text, float, lambda v: 0.0 <= v <= 1.0, "a fraction in [0, 1]")


def positive_int(text: str) -> int:
    return _checked(text, int, lambda v: v > 0, "a positive whole number")


def nonnegative_int(text: str) -> int:
    return _checked(text, int, lambda v: v >= 0, "a whole number, 0 or more")


def rate_hz(text: str) -> float:
    """A sampling rate in (0, 1000] Hz (motions run at 50; beyond 1 kHz is a typo, and
    would fill memory)."""
    return _checked(text, float, lambda v: 0 < v <= 1000, "in (0, 1000] Hz")


def tcp_port(text: str) -> int:
    """A port to serve on; 0 lets the system pick a free one."""
    return _checked(text, int, lambda v: 0 <= v <= 65535, "in 0..65535")


def port_number(text: str) -> int:
    """A TCP port that leaves room for the next one (the robot's state port)."""
    return _checked(text, int, lambda v: 1 <= v <= 65534, "in 1..65534")



def output_file(out: Path, *inputs: Path | None) -> Path:
    """Check, before any work, that ``out`` can be written as a file: its directory exists
    and is writable, it is not a directory, and it is none of ``inputs`` (writing it would
    destroy the input). Raises :class:`HumiError` naming the problem."""
    _not_an_input(out, inputs)
    if out.is_dir():
        raise HumiError(f"{out} is a directory; name a file to write")
    _writable_parent(out)
    return out


def output_dir(out: Path, *inputs: Path | None) -> Path:
    """As :func:`output_file`, for an output directory (created later if missing)."""
    _not_an_input(out, inputs)
    if out.exists() and not out.is_dir():
        raise HumiError(f"{out} is a file; name a directory to write into")
    _writable_parent(out)
    return out


def _not_an_input(out: Path, inputs: tuple[Path | None, ...]) -> None:
    for src in inputs:
        if src is not None and (out.absolute() == src.absolute() or (
                out.exists() and src.exists() and out.resolve() == src.resolve())):
            raise HumiError(f"the output {out} is the input {src}: writing it would destroy "
                            "the input; choose another output")


def _writable_parent(out: Path) -> None:
    import os

    parent = out.absolute().parent
    if not parent.is_dir():
        above = next((p for p in parent.parents if p.exists()), None)
        if parent.exists() or (above is not None and not above.is_dir()):
            raise HumiError(f"cannot write {out}: {parent if parent.exists() else above} is "
                            "not a directory")
        raise HumiError(f"cannot write {out}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise HumiError(f"cannot write {out}: the directory {parent} is not writable")
    if out.exists() and not os.access(out, os.W_OK):
        raise HumiError(f"cannot write {out}: the file is read-only")
