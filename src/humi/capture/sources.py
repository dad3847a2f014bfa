"""Live and replayed keypoint sources, and ``--source`` parsing.

* ``bvh:FILE``: a mocap clip played at real time on the wall clock, looping (a stand-in for a
  demonstrator wearing trackers);
* ``replay:SESSION``: a recorded session played back at real time (``speed`` > 1 faster);
* ``openvr``: Vive trackers through SteamVR (:mod:`humi.capture.openvr`).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from humi.capture.mocap import BVHSource
from humi.capture.session import Session
from humi.capture.source import PoseFrame, Source
from humi.errors import HumiError
from humi.ik.targets import KeypointTargets
from humi.robot import KEYPOINT_NAMES


class PacedSource(Source):
    """Plays keypoint targets at real time (or ``speed`` times faster), optionally looping.

    Frame times are wall-clock seconds (``time.time()`` at the start plus the clip time), so a
    recording made from it looks like a live tracker stream.
    """

    def __init__(self, targets: KeypointTargets, loop: bool = True, speed: float = 1.0,
                 name: str = "clip", pelvis_height_scale: float = 1.0) -> None:
        if not speed > 0:
            raise HumiError(f"speed must be positive, got {speed}")
        self.targets = targets
        self.loop = loop
        self.speed = speed
        self.name = name
        self.pelvis_height_scale = pelvis_height_scale
        """Robot over demonstrator standing pelvis height, when the source knows it."""
        span = float(targets.time[-1] - targets.time[0])
        self.rate = (targets.num_frames - 1) / span if span > 0 else 1.0
        self._stop = False

    def stop(self) -> None:
        self._stop = True

    def frames(self) -> Iterator[PoseFrame]:
        t = self.targets
        rel = t.time - t.time[0]
        period = rel[-1] + 1.0 / self.rate
        start_wall = time.time()
        start_mono = time.monotonic()
        cycle = 0
        while not self._stop:
            for i in range(t.num_frames):
                clip_time = cycle * period + rel[i]
                wait = start_mono + clip_time / self.speed - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                if self._stop:
                    return
                yield PoseFrame(start_wall + clip_time / self.speed, t.pos[i], t.quat[i],
                                t.valid[i])
            if not self.loop:
                return
            cycle += 1


def session_targets(session: Session) -> KeypointTargets:
    """A recorded session's streams as keypoint targets on the first role's timestamps.

    Roles are resampled (nearest sample within 50 ms, else invalid) onto the first role's
    sample times, so every role keeps its validity.
    """
    streams = [session.streams.get(r) for r in KEYPOINT_NAMES]
    if any(s is None for s in streams):
        missing = [r for r, s in zip(KEYPOINT_NAMES, streams, strict=True) if s is None]
        raise HumiError(f"{session.path}: no stream for {missing}")
    base = streams[0].time
    if len(base) < 2:
        raise HumiError(f"{session.path}: fewer than two samples recorded")
    n = len(base)
    pos = np.full((n, 5, 3), np.nan)
    quat = np.full((n, 5, 4), np.nan)
    valid = np.zeros((n, 5), dtype=bool)
    for k, s in enumerate(streams):
        if len(s.time) == 0:
            continue
        idx = np.clip(np.searchsorted(s.time, base), 0, len(s.time) - 1)
        prev = np.clip(idx - 1, 0, len(s.time) - 1)
        nearest = np.where(np.abs(s.time[prev] - base) < np.abs(s.time[idx] - base), prev, idx)
        ok = (np.abs(s.time[nearest] - base) <= 0.05) & s.valid[nearest]
        pos[ok, k] = s.pos[nearest[ok]]
        quat[ok, k] = s.quat[nearest[ok]]
        valid[:, k] = ok
    keep = np.concatenate([[True], np.diff(base) > 0])
    return KeypointTargets.create(base[keep], pos[keep], quat[keep], valid[keep])


def make_source(spec: str, speed: float = 1.0) -> Source:
    """A source from its ``--source`` spelling (see the module docstring)."""
    kind, _, arg = spec.partition(":")
    if kind == "bvh":
        if not arg:
            raise HumiError("--source bvh:FILE needs a file")
        from humi.robot import default_robot

        clip = BVHSource(Path(arg))
        scale = clip.calibration.pelvis_height_scale(default_robot().standing_pelvis_height)
        return PacedSource(clip.targets(), loop=True, speed=speed, name=f"bvh:{arg}",
                           pelvis_height_scale=scale)
    if kind == "replay":
        if not arg:
            raise HumiError("--source replay:SESSION needs a session directory")
        session = Session.open(arg)
        scale = float(session.meta.get("calibration", {}).get("pelvis_height_scale", 1.0))
        return PacedSource(session_targets(session), loop=False, speed=speed,
                           name=f"replay:{arg}", pelvis_height_scale=scale)
    if kind == "openvr":
        from humi.capture.openvr import OpenVRSource

        return OpenVRSource.from_session_config(arg or None)
    raise HumiError(f"unknown source {spec!r}: use openvr, bvh:FILE or replay:SESSION")
