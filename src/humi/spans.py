r"""What an episode's time span and a recording file's size may plausibly be: one rule for
every reader (``humi process``, ``humi retarget``, ``humi import``), checked before anything
is allocated for it.

* An episode spans :math:`0 < t_{stop} - t_{start} \le` :data:`MAX_EPISODE_SECONDS`
  (an hour: HuMI's tasks take seconds to minutes; a longer span is a clock error, such as a
  timestamp from another epoch, and resampling it at 50 Hz would allocate gigabytes).
* A recording file (JSON, read whole) is at most :data:`MAX_RECORDING_BYTES`: an hour at
  120 Hz of the HuMI recorder's or its offline IK's frames is under 700 MB.
"""

from __future__ import annotations

from pathlib import Path

from humi.errors import InputError

MAX_EPISODE_SECONDS = 3600.0
"""The longest plausible episode, s."""
MAX_RECORDING_BYTES = 1 << 30
"""The largest plausible recording file, bytes (1 GiB)."""


def span_problem(start: float, stop: float, limit: float = MAX_EPISODE_SECONDS) -> str | None:
    """Why ``[start, stop]`` (s) is not a plausible episode, or ``None``."""
    length = stop - start
    if not 0 < length <= limit:
        return f"implausible span: {length:.6g} s from start to end (allowed: up to {limit:g} s)"
    return None


def check_span(start: float, stop: float, where: str, limit: float = MAX_EPISODE_SECONDS
               ) -> None:
    """:class:`HumiError` naming ``where`` when :func:`span_problem` finds one."""
    problem = span_problem(start, stop, limit)
    if problem:
        raise InputError(f"{where}: {problem}")


def check_file_size(path: Path, limit: int = MAX_RECORDING_BYTES) -> None:
    """:class:`HumiError` when ``path`` is larger than a recording can be, before reading."""
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if size > limit:
        raise InputError(f"{path}: {size / 2**20:.0f} MiB, larger than a recording of an hour "
                        f"can be ({limit / 2**20:.0f} MiB); not read")
