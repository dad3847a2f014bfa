"""Per camera, the gripper calibration from its calibration clip's raw separations (closed and
open: the 1st and 99th percentiles, as UMI and the public HuMI pipeline do), and widths in
metres from it: the finger opening, ``raw - closed``, clipped to the range. A camera whose clip
cannot calibrate keeps raw separations, flagged in the report and the dataset."""

from __future__ import annotations

import numpy as np

from humi.errors import HumiError
from humi.process.config import ProcessConfig
from humi.process.gripper_layout import GripperLayout
from humi.process.results import RecordingResult


def gripper_calibrations(recordings: list[RecordingResult], data: dict[str, dict],
                          layout: GripperLayout, config: ProcessConfig) -> dict[str, dict]:
    """Per camera: the calibration clip and closed/open raw separations, or why none."""
    from humi.process.gripper_width import calibration_from_raw

    cameras: dict[str, list[RecordingResult]] = {}
    for r in recordings:
        if r.error is None:
            cameras.setdefault(r.camera or r.name, []).append(r)
    out = {}
    for camera, mine in sorted(cameras.items()):
        mine.sort(key=lambda r: r.span[0] if r.span else 0.0)
        named = [r for r in mine if r.name in config.calibration_clips]
        clip = named[0] if named else mine[0]
        entry = {"camera": camera, "role": clip.role, "clip": clip.name,
                 "chosen": "named" if named else "the camera's first clip",
                 "calibrated": False}
        if not config.gripper_calibration:
            entry["reason"] = "gripper calibration switched off"
        else:
            try:
                cal = calibration_from_raw(data[clip.name]["raw_width"],
                                           layout.gripper_id(clip.role))
                entry.update(calibrated=True, closed_raw=cal.closed_raw, open_raw=cal.open_raw)
            except HumiError as exc:
                entry["reason"] = f"{clip.name}: {exc}"
        out[camera] = entry
    return out



def widths_m(raw: np.ndarray, calibration: dict | None, gripper_id: int) -> np.ndarray:
    """Finger opening (m) from raw separations, or the raw separations if uncalibrated."""
    from humi.process.gripper_width import GripperCalibration

    if not calibration or not calibration["calibrated"]:
        return raw
    return GripperCalibration(gripper_id, calibration["closed_raw"],
                              calibration["open_raw"]).apply(raw)



def width_range(calibration: dict | None, gripper_id: int) -> list[float] | None:
    """The calibrated widths' range [closed, open] in metres, or None if uncalibrated."""
    from humi.process.gripper_width import GripperCalibration

    if not calibration or not calibration["calibrated"]:
        return None
    return list(GripperCalibration(gripper_id, calibration["closed_raw"],
                                   calibration["open_raw"]).width_range)
