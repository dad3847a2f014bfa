r"""Where a video roughly starts on the Unix clock: a prior for the sync, never its answer.

A GoPro knows the time in two ways, both loose:

* **GPS** (``GPSU``, UTC) when the camera has a fix: the start is ``GPSU`` of the first
  payload with a fix less that payload's start time. Good to about a second in principle,
  but GoPro's stamps wander (on ``shared/data/gopro/max-heromode.mp4`` it disagrees with
  the camera clock by 39 s).
* **The camera clock**: the first frame's ``timecode`` (time of day) on the date of the MP4
  ``creation_time``, both camera-local wall time. With the camera's UTC offset
  (``--camera-utc-offset +01:00`` or an IANA zone such as ``Europe/Zurich``) this is a Unix
  time; without one the zone is unknown and the prior only says which day
  (tolerance ±14 h, the widest UTC offsets).

:math:`\mathrm{prior} = (t_0, \pm\,\mathrm{tolerance})`: the sync ranks its candidate offsets
by it (a near tie between two correlation peaks is broken by the one the prior admits) and
skips a video whose prior window misses the tracker recording (another day's clip).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from zoneinfo import ZoneInfo

from humi.errors import InputError
from humi.process.gopro_metadata import GoProMetadata, read_gopro_metadata

GPS_TOLERANCE = 120.0
"""Seconds: how far a GPS-derived start may be from the truth."""
CLOCK_TOLERANCE = 300.0
"""Seconds: how far a camera clock with a known UTC offset may be (GoPro sets its clock
from the phone app; cameras that never paired drift by minutes)."""
UNKNOWN_ZONE_TOLERANCE = 14 * 3600.0 + CLOCK_TOLERANCE
"""Seconds: camera-local time with no UTC offset given (UTC-12 .. UTC+14)."""


@dataclass(frozen=True)
class ClockPrior:
    start: float
    """Unix time of video time 0."""
    tolerance: float
    """Seconds either side of ``start``."""
    source: str
    """``gps``, ``timecode`` or ``timecode, zone unknown``."""

    def admits(self, start: float) -> bool:
        return abs(start - self.start) <= self.tolerance

    def overlaps(self, duration: float, span: tuple[float, float]) -> bool:
        """Whether a video of ``duration`` can overlap the tracker ``span`` at all."""
        return (self.start - self.tolerance <= span[1]
                and self.start + self.tolerance + duration >= span[0])

    def outside(self, duration: float, span: tuple[float, float]) -> str | None:
        """Why a video of ``duration`` cannot belong to the tracker ``span`` (None when it
        can)."""
        if self.overlaps(duration, span):
            return None
        return (f"outside the session's span: by its {self.source} clock it starts "
                f"{format_time(self.start)} (±{self.tolerance:g} s), the trackers recorded "
                f"{format_time(span[0])} to {format_time(span[1])}; another day's clip is not "
                "matched")

    def summary(self) -> dict:
        return {"start": self.start, "tolerance_s": self.tolerance, "source": self.source}


def format_time(unix: float) -> str:
    """A Unix time as readable UTC (for messages naming candidate offsets)."""
    if not 1e8 <= abs(unix) < 1e11:  # a clock from zero, not Unix time
        return f"{unix:+.3f} s"
    return datetime.fromtimestamp(unix, UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def parse_utc_offset(text: str, local: datetime) -> timedelta:
    """``±HH:MM`` (or ``Z``), or an IANA zone evaluated at the naive ``local`` time."""
    import argparse

    from humi.parsers import fixed_utc_offset, utc_offset

    try:
        fixed = fixed_utc_offset(text)
        if fixed is not None:
            return fixed
        zone = ZoneInfo(utc_offset(text))
    except argparse.ArgumentTypeError as exc:
        raise InputError(f"camera UTC offset: {exc}") from None
    offset = local.replace(tzinfo=zone).utcoffset()
    return offset if offset is not None else timedelta(0)


def _camera_local_start(meta: GoProMetadata) -> datetime | None:
    """First-frame wall time: the timecode on the creation date (naive, camera-local)."""
    if not meta.creation_time:
        return None
    try:
        created = datetime.fromisoformat(meta.creation_time.replace("Z", "")[:26])
    except ValueError:
        return None
    created = created.replace(tzinfo=None)
    if not meta.timecode:
        return created
    m = re.fullmatch(r"(\d\d):(\d\d):(\d\d)[:;.](\d\d)", meta.timecode.strip())
    if m is None:
        return created
    hh, mm, ss, ff = (int(g) for g in m.groups())
    start = created.replace(hour=hh, minute=mm, second=ss, microsecond=0)
    start += timedelta(seconds=ff / (meta.frame_rate or 30.0))
    # creation_time is written when the file is closed: a clip over midnight began the day
    # before.
    if start > created + timedelta(hours=1):
        start -= timedelta(days=1)
    return start


def video_prior(video: Path, gps_start_utc: float | None,
                camera_utc_offset: str | None = None) -> ClockPrior | None:
    """The loose start-time prior of a GoPro file (its GPS time, else its metadata's
    timecode); a telemetry ``.npz`` has no metadata, so only its GPS time counts."""
    meta = (GoProMetadata(None, None, None, None, None, None) if video.suffix == ".npz"
            else read_gopro_metadata(video))
    return video_start_prior(meta, gps_start_utc, camera_utc_offset)


def video_start_prior(meta: GoProMetadata, gps_start_utc: float | None,
                      camera_utc_offset: str | None = None) -> ClockPrior | None:
    """The loose Unix start of a video (see the module docstring); None if it says nothing."""
    if gps_start_utc is not None:
        return ClockPrior(gps_start_utc, GPS_TOLERANCE, "gps")
    local = _camera_local_start(meta)
    if local is None:
        return None
    if camera_utc_offset is None:
        naive = local.replace(tzinfo=UTC).timestamp()
        return ClockPrior(naive, UNKNOWN_ZONE_TOLERANCE, "timecode, zone unknown")
    offset = parse_utc_offset(camera_utc_offset, local)
    utc = (local - offset).replace(tzinfo=UTC).timestamp()
    return ClockPrior(utc, CLOCK_TOLERANCE, "timecode")
