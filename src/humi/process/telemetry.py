"""GoPro telemetry: GYRO and ACCL from the GPMF track of an MP4, on the video's clock.

Parser: **py-gpmf-parser**, Python bindings of GoPro's own reference C parser (gpmf-parser).
It was chosen over telemetry-parser because it (a) exposes the MP4 track's payload timing and
GoPro's sample-rate estimate (``GetGPMFSampleRate``, a fit over all payloads, aligned to the
shutter), which is what puts samples on the video's presentation clock, (b) reads raw GPMF
payloads as well as MP4s, and (c) gives the stream metadata (``ORIN``, ``STNM``) needed to
express every camera model's axes in one frame. telemetry-parser normalises axes too but reads
no raw payloads and hides the timing model.

**Camera frame.** GoPro firmware names the stored axes in two ways. Older streams say it in
their name: ``Gyroscope (z,x,y)`` and ``Accelerometer (up/down, right/left, forward/back)``
(HERO5, HERO6, Fusion); newer ones carry ``ORIN``, one letter per stored channel, lower case
for a negated axis (GoPro Max ``XzY``; HERO6 with newer firmware ``YxZ``). humi's camera
frame is the one of the older names: **x = right/left, y = forward/back, z = up/down**. The
``ORIN`` letters live in another labelling; the HERO6, which appears in both forms in
``shared/data/gopro``, ties them together (its first stored channel is up/down in both):
ORIN Y is up/down, ORIN Z forward/back and ORIN X the negated right/left axis, a proper
rotation. Every camera model's GYRO and ACCL come out in humi's frame; the synchronisation
step then estimates the camera-to-tracker rotation in it.

**Timing.** Sample ``i`` of a stream is at ``start + i / rate`` seconds of the video's
presentation clock (GoPro's fit). The span is checked against the payload timing and the video
duration, and a disagreement over 2% is reported in ``Telemetry.warnings`` (the two PyPI
parsers disagree on some HERO5 files). A raw payload has no video clock: it is taken to span
one second (GoPro writes one payload per second) and its times start at 0.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from datetime import UTC
from pathlib import Path

import numpy as np

from humi.errors import HumiError, InputError
from humi.io import load_npz, save_npz_atomic
from humi.schema import check_schema

SCHEMA = "humi.telemetry/1"
_AXES = "XYZ"
# Axis words of older GPMF stream names, matched to the letters the same cameras' GYRO
# names use ("Gyroscope (z,x,y)" beside "Accelerometer (up/down, right/left, forward/back)").
_WORDS = {"up/down": "z", "right/left": "x", "forward/back": "y"}


@dataclass(frozen=True)
class IMUStream:
    """One 3-axis sensor stream in the camera frame."""

    time: np.ndarray
    """(N,) seconds on the video clock."""
    data: np.ndarray
    """(N, 3) rad/s for GYRO, m/s^2 for ACCL."""
    rate: float
    axis_order: str
    """How stored channels map to camera axes: an ORIN string, or ``name:`` and the letters of
    the stream name (see :func:`to_camera_frame`)."""


@dataclass(frozen=True)
class Telemetry:
    """What a GoPro file says about its own motion."""

    source: str
    camera: str
    gyro: IMUStream
    accl: IMUStream | None
    frame_times: np.ndarray | None
    """(F,) presentation times of the video frames, seconds (None for a raw payload)."""
    warnings: tuple[str, ...] = field(default_factory=tuple)
    gps_start_utc: float | None = None
    """Unix time (UTC) of video time 0 by the camera's GPS (``GPSU`` of the first payload
    with a 2D/3D fix, less that payload's start on the video clock); None without a fix.
    Loose (GoPro stamps GPSU to about a second; see :mod:`humi.process.clock_prior`)."""

    @property
    def duration(self) -> float | None:
        if self.frame_times is None or len(self.frame_times) < 2:
            return None
        return float(self.frame_times[-1] - self.frame_times[0] + np.median(
            np.diff(self.frame_times)))

    def save(self, path: str | Path) -> None:
        arrays = {
            "schema": np.array(SCHEMA),
            "source": np.array(self.source),
            "camera": np.array(self.camera),
            "gyro_time": self.gyro.time,
            "gyro": self.gyro.data,
            "gyro_rate": np.array(self.gyro.rate),
            "gyro_axis_order": np.array(self.gyro.axis_order),
            "warnings": np.array(self.warnings, dtype=str),
        }
        if self.accl is not None:
            arrays.update(accl_time=self.accl.time, accl=self.accl.data,
                          accl_rate=np.array(self.accl.rate),
                          accl_axis_order=np.array(self.accl.axis_order))
        if self.frame_times is not None:
            arrays["frame_times"] = self.frame_times
        if self.gps_start_utc is not None:
            arrays["gps_start_utc"] = np.array(self.gps_start_utc)
        save_npz_atomic(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Telemetry:
        d = load_npz(path, ("gyro", "gyro_time", "gyro_rate", "gyro_axis_order"),
                     "telemetry file")
        if "schema" in d:
            check_schema(str(d["schema"]), SCHEMA, path, "a humi telemetry file",
                         "extract it anew with humi telemetry")
        try:
            gyro = IMUStream(d["gyro_time"], d["gyro"], float(d["gyro_rate"]),
                             str(d["gyro_axis_order"]))
            accl = (IMUStream(d["accl_time"], d["accl"], float(d["accl_rate"]),
                              str(d["accl_axis_order"])) if "accl" in d else None)
            gps = float(d["gps_start_utc"]) if "gps_start_utc" in d else None
            return cls(str(d["source"]), str(d["camera"]), gyro, accl, d.get("frame_times"),
                       tuple(str(w) for w in d["warnings"]), gps)
        except (ValueError, KeyError) as exc:
            raise InputError(f"{path}: not a readable telemetry file ({exc})") from None


# ORIN labels to humi's camera frame (see the module docstring): humi x = -ORIN X,
# humi y = ORIN Z, humi z = ORIN Y.
_ORIN_TO_HUMI = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


def to_camera_frame(stored: np.ndarray, axis_order: str) -> np.ndarray:
    """Map ``(N, 3)`` stored channels to humi's camera frame.

    ``axis_order`` is an ORIN string (``XzY``) or, prefixed with ``name:``, the letters of an
    older stream name (``name:ZXY`` for ``Gyroscope (z,x,y)``), which are humi's own axes.
    """
    named = axis_order.startswith("name:")
    letters = axis_order[5:] if named else axis_order
    if len(letters) != 3 or {c.upper() for c in letters} != set(_AXES):
        raise InputError(f"unusable axis order {axis_order!r} (expected a permutation of XYZ)")
    out = np.empty_like(stored, dtype=float)
    for channel, letter in enumerate(letters):
        out[:, _AXES.index(letter.upper())] = stored[:, channel] * (1.0 if letter.isupper()
                                                                   else -1.0)
    return out if named else out @ _ORIN_TO_HUMI.T


def from_camera_frame(camera: np.ndarray, axis_order: str) -> np.ndarray:
    """The inverse of :func:`to_camera_frame`: ``(N, 3)`` camera-frame vectors as the stored
    channels of a stream with that axis order (used to write GPMF)."""
    named = axis_order.startswith("name:")
    letters = axis_order[5:] if named else axis_order
    if len(letters) != 3 or {c.upper() for c in letters} != set(_AXES):
        raise InputError(f"unusable axis order {axis_order!r} (expected a permutation of XYZ)")
    labelled = np.asarray(camera, dtype=float) if named else np.asarray(camera) @ _ORIN_TO_HUMI
    out = np.empty_like(labelled)
    for channel, letter in enumerate(letters):
        out[:, channel] = labelled[:, _AXES.index(letter.upper())] * (1.0 if letter.isupper()
                                                                      else -1.0)
    return out


def _axis_order(orin: str | None, name: str | None) -> str:
    if orin:
        return orin
    if name and "(" in name and ")" in name:
        inside = name[name.index("(") + 1 : name.index(")")]
        parts = [p.strip().lower() for p in inside.split(",")]
        # Older firmware names the order: "Gyroscope (z,x,y)", or in words for the
        # accelerometer of the same cameras, "(up/down, right/left, forward/back)".
        letters = "".join(_WORDS.get(p, p) for p in parts).upper()
        if len(letters) == 3 and set(letters) == set(_AXES):
            return "name:" + letters
    raise InputError(f"the GPMF stream {name!r} carries no ORIN and no axis order in its name")


def _fourcc(key: int) -> str:
    return key.to_bytes(4, "little").decode("latin1")


def parse_gpsu(text: str) -> float:
    """Unix time of a GPMF ``GPSU`` string, ``yymmddhhmmss.sss`` in UTC."""
    from datetime import datetime

    try:
        stamp = datetime.strptime(text.strip()[:12], "%y%m%d%H%M%S").replace(
            tzinfo=UTC)
        fraction = float("0" + text.strip()[12:]) if len(text.strip()) > 12 else 0.0
    except ValueError:
        raise InputError(f"unreadable GPSU time {text!r}") from None
    return stamp.timestamp() + fraction


def _parse_payload(words: np.ndarray) -> tuple[dict[str, list[tuple[np.ndarray, str]]], str]:
    """Scaled GYRO/ACCL blocks (with their axis order) and the device name of one payload;
    a GPS time, where the payload has one with a fix, as the block ``"GPSU"``."""
    import py_gpmf_parser as gp

    ok = gp.GPMF_ERROR.GPMF_OK
    ret, stream = gp.GPMF_Init(words, int(words.nbytes))
    if ret != ok:
        raise InputError(f"not a GPMF payload (parser error {ret})")
    blocks: dict[str, list[tuple[np.ndarray, str]]] = {"GYRO": [], "ACCL": []}
    sticky: dict[str, str] = {}
    device = ""
    while gp.GPMF_Next(stream, gp.GPMF_RECURSE_LEVELS) == ok:
        key = _fourcc(gp.GPMF_Key(stream))
        if key == "STRM":
            sticky = {}
        elif key == "GPSF":
            sticky["GPSF"] = str(int.from_bytes(gp.GPMF_RawData(stream)[:4], "big"))
        elif key == "GPSU" and int(sticky.get("GPSF", "0")) >= 2:
            raw = gp.GPMF_RawData(stream)[:16].decode("latin1", "replace")
            with contextlib.suppress(HumiError):
                blocks.setdefault("GPSU", []).append((np.array([parse_gpsu(raw)]), ""))
        elif key in ("ORIN", "STNM", "DVNM", "MINF"):
            size = gp.GPMF_StructSize(stream) * gp.GPMF_Repeat(stream)
            text = gp.GPMF_RawData(stream)[:size].rstrip(b"\0").decode("latin1", "replace")
            sticky[key] = text
            if key in ("DVNM", "MINF") and (not device or key == "MINF"):
                device = text
        elif key in blocks:
            samples = gp.GPMF_Repeat(stream)
            elements = gp.GPMF_ElementsInStruct(stream)
            if samples == 0 or elements != 3:
                continue
            ret, data = gp.GPMF_ScaledData(
                stream, samples * elements * 8, 0, samples, gp.GPMF_SampleType.DOUBLE
            )
            if ret != ok:
                raise InputError(f"cannot scale the {key} samples (parser error {ret})")
            values = np.asarray(data[: samples * elements], dtype=float).reshape(samples, 3)
            blocks[key].append((values, _axis_order(sticky.get("ORIN"), sticky.get("STNM"))))
    return blocks, device


def _stream(blocks: list[tuple[np.ndarray, str]], start: float, rate: float, key: str
            ) -> IMUStream:
    orders = {order for _, order in blocks}
    if len(orders) != 1:
        raise InputError(f"the {key} axis order changes within the file: {sorted(orders)}")
    order = orders.pop()
    data = to_camera_frame(np.concatenate([b for b, _ in blocks]), order)
    time = start + np.arange(len(data)) / rate
    return IMUStream(time, data, float(rate), order)


def read_telemetry(path: str | Path) -> Telemetry:
    """GYRO (and ACCL) of a GoPro MP4 or a raw GPMF payload; see the module docstring."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with path.open("rb") as fh:
        head = fh.read(8)
    if head[:4] == b"DEVC":
        return _read_raw_payload(path)
    return _read_mp4(path)


