"""Writing GoPro telemetry: GPMF payloads and an MP4 that carries them beside a video.

The inverse of :mod:`humi.process.telemetry`, for the bundled sample session and the tests:
GYRO and ACCL (humi's camera frame) are stored the way a GoPro Max stores them, so GoPro's own
parser reads them back unchanged (to the int16 quantisation of ``SCAL``).

**GPMF** is key-length-value, big endian, 32-bit aligned: a FourCC key, a type character
(0 for a nested container), the size of one structure in bytes, a 16-bit repeat count, then
``size * repeat`` bytes of data padded to 4 bytes. A payload is one ``DEVC`` (device) holding
``DVID`` and ``DVNM`` and one ``STRM`` per sensor; a stream carries its sticky metadata
(``STMP`` the first sample's time in µs, ``TSMP`` the total samples so far, ``STNM`` its name,
``ORIN`` the axis order, ``SIUN`` its unit, ``SCAL`` the divisor) before the samples.

**The MP4**: one payload per second in a data track whose codec tag is ``gpmd`` and whose
handler is "GoPro MET", 1 ms time base, its samples at the end of the file's media data
(written box by box, :mod:`humi.synthetic.mp4_track`: PyAV 15 cannot write such a stream).

**Camera metadata** (:class:`GoProFileInfo`), as a GoPro writes it: ``creation_time`` (the
camera's local wall clock with a ``Z``), the first frame's ``timecode`` (FFmpeg writes a
``tmcd`` track for it), a GPS stream per payload (``GPSF`` fix, ``GPSU`` UTC time, ``GPS5``
samples) and the user-data GPMF block with ``CASN`` (serial) and ``MINF`` (model), added to
``moov/udta`` after muxing (FFmpeg puts ``moov`` last, so growing it moves no media data).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from humi.errors import InputError
from humi.process.telemetry import from_camera_frame
from humi.synthetic.mp4_track import append_track, gpmd_track, timecode_track

ORIN = "XzY"
"""The GoPro Max's axis order, used for everything humi writes."""


def klv(key: str, type_char: str, struct_size: int, repeat: int, data: bytes) -> bytes:
    """One GPMF entry (``type_char`` empty for a nested container)."""
    if len(key) != 4:
        raise ValueError(f"GPMF keys are four characters, not {key!r}")
    if struct_size * repeat != len(data):
        raise ValueError(f"{key}: {struct_size} x {repeat} bytes declared, {len(data)} given")
    head = key.encode("latin1") + bytes([ord(type_char) if type_char else 0, struct_size])
    return head + struct.pack(">H", repeat) + data + b"\0" * (-len(data) % 4)


def nest(key: str, children: list[bytes]) -> bytes:
    body = b"".join(children)
    return klv(key, "", 1, len(body), body)


def text(key: str, value: str) -> bytes:
    raw = value.encode("latin1")
    return klv(key, "c", 1, len(raw), raw)


@dataclass(frozen=True)
class SensorStream:
    """Samples of one 3-axis stream in humi's camera frame, at a fixed rate from time 0."""

    fourcc: str
    """"GYRO" or "ACCL"."""
    name: str
    unit: str
    scale: int
    """Stored value = round(value * scale), int16: pick it so the range fits."""
    data: np.ndarray
    rate: float


GYRO_SCALE = 939
"""rad/s * 939 in int16: up to 34.9 rad/s (the Max's own scale)."""
ACCL_SCALE = 417
"""m/s^2 * 417 in int16: up to 78 m/s^2 (the Max's scale is 418)."""


def _stream_entry(stream: SensorStream, first: int, count: int) -> bytes:
    stored = from_camera_frame(stream.data[first:first + count], ORIN)
    quantised = np.round(stored * stream.scale)
    if np.abs(quantised).max(initial=0) > 32767:
        raise InputError(f"{stream.fourcc} exceeds the int16 range at scale {stream.scale}")
    samples = quantised.astype(">i2").tobytes()
    return nest("STRM", [
        klv("STMP", "J", 8, 1, struct.pack(">Q", round(first / stream.rate * 1e6))),
        klv("TSMP", "L", 4, 1, struct.pack(">I", first + count)),
        text("STNM", stream.name),
        klv("ORIN", "c", 3, 1, ORIN.encode()),
        klv("SIUN", "c", len(stream.unit.encode("latin1")), 1, stream.unit.encode("latin1")),
        klv("SCAL", "s", 2, 1, struct.pack(">h", stream.scale)),
        klv(stream.fourcc, "s", 6, count, samples),
    ])


@dataclass(frozen=True)
class GoProFileInfo:
    """What a GoPro writes about itself besides the sensors."""

    serial: str | None = None
    """``CASN``, e.g. ``C3441325107001``."""
    model: str = "HERO11 Black"
    creation_time: str | None = None
    """Camera-local wall clock, ISO with a ``Z`` as GoPro writes it (not UTC)."""
    timecode: str | None = None
    """First frame's local time of day, ``HH:MM:SS:FF``."""
    gps_start_utc: float | None = None
    """Unix time of video time 0 by GPS; None: no fix (``GPSF`` 0)."""


def gpsu_text(unix: float) -> str:
    """``yymmddhhmmss.sss`` (UTC), GPMF's GPSU."""
    from datetime import UTC, datetime

    stamp = datetime.fromtimestamp(unix, UTC)
    return stamp.strftime("%y%m%d%H%M%S") + f".{stamp.microsecond // 1000:03d}"


