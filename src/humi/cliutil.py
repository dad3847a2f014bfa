"""Argument types shared by the subcommands of every stage."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def _checked(text: str, kind: type, ok: Callable[[float], bool], what: str):
    """``text`` as a ``kind`` (int or float) for which ``ok`` holds, else an argparse error
    saying it ``what``."""
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"must be {what}: {text!r}")
    return value


def positive_float(text: str) -> float:
    return _checked(text, float, lambda v: v > 0, "positive")


def fraction(text: str) -> float:
    """A number in [0, 1]."""
    return _checked(text, float, lambda v: 0.0 <= v <= 1.0, "in [0, 1]")


def port_number(text: str) -> int:
    """A TCP port that leaves room for the next one (the robot's state port)."""
    return _checked(text, int, lambda v: 1 <= v <= 65534, "in 1..65534")