def _read_raw_payload(path: Path) -> Telemetry:
    data = path.read_bytes()
    data += b"\0" * ((-len(data)) % 4)
    try:
        blocks, device = _parse_payload(np.frombuffer(data, dtype=np.uint32).copy())
    except HumiError as exc:
        raise InputError(f"{path.name}: {exc}") from None
    if not blocks["GYRO"]:
        raise InputError(f"{path.name}: the GPMF payload holds no GYRO samples")
    n_gyro = sum(len(b) for b, _ in blocks["GYRO"])
    gyro = _stream(blocks["GYRO"], 0.0, float(n_gyro), "GYRO")
    accl = None
    if blocks["ACCL"]:
        accl = _stream(blocks["ACCL"], 0.0, float(sum(len(b) for b, _ in blocks["ACCL"])),
                       "ACCL")
    return Telemetry(str(path), device or "unknown", gyro, accl, None,
                     ("raw payload: no video clock; taken to span 1 s from t = 0",))


def _video_frame_times(path: Path) -> tuple[np.ndarray, bool]:
    """Sorted presentation times of the video frames, and whether a GoPro MET track exists."""
    import av

    try:
        container = av.open(str(path))
    except av.error.FFmpegError as exc:
        text = str(exc)
        if "moov atom not found" in text or "Invalid data" in text:
            raise InputError(
                f"{path.name}: not a readable MP4 (truncated or corrupt: {exc.strerror or text})"
            ) from None
        raise InputError(f"{path.name}: cannot open ({text})") from None
    with container:
        videos = [s for s in container.streams if s.type == "video"]
        has_met = any("GoPro MET" in s.metadata.get("handler_name", "")
                      for s in container.streams if s.type == "data")
        if not videos:
            raise InputError(f"{path.name}: holds no video stream")
        video = videos[0]
        times = []
        try:
            for packet in container.demux(video):
                if packet.pts is not None:
                    times.append(float(packet.pts * packet.time_base))
        except av.error.FFmpegError as exc:
            raise InputError(f"{path.name}: truncated or corrupt video data ({exc})") from None
    if not times:
        raise InputError(f"{path.name}: the video stream holds no frames")
    return np.sort(np.asarray(times)), has_met


