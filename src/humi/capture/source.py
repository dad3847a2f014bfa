"""The ``Source`` interface: anything that yields timestamped poses of the five keypoints.

Trackers over OpenVR, a replayed session and BVH motion capture all implement it, so the
IK preview and the recorder treat them alike. Poses are the world poses of the *robot*
keypoint frames (tracker-to-frame offsets already applied), z-up, wxyz, on the source's
clock, with a validity flag per keypoint (a tracker that lost tracking is invalid, never
a made-up pose).
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from humi.ik.targets import KeypointTargets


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
