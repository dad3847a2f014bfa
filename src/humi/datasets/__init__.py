"""Dataset formats: low-level motion files (mjlab), and the high-level zarr to come."""

from humi.datasets.motion import MJLAB_KEYS, Motion, motion_from_qpos, qpos_velocity

__all__ = ["MJLAB_KEYS", "Motion", "motion_from_qpos", "qpos_velocity"]