def _read_mp4(path: Path) -> Telemetry:
    import py_gpmf_parser as gp

    frame_times, has_met = _video_frame_times(path)
    if not has_met:
        raise InputError(
            f"{path.name}: no GPMF telemetry track ('GoPro MET'): not a GoPro recording, or "
            "recorded with a setting that drops the metadata track (some GoPro Labs settings "
            "do); re-record with telemetry on"
        )
    handle = gp.OpenMP4Source(str(path), gp.MOV_GPMF_TRAK_TYPE, gp.MOV_GPMF_TRAK_SUBTYPE, 0)
    if not handle:
        raise InputError(f"{path.name}: the GPMF track cannot be read (truncated or corrupt)")
    warnings: list[str] = []
    try:
        blocks: dict[str, list[tuple[np.ndarray, str]]] = {"GYRO": [], "ACCL": []}
        device = ""
        gps_start = None
        for i in range(gp.GetNumberPayloads(handle)):
            size = gp.GetPayloadSize(handle, i)
            resource = gp.GetPayloadResource(handle, 0, size)
            payload = gp.GetPayload(handle, resource, i, size)
            if not payload:
                raise InputError(f"{path.name}: GPMF payload {i} is missing (truncated file)")
            try:
                part, name = _parse_payload(np.asarray(payload, dtype=np.uint32))
            except HumiError as exc:
                raise InputError(f"{path.name}: GPMF payload {i} is corrupt ({exc})") from None
            device = device or name
            for key in blocks:
                blocks[key].extend(part[key])
            if gps_start is None and part.get("GPSU"):
                _, payload_start, _ = gp.GetPayloadTime(handle, i)
                gps_start = float(part["GPSU"][0][0][0]) - float(payload_start)
        if not blocks["GYRO"]:
            raise InputError(f"{path.name}: the GPMF track holds no GYRO samples")
        streams = {}
        for key in ("GYRO", "ACCL"):
            if not blocks[key]:
                continue
            rate, start, end = gp.GetGPMFSampleRate(
                handle, gp.Str2FourCC(key), gp.Str2FourCC("SHUT")
            )
            if not rate > 0:
                raise InputError(f"{path.name}: no sample rate for {key} in the GPMF track")
            streams[key] = _stream(blocks[key], float(start), float(rate), key)
            n = len(streams[key].time)
            span = n / rate
            if abs(span - (end - start)) > 0.02 * span:
                warnings.append(f"{key}: {n} samples at {rate:.1f} Hz span {span:.2f} s but "
                                f"the payload timing spans {end - start:.2f} s")
    finally:
        gp.CloseSource(handle)
    telemetry = Telemetry(str(path), device or "GoPro", streams["GYRO"], streams.get("ACCL"),
                          frame_times, tuple(warnings), gps_start)
    duration = telemetry.duration
    gyro_span = len(telemetry.gyro.time) / telemetry.gyro.rate
    if duration and abs(gyro_span - duration) > 0.02 * duration:
        warnings.append(f"GYRO spans {gyro_span:.2f} s but the video lasts {duration:.2f} s: "
                        "the telemetry timing may be off")
        telemetry = Telemetry(telemetry.source, telemetry.camera, telemetry.gyro,
                              telemetry.accl, frame_times, tuple(warnings), gps_start)
    return telemetry


