"""Dataset formats: low-level motion files (mjlab) and the high-level zarr dataset."""

from humi.datasets.highlevel import (
    DEFAULT_WINDOWS,
    HighLevelDataset,
    HighLevelDatasets,
    HighLevelDatasetWriter,
    Window,
)
from humi.datasets.motion import (
    MJLAB_KEYS,
    Motion,
    MotionLibrary,
    motion_from_qpos,
    qpos_velocity,
)

__all__ = [
    "DEFAULT_WINDOWS",
    "MJLAB_KEYS",
    "HighLevelDataset",
    "HighLevelDatasetWriter",
    "HighLevelDatasets",
    "Motion",
    "MotionLibrary",
    "Window",
    "motion_from_qpos",
    "qpos_velocity",
]
