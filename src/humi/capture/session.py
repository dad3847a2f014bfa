"""The raw session on disk: crash-safe while recording, complete when read back.

``SESSION/``

* ``session.json``: schema, creation time, software version, the source, the tracker serial to
  role map, the calibration (:class:`~humi.capture.calibration.Calibration`, checked when the
  session opens) and IK settings (rewritten atomically when they change);
* ``trackers/<role>.bin``: every sample of that role, append-only fixed-size records
  (float64 time, position xyz, quaternion wxyz, uint8 valid; little endian); the record
  layout is in ``session.json``;
* ``episodes.jsonl``: append-only events, one JSON object a line: ``start`` (episode number,
  time, label), ``stop`` (time), ``accept`` / ``discard``;
* ``videos/``: the GoPro files, added after recording by ``humi session add-videos`` (one
  folder per camera serial, GoPro's own file names) and listed in ``session.json`` as
  ``recordings``: each a camera's recording, its chapter files in order on one clock, the
  gripper role found from its finger tags, and the camera serial. Older sessions listed
  ``videos`` as ``{file: role}``; they read back as one-chapter recordings.

**Clock.** Tracker times are Unix seconds (``time.time()`` of the recording PC), kept as
recorded; video clocks are mapped onto them by the sync step.

Writers flush to the operating system at least every ``flush_interval`` seconds (0.25 s) and
``fsync`` every second, so a crash or ``kill -9`` loses at most the samples of the last
flush interval; a reader drops a torn last record. An episode with a ``start`` and no ``stop``
(the recorder was killed) reads back as incomplete.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from humi import __version__
from humi.capture.calibration import Calibration
from humi.errors import InputError, warn
from humi.robot import KEYPOINT_NAMES
from humi.schema import check_schema

SCHEMA = "humi.session/1"
RECORD = np.dtype([("time", "<f8"), ("pos", "<f8", (3,)), ("quat", "<f8", (4,)),
                   ("valid", "u1")])


@dataclass
class Episode:
    index: int
    start: float
    stop: float | None
    label: str
    accepted: bool | None
    """True/False once accepted or discarded; None while undecided."""

    @property
    def complete(self) -> bool:
        return self.stop is not None


@dataclass(frozen=True)
class VideoRecording:
    """One camera recording: GoPro chapter files that follow each other on one clock."""

    name: str
    """Unique in the session: ``<camera>/<first chapter's stem>``."""
    role: str
    """The gripper it rides on."""
    chapters: tuple[str, ...]
    """Paths relative to ``SESSION/videos``, in chapter order."""
    camera: str | None = None
    """Camera serial (GPMF ``CASN``), None when the file has none."""
    role_source: str = ""
    """How the role was found (the finger tags seen, or given)."""

    def to_dict(self) -> dict:
        return {"name": self.name, "role": self.role, "chapters": list(self.chapters),
                "camera": self.camera, "role_source": self.role_source}

    @classmethod
    def from_dict(cls, data: object, where: str) -> VideoRecording:
        try:
            if not isinstance(data, dict):
                raise TypeError("not an object")
            chapters = data["chapters"]
            if not isinstance(chapters, list) or not chapters or not all(
                    isinstance(c, str) for c in chapters):
                raise TypeError("chapters must be a non-empty list of file names")
            return cls(str(data["name"]), str(data["role"]), tuple(chapters),
                       None if data.get("camera") is None else str(data["camera"]),
                       str(data.get("role_source", "")))
        except (KeyError, TypeError) as exc:
            raise InputError(f"{where}: a recording entry is malformed ({exc}): {data!r}"
                            ) from None


def write_session_meta(path: Path, meta: dict) -> None:
    """Rewrite ``session.json`` atomically (a crash leaves the old or the new file)."""
    tmp = path / "session.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2) + "\n")
    tmp.replace(path / "session.json")


