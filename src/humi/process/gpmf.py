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
handler is "GoPro MET" (FFmpeg's mp4 muxer names it so for a ``bin_data`` stream), with a
1 ms time base, interleaved with the video packets in decoding order (a track written after
all video packets leaves payloads the parser cannot read).
"""

from __future__ import annotations

import fractions
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.errors import HumiError
from humi.process.telemetry import from_camera_frame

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
        raise HumiError(f"{stream.fourcc} exceeds the int16 range at scale {stream.scale}")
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


def encode_payloads(streams: list[SensorStream], device: str = "humi sample",
                    seconds_per_payload: float = 1.0) -> list[bytes]:
    """The streams cut into payloads of ``seconds_per_payload`` each, as a camera writes them."""
    duration = max(len(s.data) / s.rate for s in streams)
    payloads = []
    for i in range(int(np.ceil(duration / seconds_per_payload - 1e-9))):
        entries = [klv("DVID", "L", 4, 1, struct.pack(">I", 1)), text("DVNM", device)]
        for s in streams:
            first = round(i * seconds_per_payload * s.rate)
            stop = min(round((i + 1) * seconds_per_payload * s.rate), len(s.data))
            if stop > first:
                entries.append(_stream_entry(s, first, stop - first))
        payloads.append(nest("DEVC", entries))
    return payloads


def write_gopro_mp4(pictures: str | Path, out: str | Path, gyro: np.ndarray, gyro_rate: float,
                    accl: np.ndarray | None = None, accl_rate: float | None = None,
                    device: str = "humi sample") -> None:
    """``pictures``'s video stream and a GPMF track of ``gyro`` (and ``accl``) into ``out``.

    Sample ``i`` is at ``i / rate`` seconds of the video's presentation clock (the first
    frame's time is 0), one payload per second.
    """
    import av

    streams = [SensorStream("GYRO", "Gyroscope", "rad/s", GYRO_SCALE, np.asarray(gyro),
                            gyro_rate)]
    if accl is not None:
        streams.append(SensorStream("ACCL", "Accelerometer", "m/s\xb2", ACCL_SCALE,
                                    np.asarray(accl), accl_rate or gyro_rate))
    payloads = encode_payloads(streams, device)
    out = Path(out)
    tmp = out.with_name(out.name + ".partial.mp4")
    with av.open(str(pictures)) as src, av.open(str(tmp), "w", format="mp4") as dst:
        video = dst.add_stream_from_template(src.streams.video[0])
        met = dst.add_data_stream(codec_name="bin_data")
        met.time_base = fractions.Fraction(1, 1000)
        packets = [(float(p.dts * p.time_base), 0, p) for p in src.demux(src.streams.video[0])
                   if p.dts is not None]
        span = len(gyro) / gyro_rate
        for i, payload in enumerate(payloads):
            packet = av.Packet(payload)
            packet.pts = packet.dts = 1000 * i
            # The last payload is usually partial: its duration must say so, since GoPro's
            # parser fits the sample rate to the payload times.
            packet.duration = round(1000 * min(1.0, span - i))
            packet.time_base = met.time_base
            packets.append((float(i), 1, packet))
        for _, kind, packet in sorted(packets, key=lambda x: (x[0], x[1])):
            packet.stream = video if kind == 0 else met
            dst.mux(packet)
    tmp.replace(out)
