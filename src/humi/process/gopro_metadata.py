"""What a GoPro MP4 says about itself: camera serial and model, clocks, chapter naming.

* **Serial and model**: GoPro writes a GPMF block into the MP4's user data
  (``moov/udta/GPMF``): ``CASN`` the camera serial, ``MINF`` the model. The block is found by
  walking the MP4 boxes (size, type; 64-bit sizes and size 0 = to the end handled) and
  parsed with GoPro's own parser.
* **Clocks**: the MP4 ``creation_time`` (the camera's local wall clock, written with a ``Z``
  though it is not UTC) and the ``timecode`` of the first frame (local time of day,
  ``HH:MM:SS:FF`` at the video's frame rate). GPS time (``GPSU``) comes with the telemetry
  (:attr:`humi.process.telemetry.Telemetry.gps_start_utc`).
* **Chapters**: GoPro splits a long recording into files ``GXccnnnn.MP4`` (HERO6 and later;
  ``GH`` for AVC on some models), chapter ``cc`` = 01, 02, ... of recording ``nnnn``; older
  cameras name the first chapter ``GOPRnnnn.MP4`` and the others ``GPccnnnn.MP4``. Chapters
  of one recording follow each other on one clock.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.errors import InputError

_CHAPTER = re.compile(r"^(?:(G[XHLS])(\d\d)(\d{4})|(GOPR)(\d{4})|(GP)(\d\d)(\d{4}))\.MP4$",
                      re.IGNORECASE)


@dataclass(frozen=True)
class ChapterName:
    """A GoPro file name taken apart."""

    recording: str
    """Recording number, the last four digits (the key chapters share)."""
    chapter: int
    """1 for the first file of a recording."""
    family: str
    """``GX``/``GH``/... or ``GOPRO`` for the GOPR/GP naming."""


def parse_chapter_name(name: str) -> ChapterName | None:
    """The recording and chapter of a GoPro file name; None for another name."""
    m = _CHAPTER.match(Path(name).name)
    if m is None:
        return None
    if m.group(1):
        return ChapterName(m.group(3), int(m.group(2)), m.group(1).upper())
    if m.group(4):
        return ChapterName(m.group(5), 1, "GOPRO")
    return ChapterName(m.group(8), int(m.group(7)) + 1, "GOPRO")


@dataclass(frozen=True)
class GoProMetadata:
    serial: str | None
    """Camera serial (``CASN``), None if the file has no GoPro user data."""
    model: str | None
    creation_time: str | None
    """The MP4 ``creation_time`` as written (camera-local wall clock)."""
    timecode: str | None
    """Time of day of the first frame, ``HH:MM:SS:FF`` (camera-local)."""
    frame_rate: float | None
    firmware: str | None


def read_gopro_metadata(path: str | Path) -> GoProMetadata:
    """Serial, model, creation time, timecode, frame rate and firmware of an MP4."""
    import av

    path = Path(path)
    try:
        container = av.open(str(path))
    except av.error.FFmpegError as exc:
        raise InputError(f"{path.name}: not a readable MP4 ({exc})") from None
    with container:
        meta = dict(container.metadata)
        timecode, rate = meta.get("timecode"), None
        for stream in container.streams:
            timecode = timecode or stream.metadata.get("timecode")
            if stream.type == "video" and rate is None and stream.average_rate:
                rate = float(stream.average_rate)
        creation = meta.get("creation_time")
    udta = _udta_gpmf(path)
    return GoProMetadata(udta.get("CASN"), udta.get("MINF"), creation, timecode, rate,
                         meta.get("firmware"))


def _boxes(data: bytes, start: int, end: int):
    """(type, payload start, payload end) of the MP4 boxes in ``data[start:end]``."""
    pos = start
    while pos + 8 <= end:
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        head = 8
        if size == 1:
            if pos + 16 > end:
                return
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
            head = 16
        elif size == 0:
            size = end - pos
        if size < head or pos + size > end:
            return  # a truncated box: stop, never read past it
        yield kind.decode("latin1"), pos + head, pos + size
        pos += size


def _read_moov(path: Path) -> bytes | None:
    """The ``moov`` box's payload, read without loading the (large) media data."""
    with path.open("rb") as fh:
        fh.seek(0, 2)
        length = fh.tell()
        pos = 0
        while pos + 8 <= length:
            fh.seek(pos)
            head = fh.read(16)
            size, kind = struct.unpack(">I4s", head[:8])
            offset = 8
            if size == 1:
                size, offset = struct.unpack(">Q", head[8:16])[0], 16
            elif size == 0:
                size = length - pos
            if size < offset:
                return None
            if kind == b"moov":
                fh.seek(pos + offset)
                return fh.read(size - offset)
            pos += size
    return None


def _udta_gpmf(path: Path) -> dict[str, str]:
    """Text entries (CASN, MINF, ...) of the GoPro GPMF block in ``moov/udta``."""
    moov = _read_moov(path)
    if moov is None:
        return {}
    for kind, a, b in _boxes(moov, 0, len(moov)):
        if kind != "udta":
            continue
        for sub, c, d in _boxes(moov, a, b):
            if sub == "GPMF":
                return _gpmf_texts(moov[c:d])
    return {}


def _gpmf_texts(block: bytes) -> dict[str, str]:
    import py_gpmf_parser as gp

    block += b"\0" * (-len(block) % 4)
    words = np.frombuffer(block, dtype=np.uint32).copy()
    ok = gp.GPMF_ERROR.GPMF_OK
    ret, stream = gp.GPMF_Init(words, int(words.nbytes))
    out: dict[str, str] = {}
    if ret != ok:
        return out
    while gp.GPMF_Next(stream, gp.GPMF_RECURSE_LEVELS) == ok:
        key = gp.GPMF_Key(stream).to_bytes(4, "little").decode("latin1")
        if key in ("CASN", "MINF") and chr(gp.GPMF_Type(stream) or 32) == "c":
            size = gp.GPMF_StructSize(stream) * gp.GPMF_Repeat(stream)
            text = gp.GPMF_RawData(stream)[:size].rstrip(b"\0").decode("latin1", "replace")
            out.setdefault(key, text.strip())
    return out