@dataclass
class RoleStream:
    time: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    valid: np.ndarray

    @property
    def rate(self) -> float:
        """The native sample rate: one over the median interval (gaps between recordings,
        as in an imported session, do not count)."""
        if len(self.time) < 2:
            return 0.0
        step = float(np.median(np.diff(self.time)))
        return 1.0 / step if step > 0 else 0.0


class SessionWriter:
    """Appends samples and episode marks to a session directory."""

    def __init__(self, path: str | Path, source: str, roles: tuple[str, ...] = KEYPOINT_NAMES,
                 serial_to_role: dict[str, str] | None = None,
                 calibration: Calibration | None = None, flush_interval: float = 0.25) -> None:
        self.path = Path(path)
        if (self.path / "session.json").exists():
            raise InputError(f"{self.path}: a session already exists there; choose a new path")
        (self.path / "trackers").mkdir(parents=True, exist_ok=True)
        (self.path / "videos").mkdir(exist_ok=True)
        self.roles = roles
        self.meta = {
            "schema": SCHEMA,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "software": f"humi {__version__}",
            "source": source,
            "roles": list(roles),
            "serial_to_role": serial_to_role or {},
            "calibration": calibration.to_dict() if calibration is not None else {},
            "record_dtype": record_layout(),
        }
        self.write_meta()
        self._files = {r: open(self.path / "trackers" / f"{r}.bin", "ab") for r in roles}  # noqa: SIM115
        self._events = open(self.path / "episodes.jsonl", "a")  # noqa: SIM115
        self._buffers: dict[str, list[np.ndarray]] = {r: [] for r in roles}
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self._last_sync = self._last_flush
        self.episode = 0
        self.recording = False
        self.episode_start: float | None = None

    def write_meta(self) -> None:
        write_session_meta(self.path, self.meta)

    def set_calibration(self, calibration: Calibration) -> None:
        self.meta["calibration"] = calibration.to_dict()
        self.write_meta()

    def add(self, role: str, t: float, pos: np.ndarray, quat: np.ndarray, valid: bool) -> None:
        record = np.zeros(1, dtype=RECORD)
        record["time"], record["pos"], record["quat"], record["valid"] = t, pos, quat, valid
        self._buffers[role].append(record)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval:
            self.flush(sync=now - self._last_sync >= 1.0)

    def add_many(self, role: str, t: np.ndarray, pos: np.ndarray, quat: np.ndarray,
                 valid: np.ndarray) -> None:
        """A whole stretch of one role's samples at once (an import)."""
        records = np.zeros(len(t), dtype=RECORD)
        records["time"], records["pos"], records["quat"], records["valid"] = t, pos, quat, valid
        self._buffers[role].append(records)
        self.flush()

    def add_frame(self, t: float, pos: np.ndarray, quat: np.ndarray, valid: np.ndarray) -> None:
        """All roles at one time (a :class:`~humi.capture.source.PoseFrame`'s content)."""
        for k, role in enumerate(self.roles):
            self.add(role, t, np.nan_to_num(pos[k]), np.nan_to_num(quat[k]), bool(valid[k]))

    def flush(self, sync: bool = False) -> None:
        for role, records in self._buffers.items():
            if records:
                self._files[role].write(np.concatenate(records).tobytes())
                records.clear()
            self._files[role].flush()
            if sync:
                os.fsync(self._files[role].fileno())
        self._events.flush()
        if sync:
            os.fsync(self._events.fileno())
            self._last_sync = time.monotonic()
        self._last_flush = time.monotonic()

    def _event(self, **event) -> None:
        self._events.write(json.dumps(event) + "\n")
        self._events.flush()
        os.fsync(self._events.fileno())

    def start_episode(self, t: float, label: str = "") -> int:
        if self.recording:
            raise InputError("an episode is already recording")
        self.episode += 1
        self.recording = True
        self.episode_start = t
        self._event(event="start", episode=self.episode, time=t, label=label)
        return self.episode

    def stop_episode(self, t: float) -> None:
        if not self.recording:
            raise InputError("no episode is recording")
        self.recording = False
        self.flush(sync=True)
        self._event(event="stop", episode=self.episode, time=t)

    def mark_last(self, accepted: bool) -> None:
        if self.episode == 0:
            raise InputError("no episode to accept or discard")
        self._event(event="accept" if accepted else "discard", episode=self.episode)

    def close(self) -> None:
        self.flush(sync=True)
        for f in self._files.values():
            f.close()
        self._events.close()


