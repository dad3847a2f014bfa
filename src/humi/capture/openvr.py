"""Vive trackers through SteamVR (PyPI ``openvr``, the optional extra ``humi[capture]``).

SteamVR runs as a background application (no headset needed). Poses come as 3×4 matrices in
SteamVR's standing universe, y up with the default facing along −z; humi's world is z up, so
with :math:`C` taking (x, y, z)_vr to (−z, −x, y), :math:`p_w = C p` and
:math:`R_w = C R` (the tracker's own body axes are kept; the calibration's tracker-to-frame
offsets take care of them). Each sample carries its validity: a pose SteamVR flags invalid,
tracking not ``Running_OK`` (lost, out of range, rotation only) or a disconnected device give
``valid = False`` and the reason, never a made-up pose.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.capture.source import PoseFrame, Source
from humi.errors import ConfigError, InputError, MissingDependencyError
from humi.geometry import matrix_to_quat
from humi.robot import KEYPOINT_NAMES

VR_TO_WORLD = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
TRACKING_RUNNING_OK = 200  # ETrackingResult.TrackingResult_Running_OK
_TRACKING_REASONS = {1: "uninitialized", 100: "calibrating", 101: "calibrating, out of range",
                     201: "tracking lost (out of range)", 300: "rotation only"}


@dataclass(frozen=True)
class TrackerSample:
    pos: np.ndarray
    quat: np.ndarray
    valid: bool
    reason: str


def convert_pose(matrix34: np.ndarray, pose_valid: bool, tracking_result: int,
                 connected: bool) -> TrackerSample:
    """A SteamVR pose (3×4, y up) as a z-up position and wxyz quaternion, with validity."""
    m = np.asarray(matrix34, dtype=float).reshape(3, 4)
    if not connected:
        return TrackerSample(np.full(3, np.nan), np.full(4, np.nan), False, "disconnected")
    if not pose_valid:
        return TrackerSample(np.full(3, np.nan), np.full(4, np.nan), False, "pose invalid")
    if tracking_result != TRACKING_RUNNING_OK:
        reason = _TRACKING_REASONS.get(int(tracking_result), f"tracking {tracking_result}")
        return TrackerSample(np.full(3, np.nan), np.full(4, np.nan), False, reason)
    rot = VR_TO_WORLD @ m[:, :3]
    # Re-orthonormalise: SteamVR matrices carry float32 rounding.
    u, _, vt = np.linalg.svd(rot)
    return TrackerSample(VR_TO_WORLD @ m[:, 3], matrix_to_quat(u @ vt), True, "ok")


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class OpenVRSource(Source):
    """Polls the trackers at ``rate`` Hz and yields the five roles' poses."""

    def __init__(self, serial_to_role: dict[str, str], rate: float = 90.0) -> None:
        unknown = set(serial_to_role.values()) - set(KEYPOINT_NAMES)
        if unknown:
            raise InputError(f"tracker roles must be among {list(KEYPOINT_NAMES)}, "
                            f"got {sorted(unknown)}")
        self.serial_to_role = serial_to_role
        self.rate = rate
        self.raw_trackers = True
        self.reasons: dict[str, str] = {}
        self._vr = None
        self._stop = False
        self._connect()

    @classmethod
    def from_session_config(cls, path: str | None) -> OpenVRSource:
        serial_to_role: dict[str, str] = {}
        if path:
            try:
                serial_to_role = json.loads(Path(path).read_text()).get("serial_to_role", {})
            except (OSError, json.JSONDecodeError) as exc:
                raise InputError(f"{path}: cannot read the tracker map ({exc})") from None
        return cls(serial_to_role)

    def _connect(self) -> None:
        try:
            import openvr
        except ImportError:
            raise MissingDependencyError(
                "the openvr package is missing: pip install 'humi[capture]' (and install "
                "SteamVR with the Vive trackers paired)"
            ) from None
        try:
            # The OpenVR runtime prints its own diagnostics on fd 2; the error we raise says
            # it in one line, so keep the C library quiet while it initialises.
            with _quiet_stderr():
                self._vr = openvr.init(openvr.VRApplication_Background)
        except openvr.OpenVRError as exc:
            detail = str(exc).strip() or type(exc).__name__
            raise MissingDependencyError(
                f"SteamVR is not running or not installed ({detail}); start SteamVR with the "
                "trackers paired, then try again"
            ) from None
        self._openvr = openvr
        if not self.serial_to_role:
            serials = self._serials()
            raise ConfigError(
                f"no tracker-to-role map given; trackers seen: {sorted(serials)}; pass "
                "--source openvr:MAP.json with {\"serial_to_role\": {SERIAL: ROLE, ...}}"
            )

    def _serials(self) -> dict[str, int]:
        vr, ov = self._vr, self._openvr
        found = {}
        for i in range(ov.k_unMaxTrackedDeviceCount):
            if vr.getTrackedDeviceClass(i) == ov.TrackedDeviceClass_GenericTracker:
                serial = vr.getStringTrackedDeviceProperty(i, ov.Prop_SerialNumber_String)
                found[serial] = i
        return found

    def stop(self) -> None:
        self._stop = True

    def frames(self) -> Iterator[PoseFrame]:
        ov = self._openvr
        period = 1.0 / self.rate
        index_of = self._serials()
        next_time = time.monotonic()
        while not self._stop:
            poses = self._vr.getDeviceToAbsoluteTrackingPose(
                ov.TrackingUniverseStanding, 0, ov.k_unMaxTrackedDeviceCount)
            stamp = time.time()
            pos = np.full((5, 3), np.nan)
            quat = np.full((5, 4), np.nan)
            valid = np.zeros(5, dtype=bool)
            for serial, role in self.serial_to_role.items():
                k = KEYPOINT_NAMES.index(role)
                i = index_of.get(serial)
                if i is None:
                    self.reasons[role] = "disconnected"
                    continue
                p = poses[i]
                m = np.array([[p.mDeviceToAbsoluteTracking[r][c] for c in range(4)]
                              for r in range(3)])
                sample = convert_pose(m, bool(p.bPoseIsValid), int(p.eTrackingResult),
                                      bool(p.bDeviceIsConnected))
                pos[k], quat[k], valid[k] = sample.pos, sample.quat, sample.valid
                self.reasons[role] = sample.reason
            yield PoseFrame(stamp, pos, quat, valid)
            next_time += period
            time.sleep(max(0.0, next_time - time.monotonic()))

    def close(self) -> None:
        if self._vr is not None:
            self._openvr.shutdown()
            self._vr = None