def join_chapters(parts: list[Telemetry]) -> tuple[Telemetry, np.ndarray]:
    """Chapter files of one GoPro recording on one clock, and each chapter's start on it.

    GoPro cuts a recording into chapters without a gap: chapter ``k + 1`` starts where
    chapter ``k`` ends, at its duration (frame span plus one frame). Sample times of later
    chapters are shifted by the sum of the earlier chapters' durations.
    """
    if not parts:
        raise InputError("a recording needs at least one chapter")
    if any(p.frame_times is None or p.duration is None for p in parts):
        raise InputError("chapters must be MP4s with video frames (not raw payloads)")
    starts = np.concatenate([[0.0], np.cumsum([p.duration for p in parts[:-1]])])
    if len(parts) == 1:
        return parts[0], starts

    def joined(streams: list[IMUStream | None]) -> IMUStream | None:
        if any(s is None for s in streams):
            return None
        orders = {s.axis_order for s in streams}
        if len(orders) != 1:
            raise InputError(f"the chapters' axis orders differ: {sorted(orders)}")
        rate = float(np.mean([s.rate for s in streams]))
        return IMUStream(np.concatenate([s.time + t0 for s, t0 in zip(streams, starts,
                                                                       strict=True)]),
                         np.concatenate([s.data for s in streams]), rate, orders.pop())

    gyro = joined([p.gyro for p in parts])
    assert gyro is not None
    frames = np.concatenate([p.frame_times + t0 for p, t0 in zip(parts, starts, strict=True)])
    warnings = tuple(f"{Path(p.source).name}: {w}" for p in parts for w in p.warnings)
    return Telemetry(parts[0].source, parts[0].camera, gyro, joined([p.accl for p in parts]),
                     frames, warnings, parts[0].gps_start_utc), starts
