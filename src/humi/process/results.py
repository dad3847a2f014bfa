"""What a ``humi process`` run hands on: each recording's result, the run's result, and the
versions of the caches and of the dataset a run writes. Both the pipeline and the report
import these (neither imports the other)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

from humi.capture.session import Session

SCHEMA = "humi.process/5"
"""The version of the recording and episode caches' contents."""


DATASET_SCHEMA = "humi.dataset/3"
"""The version of what a run writes (2: each episode records its grippers' width_range; 3: and
its motion file's name); part of the run's key, so that a dataset an older humi wrote is
rewritten, not reported as up to date."""



@dataclass
class RecordingResult:
    name: str
    role: str
    camera: str | None = None
    chapters: list[str] = field(default_factory=list)
    role_source: str = ""
    offset_s: float | None = None
    """Tracker (Unix) time of video time 0."""
    drift_ppm: float | None = None
    confidence: float | None = None
    prior: dict | None = None
    sync_note: str = ""
    valid_width_fraction: float | None = None
    span: tuple[float, float] | None = None
    """The recording's span on the tracker clock."""
    error: str | None = None
    key: str = ""



@dataclass
class ProcessResult:
    recordings: list[RecordingResult] = field(default_factory=list)
    kept: list[dict] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    skipped_videos: list[dict] = field(default_factory=list)
    gripper_calibrations: list[dict] = field(default_factory=list)
    tracker_calibrated: bool = True
    cached_steps: int = 0
    computed_steps: int = 0
    """Recording steps read from the cache and computed."""
    cached_episodes: int = 0
    computed_episodes: int = 0
    seconds: float = 0.0
    kept_previous: int = 0
    """When no episode was kept: the episodes of the existing dataset left in place."""



def digest(obj: object) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]



def stream_digest(session: Session, role: str) -> list:
    s = session.streams.get(role)
    if s is None or not len(s.time):
        return [0]
    return [len(s.time), float(s.time[0]), float(s.time[-1]),
            hashlib.sha1(s.quat.tobytes()).hexdigest()[:12]]
