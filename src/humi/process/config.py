"""``humi process``'s configuration: every default written once, here; the command's
options are generated from these fields (:mod:`humi.cli.config_arguments`). Importing this module
loads none of the video or vision packages.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from humi.camera import PinholeView
from humi.errors import ConfigError, InputError
from humi.parsers import (
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    rate_hz,
    unit_fraction,
)
from humi.spans import MAX_EPISODE_SECONDS


@dataclass
class ProcessConfig:
    fps: float = field(default=20.0, metadata={"parse": rate_hz})
    """Rate of the high-level dataset (the policy's), Hz."""
    motion_fps: float = field(default=50.0, metadata={"parse": rate_hz})
    """Rate of the low-level motion files (the controller's), Hz."""
    image_size: int = field(default=224, metadata={"parse": positive_int})
    """Side of the dataset's wrist images (pixels)."""
    image_fov_deg: float = field(default=90.0, metadata={"parse": positive_float})
    """Field of view of the pinhole view the fisheye frames are rectified to (degrees)."""
    min_feasible_fraction: float = field(default=0.5, metadata={"parse": unit_fraction})
    """Reject episodes the robot can follow for less than this fraction of the frames."""
    min_covered: float = field(default=1.0, metadata={"parse": nonnegative_float})
    """Reject episodes whose videos cover less than this many seconds."""
    max_episode_seconds: float = field(default=MAX_EPISODE_SECONDS,
                                       metadata={"parse": positive_float})
    """Refuse episode marks further apart than this as implausible (humi.spans)."""
    uncalibrated: bool = False
    """Process a session that has no tracker calibration (``humi calibrate``); the dataset
    records that it is uncalibrated."""
    gripper_calibration: bool = True
    """Calibrate each camera's widths from its calibration clip; off: raw separations,
    flagged."""
    calibration_clips: tuple[str, ...] = field(default=(), metadata={"append": True})
    """Calibrate this recording's camera from it (a name from the report, e.g.
    C3353424500199/GX010001) instead of from its first clip; repeatable."""
    camera_utc_offset: str | None = None
    """The cameras' UTC offset (``±HH:MM`` or an IANA zone) for their clock prior."""
    workers: int = field(default=0, metadata={"parse": nonnegative_int})
    """Worker processes (0: one per core)."""
    force: bool = False
    """Ignore the cache, redo everything (and replace a dataset even by one with fewer
    episodes)."""
    progress: bool = False
    """Progress bars on stderr."""

    @property
    def view(self) -> PinholeView:
        return PinholeView(self.image_size, self.image_fov_deg)

    def settings(self) -> dict:
        """What the outputs depend on (not how they are computed)."""
        return {k: v for k, v in asdict(self).items()
                if k not in ("force", "progress", "workers")}

    def check(self) -> None:
        if not 0.0 <= self.min_feasible_fraction <= 1.0:
            raise InputError(f"min feasible fraction {self.min_feasible_fraction} not in [0, 1]")
        if self.workers < 0:
            raise ConfigError("workers must be 0 (all cores) or more")
        if not (self.fps > 0 and self.motion_fps > 0 and self.min_covered >= 0):
            raise ConfigError("fps and motion fps must be positive, min covered at least 0")
        self.view  # noqa: B018 (validates the image settings)