def _gps_entry(info: GoProFileInfo, payload_start: float) -> bytes:
    """A GPS stream (fix, UTC time, five samples at a fixed spot) for one payload."""
    fix = 3 if info.gps_start_utc is not None else 0
    when = gpsu_text((info.gps_start_utc or 0.0) + payload_start)
    sample = struct.pack(">5l", 473_763_000, 85_417_000, 408_000, 0, 0)  # Zurich, 408 m
    return nest("STRM", [
        klv("STMP", "J", 8, 1, struct.pack(">Q", round(payload_start * 1e6))),
        text("STNM", "GPS (Lat., Long., Alt., 2D speed, 3D speed)"),
        klv("UNIT", "c", 3, 5, b"degdegm\0\0m/sm/s"),
        klv("SCAL", "l", 4, 5, struct.pack(">5l", 10_000_000, 10_000_000, 1000, 1000, 100)),
        klv("GPSF", "L", 4, 1, struct.pack(">I", fix)),
        klv("GPSU", "U", 16, 1, when.encode("latin1")),
        klv("GPSP", "S", 2, 1, struct.pack(">H", 154 if fix else 9999)),
        klv("GPS5", "l", 20, 5, sample * 5),
    ])


def encode_payloads(streams: list[SensorStream], device: str = "humi sample",
                    seconds_per_payload: float = 1.0, info: GoProFileInfo | None = None
                    ) -> list[bytes]:
    """The streams cut into payloads of ``seconds_per_payload`` each, as a camera writes them
    (with a GPS stream in each when ``info`` is given)."""
    duration = max(len(s.data) / s.rate for s in streams)
    payloads = []
    for i in range(int(np.ceil(duration / seconds_per_payload - 1e-9))):
        entries = [klv("DVID", "L", 4, 1, struct.pack(">I", 1)), text("DVNM", device)]
        for s in streams:
            first = round(i * seconds_per_payload * s.rate)
            stop = min(round((i + 1) * seconds_per_payload * s.rate), len(s.data))
            if stop > first:
                entries.append(_stream_entry(s, first, stop - first))
        if info is not None:
            entries.append(_gps_entry(info, i * seconds_per_payload))
        payloads.append(nest("DEVC", entries))
    return payloads


def _udta_gpmf(info: GoProFileInfo) -> bytes:
    """The ``GPMF`` user-data box: a DEVC with the camera's serial and model."""
    entries = [klv("DVID", "L", 4, 1, struct.pack(">I", 1)), text("DVNM", "Global Settings")]
    if info.serial:
        entries.append(text("CASN", info.serial))
    entries.append(text("MINF", info.model))
    body = nest("DEVC", entries)
    return struct.pack(">I", 8 + len(body)) + b"GPMF" + body


def _add_user_data(path: Path, box: bytes) -> None:
    """Append ``box`` to ``moov/udta`` (creating ``udta``); ``moov`` must be the last box."""
    data = bytearray(path.read_bytes())
    pos = moov = 0
    while pos + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if size < 8:
            raise InputError(f"{path.name}: unexpected MP4 box layout")
        if kind == b"moov":
            moov = pos
        pos += size
    if not moov or moov + struct.unpack(">I", data[moov:moov + 4])[0] != len(data):
        raise InputError(f"{path.name}: moov is not the last box; cannot add user data")
    pos, end = moov + 8, len(data)
    while pos + 8 <= end:
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"udta":
            data[pos + size:pos + size] = box
            data[pos:pos + 4] = struct.pack(">I", size + len(box))
            break
        pos += size
    else:
        data += struct.pack(">I", 8 + len(box)) + b"udta" + box
    data[moov:moov + 4] = struct.pack(">I", len(data) - moov)
    path.write_bytes(bytes(data))


def write_gopro_mp4(pictures: str | Path, out: str | Path, gyro: np.ndarray, gyro_rate: float,
                    accl: np.ndarray | None = None, accl_rate: float | None = None,
                    device: str = "humi sample", info: GoProFileInfo | None = None) -> None:
    """``pictures``'s video stream and a GPMF track of ``gyro`` (and ``accl``) into ``out``,
    with the camera metadata of ``info`` (see the module docstring).

    Sample ``i`` is at ``i / rate`` seconds of the video's presentation clock (the first
    frame's time is 0), one payload per second.
    """
    import av

    streams = [SensorStream("GYRO", "Gyroscope", "rad/s", GYRO_SCALE, np.asarray(gyro),
                            gyro_rate)]
    if accl is not None:
        streams.append(SensorStream("ACCL", "Accelerometer", "m/s\xb2", ACCL_SCALE,
                                    np.asarray(accl), accl_rate or gyro_rate))
    payloads = encode_payloads(streams, device, info=info)
    out = Path(out)
    tmp = out.with_name(out.name + ".partial.mp4")
    with av.open(str(pictures)) as src, av.open(str(tmp), "w", format="mp4") as dst:
        video = dst.add_stream_from_template(src.streams.video[0])
        rate = src.streams.video[0].average_rate
        if info is not None and info.creation_time:
            dst.metadata["creation_time"] = info.creation_time
        frames = 0
        for packet in src.demux(src.streams.video[0]):
            if packet.dts is not None:
                packet.stream = video
                dst.mux(packet)
                frames += 1
    span = len(gyro) / gyro_rate
    # The last payload is usually partial: its duration must say so, since GoPro's parser
    # fits the sample rate to the payload times.
    durations = [round(1000 * min(1.0, span - i)) for i in range(len(payloads))]
    append_track(tmp, gpmd_track(payloads, durations))
    if info is not None and info.timecode:
        append_track(tmp, timecode_track(info.timecode, Fraction(rate), frames))
    if info is not None:
        _add_user_data(tmp, _udta_gpmf(info))
    tmp.replace(out)
