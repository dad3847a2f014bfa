"""The hardware boundary of the public HuMI pipeline's Windows recorder, replaced for Linux as
its README says (and nothing above it): the ``openvr`` module (device poses, classes, serials,
init and shutdown), ``win_precise_time``, ``msvcrt`` (no key pressed), its Windows check and
asyncio's Windows event-loop policy. ``install(feed)`` puts them in place; ``feed(t)`` gives
the raw SteamVR poses at time ``t``: ``{serial: 3x4 matrix}``. Also puts their packages on
``sys.path``."""

import asyncio
import platform
import sys
import time
import types
from pathlib import Path


def add_their_paths(root: Path) -> None:
    humi = root / "src" / "HuMI4OpenHLM"
    sys.path[:0] = [str(humi / "packages" / "htc_interface" / "src"), str(humi / "src"),
                    str(humi / "src" / "scripts")]


class _Pose:
    def __init__(self, m34) -> None:
        self.bPoseIsValid = True
        self.mDeviceToAbsoluteTracking = m34


class _VRSystem:
    def __init__(self, feed) -> None:
        self._feed = feed
        self._serials: list[str] = []

    def getDeviceToAbsoluteTrackingPose(self, universe, predicted, count):  # noqa: N802
        poses = self._feed(time.time())
        self._serials = list(poses)
        out = [_Pose(poses[s]) for s in self._serials]
        invalid = _Pose(None)
        invalid.bPoseIsValid = False
        return out + [invalid] * (count - len(out))

    def getTrackedDeviceClass(self, index):  # noqa: N802
        return 3  # TrackedDeviceClass_GenericTracker

    def getStringTrackedDeviceProperty(self, index, prop):  # noqa: N802
        return self._serials[index]


def install(feed=lambda t: {}) -> None:
    openvr = types.ModuleType("openvr")
    openvr.TrackingUniverseStanding = 1
    openvr.k_unMaxTrackedDeviceCount = 64
    openvr.TrackedDeviceClass_GenericTracker = 3
    openvr.Prop_SerialNumber_String = 1002
    openvr.VRApplication_Other = 4
    openvr.IVRSystem = _VRSystem
    openvr.init = lambda kind: None
    openvr.shutdown = lambda: None
    openvr.VRSystem = lambda: _VRSystem(feed)
    wpt = types.ModuleType("win_precise_time")
    wpt.time, wpt.sleep = time.time, time.sleep
    msvcrt = types.ModuleType("msvcrt")
    msvcrt.kbhit = lambda: False
    msvcrt.getwch = lambda: ""
    sys.modules.update(openvr=openvr, win_precise_time=wpt, msvcrt=msvcrt)
    platform.system = lambda: "Windows"
    asyncio.WindowsSelectorEventLoopPolicy = asyncio.DefaultEventLoopPolicy
