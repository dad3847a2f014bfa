"""Processing: a recorded session (tracker streams, GoPro videos) into the two datasets.

GoPro telemetry (GPMF) and metadata, the video-to-tracker clock sync, gripper widths from the
finger tags, rectified wrist-camera images, offline whole-body IK; ``humi process`` writes the
high-level dataset (``highlevel.zarr``), the low-level motion files and the report.
"""
