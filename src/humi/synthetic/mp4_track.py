"""Tracks appended to an MP4 box by box: GoPro's timed metadata (GPMF) and a timecode.

GoPro keeps its telemetry in a ``meta`` track whose handler is "GoPro MET" and whose samples
(``gpmd``) are one GPMF payload each, about one a second. PyAV 15 (the release lerobot runs
on) cannot open such a stream for writing (it has no ``bin_data`` data codec), so humi writes
the track itself, the boxes as FFmpeg's mp4 muxer and GoPro's cameras lay them out. Nor
does PyAV 15 write the ``tmcd`` timecode track of a remuxed video (FFmpeg needs a frame
rate on the stream that PyAV 15 cannot set), so that track is written the same way:

``trak`` = ``tkhd`` (track id, duration in the movie's timescale), ``edts/elst`` (the track
from time 0), ``mdia`` = ``mdhd`` (timescale, duration), ``hdlr`` (``meta`` "GoPro MET", or
``tmcd`` "TimeCodeHandler"),
``minf`` = the media header (GPMF: ``gmhd`` with ``gmin``, ``text``, ``gpmd``; timecode:
``nmhd``), ``dinf/dref`` (data in this file), ``stbl`` = ``stsd`` (one ``gpmd`` or ``tmcd``
entry), ``stts`` (each sample's duration), ``stsc`` (one sample a chunk), ``stsz`` (sizes),
``stco`` (or ``co64``: offsets).

The samples go at the end of the media data in front of ``moov``, whose ``mdat`` grows
(GoPro's parser does not read a second ``mdat``); ``moov`` must be the file's last box (what
PyAV writes without fast start), so the video's own offsets stay as they are.
``mvhd``'s next track id and duration are updated.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from humi.errors import InputError

MATRIX = struct.pack(">9I", 0x10000, 0, 0, 0, 0x10000, 0, 0, 0, 0x40000000)
"""The identity transform of tkhd."""
GMHD = bytes.fromhex(
    "00000058676d686400000018676d696e000000000040800080008000000000000000002c74657874"
    "0001000000000000000000000000000000010000000000000000000000000000400000000000000c"
    "67706d6400000000")
"""The generic media header of a GoPro MET track (``gmin``, QuickTime's ``text`` header,
an empty ``gpmd``), byte for byte as FFmpeg's mp4 muxer and GoPro's cameras write it."""


def box(kind: bytes, *payload: bytes) -> bytes:
    """An MP4 box: 32-bit size, four-character type, payload."""
    body = b"".join(payload)
    return struct.pack(">I4s", 8 + len(body), kind) + body


def full_box(kind: bytes, version: int, flags: int, *payload: bytes) -> bytes:
    """A box with ISO BMFF's version and flags."""
    return box(kind, struct.pack(">I", (version << 24) | flags), *payload)


def top_level_boxes(data: bytes | bytearray) -> list[tuple[bytes, int, int]]:
    """``(type, start, size)`` of the file's top-level boxes."""
    out, pos = [], 0
    while pos + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if size == 1:
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
        elif size == 0:
            size = len(data) - pos
        if size < 8:
            raise InputError(f"unexpected MP4 box layout at byte {pos}")
        out.append((kind, pos, size))
        pos += size
    return out


@dataclass(frozen=True)
class Track:
    """What a track holds: its handler, media header, one sample entry, its timescale and
    its samples with their durations (in that timescale)."""

    handler: bytes
    handler_name: bytes
    media_header: bytes
    sample_entry: bytes
    timescale: int
    samples: list[bytes]
    durations: list[int]
    language: int = 0x55C4  # "und"


def gpmd_track(samples: list[bytes], durations_ms: list[int]) -> Track:
    """A GoPro MET track: one GPMF payload a sample, at times 0, d0, d0 + d1, ... ms."""
    return Track(b"meta", b"GoPro MET", GMHD, box(b"gpmd", bytes(6), struct.pack(">H", 1),
                                                    bytes(4)), 1000, samples, durations_ms)


def timecode_track(timecode: str, rate: Fraction, frames: int) -> Track:
    """A ``tmcd`` track: the first frame's ``HH:MM:SS:FF`` at ``rate`` frames a second (one
    sample, the frame number since midnight, lasting the video's ``frames``), which is how
    FFmpeg and GoPro store a video's start time of day."""
    try:
        h, m, sec, ff = (int(x) for x in timecode.replace(";", ":").split(":"))
    except ValueError:
        raise InputError(f"timecode {timecode!r}: use HH:MM:SS:FF") from None
    per_second = round(rate)
    number = ((h * 60 + m) * 60 + sec) * per_second + ff
    entry = box(b"tmcd", bytes(6), struct.pack(">H", 1), bytes(4),
                struct.pack(">IIIB3x", 0, rate.numerator, rate.denominator, per_second))
    return Track(b"tmcd", b"TimeCodeHandler", full_box(b"nmhd", 0, 0), entry,
                 rate.numerator, [struct.pack(">I", number)], [frames * rate.denominator], 0)