def record_layout() -> list:
    """``RECORD`` as ``session.json`` stores it (``record_dtype``): per field its name, NumPy
    type string and shape."""
    return [[name, str(RECORD.fields[name][0].str), list(RECORD.fields[name][0].shape)]
            for name in RECORD.names]


@dataclass
class Session:
    """A session read back from disk."""

    path: Path
    meta: dict
    streams: dict[str, RoleStream]
    episodes: list[Episode] = field(default_factory=list)
    calibration: Calibration | None = None
    """The tracker calibration (None: the trackers are raw, ``humi calibrate`` not run)."""

    @classmethod
    def open(cls, path: str | Path, read_calibration: bool = True) -> Session:
        """Read a session; ``read_calibration=False`` leaves its calibration unread (None),
        for replacing one that may be damaged."""
        path = Path(path)
        meta_path = path / "session.json"
        if not meta_path.is_file():
            raise InputError(f"{path}: not a humi session (no session.json)")
        try:
            meta = json.loads(meta_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{meta_path}: unreadable ({exc})") from None
        if not isinstance(meta, dict):
            raise InputError(f"{meta_path}: not a session description (a JSON object)")
        check_schema(meta.get("schema"), SCHEMA, meta_path, "a humi session description",
                     "record the session with humi record or humi import")
        if "roles" not in meta:
            raise InputError(f"{meta_path}: no \"roles\" (the tracker roles recorded, some of "
                            f"{list(KEYPOINT_NAMES)}): the description is incomplete")
        roles = meta["roles"]
        if not isinstance(roles, list) or not all(r in KEYPOINT_NAMES for r in roles):
            raise InputError(f"{meta_path}: \"roles\" must list tracker roles (some of "
                            f"{list(KEYPOINT_NAMES)}), not {roles!r}")
        if "record_dtype" in meta and meta["record_dtype"] != record_layout():
            raise InputError(f"{meta_path}: \"record_dtype\" {meta['record_dtype']!r} is not "
                            f"the layout humi records ({record_layout()}): the tracker files "
                            "cannot be read with it; restore the session's session.json")
        raw = meta.get("calibration") or None
        calibration = (Calibration.from_dict(raw, f"{meta_path}: calibration")
                       if raw is not None and read_calibration else None)
        streams = {role: _read_stream(path / "trackers" / f"{role}.bin") for role in roles}
        return cls(path, meta, streams, _read_episodes(path / "episodes.jsonl"), calibration)

    def write_calibration(self, calibration: Calibration) -> None:
        """Store ``calibration`` in ``session.json`` (atomically) and here."""
        self.meta["calibration"] = calibration.to_dict()
        self.calibration = calibration
        write_session_meta(self.path, self.meta)

    @property
    def recordings(self) -> list[VideoRecording]:
        """The session's video recordings (legacy ``videos`` maps read as one chapter each)."""
        where = str(self.path / "session.json")
        raw = self.meta.get("recordings")
        if raw is not None:
            if not isinstance(raw, list):
                raise InputError(f"{where}: \"recordings\" must be a list")
            return [VideoRecording.from_dict(r, where) for r in raw]
        videos = self.meta.get("videos", {})
        if not isinstance(videos, dict):
            raise InputError(f"{where}: \"videos\" must map file names to roles")
        return [VideoRecording(Path(name).stem, str(role), (name,), None, "session.json")
                for name, role in sorted(videos.items())]

    @property
    def tracker_span(self) -> tuple[float, float] | None:
        """First and last tracker time over all roles (None without samples)."""
        times = [s.time for s in self.streams.values() if len(s.time)]
        if not times:
            return None
        return float(min(t[0] for t in times)), float(max(t[-1] for t in times))

    def info(self) -> dict:
        roles = {}
        for role, s in self.streams.items():
            finite = (s.valid & np.isfinite(s.pos).all(1) & np.isfinite(s.quat).all(1)
                      & (np.linalg.norm(s.quat, axis=1) > 0.5))
            roles[role] = {
                "samples": len(s.time),
                "rate_hz": s.rate,
                "valid_fraction": float(finite.mean()) if len(s.valid) else 0.0,
                "flagged_valid_fraction": float(s.valid.mean()) if len(s.valid) else 0.0,
                "duration_s": float(s.time[-1] - s.time[0]) if len(s.time) > 1 else 0.0,
            }
        recordings = []
        for r in self.recordings:
            missing = [c for c in r.chapters if not (self.path / "videos" / c).is_file()]
            recordings.append({**r.to_dict(), "missing_files": missing})
        return {
            "path": str(self.path),
            "created": self.meta.get("created"),
            "source": self.meta.get("source"),
            "roles": roles,
            "episodes": [
                {"episode": e.index, "start": e.start, "stop": e.stop, "label": e.label,
                 "complete": e.complete, "accepted": e.accepted,
                 "duration_s": None if e.stop is None else e.stop - e.start}
                for e in self.episodes
            ],
            "calibration": self.calibration.to_dict() if self.calibration else {},
            "recordings": recordings,
            "skipped_videos": self.meta.get("skipped_videos", []),
        }


def _read_stream(file: Path) -> RoleStream:
    """One role's records; a torn last record (a crash mid-write) is dropped with a
    warning, samples out of time order are an error."""
    raw = file.read_bytes() if file.exists() else b""
    torn = len(raw) % RECORD.itemsize
    if torn:
        warn(f"{file}: the last {torn} bytes are not a whole record (a recording cut off "
             "mid-write); ignored")
    records = np.frombuffer(raw[:len(raw) - torn], dtype=RECORD)
    t = records["time"].copy()
    if not np.all(np.isfinite(t)):
        raise InputError(f"{file}: sample {int(np.argmax(~np.isfinite(t)))} has no valid time")
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        raise InputError(f"{file}: sample {back[0] + 1} goes back in time "
                        f"({t[back[0]]:.3f} -> {t[back[0] + 1]:.3f} s); the file is corrupt")
    return RoleStream(t, records["pos"].copy(), records["quat"].copy(),
                      records["valid"].astype(bool))


def _read_episodes(path: Path) -> list[Episode]:
    """The episodes from the event log. A torn last line (a crash mid-write) is skipped; any
    other malformed line, or a stop before its start, is an error naming the line."""
    episodes: dict[int, Episode] = {}
    if not path.exists():
        return []
    lines = path.read_text(errors="replace").splitlines()
    for number, line in enumerate(lines, 1):
        where = f"{path}:{number}"
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):
                continue  # a torn last line from a crash
            raise InputError(f"{where}: not a JSON event: {line[:80]!r}") from None
        try:
            if not isinstance(event, dict):
                raise TypeError("not an object")
            k = int(event.get("episode", 0))
            kind = event.get("event")
            if kind == "start":
                episodes[k] = Episode(k, float(event["time"]), None, str(event.get("label", "")),
                                      None)
            elif k in episodes and kind == "stop":
                stop = float(event["time"])
                if not stop >= episodes[k].start:
                    raise ValueError(f"episode {k} stops at {stop} before it starts at "
                                     f"{episodes[k].start}")
                episodes[k].stop = stop
            elif k in episodes and kind in ("accept", "discard"):
                episodes[k].accepted = kind == "accept"
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{where}: malformed event ({exc}): {line[:80]!r}") from None
    return [episodes[k] for k in sorted(episodes)]
