"""The ``Source`` interface: anything that yields timestamped poses of the five keypoints.

Trackers over OpenVR, a replayed session and BVH motion capture all implement it, so the
IK preview and the recorder treat them alike. Poses are the world poses of the *robot*
keypoint frames (tracker-to-frame offsets already applied), z-up, wxyz, on the source's
clock, with a validity flag per keypoint (a tracker that lost tracking is invalid, never
a made-up pose).

The sources themselves: :class:`PacedSource` (a clip or a replayed session at real time),
:class:`~humi.capture.openvr.OpenVRSource` and the public HuMI recorder's link
(:class:`~humi.interop.humi_rpc.HumiRpcSource`); ``--source`` picks one
(:func:`humi.cli.sources.make_source`).
"""

from __future__ import annotations

import abc
import time
from collections.abc import Iterator
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from humi.capture.session import Session
from humi.errors import ConfigError, InputError
from humi.geometry import interpolate_poses
from humi.keypoints import KeypointTargets
from humi.robot import KEYPOINT_NAMES


@dataclass(frozen=True)
class PoseFrame:
    """The five keypoint poses at one instant."""

    time: float
    pos: np.ndarray  # (5, 3)
    quat: np.ndarray  # (5, 4) wxyz
    valid: np.ndarray  # (5,) bool


class Source(abc.ABC):
    """A stream of :class:`PoseFrame` at a nominal ``rate`` (Hz)."""

    rate: float
    raw_trackers: bool = False
    """True when the poses are the trackers' own (a live or uncalibrated source), so that
    a calibration maps them to the keypoint frames; False when they are keypoint frames."""

    @abc.abstractmethod
    def frames(self) -> Iterator[PoseFrame]:
        """Yield frames in time order until the source ends (or forever, for live ones)."""

    def close(self) -> None:  # noqa: B027 - optional hook, most sources hold nothing
        """Release devices or files."""

    def __enter__(self) -> Source:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def frames_of(targets: KeypointTargets) -> Iterator[PoseFrame]:
    """Iterate a :class:`KeypointTargets` clip as :class:`PoseFrame`."""
    for t in range(targets.num_frames):
        yield PoseFrame(float(targets.time[t]), targets.pos[t], targets.quat[t], targets.valid[t])


class PacedSource(Source):
    """Plays keypoint targets at real time (or ``speed`` times faster), optionally looping.

    Frame times are wall-clock seconds (``time.time()`` at the start plus the clip time), so a
    recording made from it looks like a live tracker stream. The frames are the targets' poses
    in the targets' convention: convert them first
    (:meth:`~humi.keypoints.KeypointTargets.in_robot_convention`) for a preview of the robot.
    """

    def __init__(self, targets: KeypointTargets, loop: bool = True, speed: float = 1.0,
                 name: str = "clip", raw_trackers: bool = False) -> None:
        if not speed > 0:
            raise ConfigError(f"speed must be positive, got {speed}")
        self.targets = targets
        self.loop = loop
        self.speed = speed
        self.name = name
        self.raw_trackers = raw_trackers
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


def session_targets(session: Session, times: np.ndarray | None = None,
                    calibrated: bool = True, max_gap: float | None = None) -> KeypointTargets:
    """A recorded session's streams as keypoint targets at ``times`` (tracker clock).

    Each role is interpolated (linear positions, slerp rotations, no bridge over a gap
    longer than ``max_gap``, by default three of the role's median sample intervals: two
    missed samples are bridged, a dropout is not) onto ``times``, by default the first
    role's sample times, so every role keeps its own validity; with ``calibrated`` and a
    calibration in the session, tracker poses become keypoint-frame poses
    (:meth:`Calibration.apply`).
    """
    streams = [session.streams.get(r) for r in KEYPOINT_NAMES]
    if any(s is None for s in streams):
        missing = [r for r, s in zip(KEYPOINT_NAMES, streams, strict=True) if s is None]
        raise InputError(f"{session.path}: no stream for {missing}")
    empty = [r for r, s in zip(KEYPOINT_NAMES, streams, strict=True) if len(s.time) < 2]
    if empty:
        raise InputError(f"{session.path}: fewer than two samples recorded for {empty}")
    if times is None:
        times = streams[0].time[np.concatenate([[True], np.diff(streams[0].time) > 0])]
    calibration = session.calibration if calibrated else None
    n = len(times)
    pos = np.full((n, 5, 3), np.nan)
    quat = np.full((n, 5, 4), np.nan)
    valid = np.zeros((n, 5), dtype=bool)
    for k, (role, s) in enumerate(zip(KEYPOINT_NAMES, streams, strict=True)):
        gap = max_gap if max_gap is not None else (
            3.0 * float(np.median(np.diff(s.time))) if len(s.time) > 1 else 0.0)
        p, q, ok = interpolate_poses(s.time, s.pos, s.quat, s.valid, times, gap)
        if calibration is not None and role in calibration.offsets and ok.any():
            p[ok], q[ok] = calibration.apply(role, p[ok], q[ok])
        pos[:, k], quat[:, k], valid[:, k] = p, q, ok
    return KeypointTargets.create(np.asarray(times, dtype=float), pos, quat, valid)