def append_track(path: str | Path, track: Track) -> None:
    """Append ``track`` to the MP4 at ``path``, in place (see the module docstring)."""
    path = Path(path)
    if len(track.samples) != len(track.durations) or not track.samples:
        raise InputError(f"{path.name}: a track needs one duration per sample")
    data = bytearray(path.read_bytes())
    boxes = top_level_boxes(data)
    if not boxes or boxes[-1][0] != b"moov":
        raise InputError(f"{path.name}: moov is not the last box; cannot add a track")
    _, moov_at, moov_size = boxes[-1]
    moov = bytes(data[moov_at:moov_at + moov_size])
    offsets, at = [], moov_at
    for sample in track.samples:
        offsets.append(at)
        at += len(sample)
    head = bytearray(data[:moov_at])
    kind, mdat_at, mdat_size = boxes[-2] if len(boxes) > 1 else (b"", 0, 0)
    if kind != b"mdat" or struct.unpack(">I", head[mdat_at:mdat_at + 4])[0] != mdat_size:
        raise InputError(f"{path.name}: no 32-bit mdat in front of moov; cannot add a track")
    if mdat_size + at - moov_at >= 2**32:
        raise InputError(f"{path.name}: over 4 GB of media data; cannot add a track")
    # The samples join the video's media data (GoPro's parser reads one mdat).
    struct.pack_into(">I", head, mdat_at, mdat_size + at - moov_at)
    moov = _with_track(moov, offsets, track, path.name)
    path.write_bytes(bytes(head) + b"".join(track.samples) + moov)


def _with_track(moov: bytes, offsets: list[int], track: Track, name: str) -> bytes:
    children = moov[8:]
    at = children.find(b"mvhd") - 4
    if at < 0:
        raise InputError(f"{name}: no mvhd in moov")
    mvhd = bytearray(children[at:at + struct.unpack(">I", children[at:at + 4])[0]])
    version = mvhd[8]
    # timescale and duration follow creation and modification times (4 or 8 bytes each)
    ts_at = 20 if version == 0 else 28
    timescale = struct.unpack(">I", mvhd[ts_at:ts_at + 4])[0]
    dur_fmt, dur_at = (">I", ts_at + 4) if version == 0 else (">Q", ts_at + 4)
    movie_duration = struct.unpack(dur_fmt, mvhd[dur_at:dur_at + struct.calcsize(dur_fmt)])[0]
    next_id = struct.unpack(">I", mvhd[-4:])[0]
    media_duration = int(sum(track.durations))
    track_duration = round(media_duration * timescale / track.timescale)
    struct.pack_into(dur_fmt, mvhd, dur_at, max(movie_duration, track_duration))
    struct.pack_into(">I", mvhd, len(mvhd) - 4, next_id + 1)
    trak = _trak(next_id, track_duration, media_duration, offsets, track)
    children = children[:at] + bytes(mvhd) + children[at + len(mvhd):]
    # After the other tracks, before the user data (GoPro's parser reads the tracks that
    # come before it).
    udta = [start for kind, start, _ in top_level_boxes(children) if kind == b"udta"]
    cut = udta[0] if udta else len(children)
    return box(b"moov", children[:cut], trak, children[cut:])


def _trak(track_id: int, track_duration: int, media_duration: int, offsets: list[int],
          track: Track) -> bytes:
    tkhd = full_box(b"tkhd", 0, 2, struct.pack(">IIIII", 0, 0, track_id, 0, track_duration),
                    bytes(8), struct.pack(">hhhH", 0, 0, 0, 0), MATRIX, struct.pack(">II", 0, 0))
    elst = full_box(b"elst", 0, 0, struct.pack(">IIiI", 1, track_duration, 0, 0x10000))
    mdhd = full_box(b"mdhd", 0, 0, struct.pack(">IIIIHH", 0, 0, track.timescale,
                                               media_duration, track.language, 0))
    hdlr = full_box(b"hdlr", 0, 0, struct.pack(">I4s", 0, track.handler), bytes(12),
                    track.handler_name + b"\0")
    dinf = box(b"dinf", full_box(b"dref", 0, 0, struct.pack(">I", 1), full_box(b"url ", 0, 1)))
    stts_rows = _runs(track.durations)
    stbl = box(b"stbl",
               full_box(b"stsd", 0, 0, struct.pack(">I", 1), track.sample_entry),
               full_box(b"stts", 0, 0, struct.pack(">I", len(stts_rows)),
                        *(struct.pack(">II", n, d) for n, d in stts_rows)),
               full_box(b"stsc", 0, 0, struct.pack(">IIII", 1, 1, 1, 1)),
               full_box(b"stsz", 0, 0, struct.pack(">II", 0, len(track.samples)),
                        *(struct.pack(">I", len(s)) for s in track.samples)),
               _chunk_offsets(offsets))
    minf = box(b"minf", track.media_header, dinf, stbl)
    return box(b"trak", tkhd, box(b"edts", elst), box(b"mdia", mdhd, hdlr, minf))


def _runs(durations: list[int]) -> list[tuple[int, int]]:
    """``stts`` rows: (count, duration) for each run of equal durations."""
    rows: list[tuple[int, int]] = []
    for d in durations:
        if rows and rows[-1][1] == d:
            rows[-1] = (rows[-1][0] + 1, d)
        else:
            rows.append((1, int(d)))
    return rows


def _chunk_offsets(offsets: list[int]) -> bytes:
    if max(offsets) < 2**32:
        return full_box(b"stco", 0, 0, struct.pack(">I", len(offsets)),
                        *(struct.pack(">I", o) for o in offsets))
    return full_box(b"co64", 0, 0, struct.pack(">I", len(offsets)),
                    *(struct.pack(">Q", o) for o in offsets))
