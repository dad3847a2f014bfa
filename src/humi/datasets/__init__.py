"""Dataset formats: low-level motion files (mjlab) and the high-level zarr dataset."""

from humi.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "DEFAULT_WINDOWS": "highlevel", "HighLevelDataset": "highlevel",
    "HighLevelDatasetWriter": "highlevel", "Window": "highlevel",
    "MJLAB_KEYS": "motion", "Motion": "motion", "MotionLibrary": "motion",
    "motion_from_qpos": "motion", "qpos_velocity": "motion",
})
