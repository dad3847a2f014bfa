"""Value parsers for options and config fields: ``text`` to a checked number, or an
:class:`argparse.ArgumentTypeError` saying what was wrong. Every layer may use them (the configs
name them as their fields' parsers); the command line renders the error."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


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


def fixed_utc_offset(text: str):
    """``±HH:MM`` (``±HH``, ``±HHMM``; ``Z`` or ``UTC`` for zero) as a ``timedelta`` within
    -12:00 .. +14:00, or ``None`` where ``text`` has not that form (a zone name, say)."""
    import re
    from datetime import timedelta

    text = text.strip()
    if text.upper() in ("Z", "UTC"):
        return timedelta(0)
    m = re.fullmatch(r"([+-])(\d{1,2}):?(\d{2})?", text)
    if not m:
        return None
    sign = -1 if m.group(1) == "-" else 1
    hours, minutes = int(m.group(2)), int(m.group(3) or 0)
    offset = sign * timedelta(hours=hours, minutes=minutes)
    if minutes >= 60 or not timedelta(hours=-12) <= offset <= timedelta(hours=14):
        raise argparse.ArgumentTypeError(f"UTC offset {text!r} out of range (-12:00 .. +14:00, "
                                         "minutes under 60)")
    return offset


def utc_offset(text: str) -> str:
    """A clock's UTC offset as given, checked: ``±HH:MM`` in range (:func:`fixed_utc_offset`)
    or a known IANA time zone (``Europe/Zurich``)."""
    if fixed_utc_offset(text) is not None:
        return text.strip()
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

    try:
        ZoneInfo(text.strip())
    except (ZoneInfoNotFoundError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r}: neither ±HH:MM nor a known IANA time zone "
                                         "(e.g. +01:00, Europe/Zurich)") from None
    return text.strip()


def host_list(text: str) -> tuple[str, ...]:
    """``HOST[,HOST...]``: host names, commas between, no blanks."""
    hosts = tuple(h.strip() for h in text.split(","))
    if not hosts or any(not h or " " in h for h in hosts):
        raise argparse.ArgumentTypeError(f"must be HOST[,HOST...]: {text!r}")
    return hosts
