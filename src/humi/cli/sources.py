"""``--source``: the pose source of ``humi record``, ``humi preview`` and ``humi serve-trackers``
from its spelling. It picks among every layer's sources, so it lives with the command line:

* ``bvh:FILE``: a mocap clip played at real time on the wall clock, looping (a stand-in for a
  demonstrator wearing trackers; :class:`~humi.capture.source.PacedSource`);
* ``replay:SESSION``: a recorded session played back at real time (``speed`` > 1 faster);
* ``openvr``: Vive trackers through SteamVR (:mod:`humi.capture.openvr`);
* ``humi-rpc:tcp://HOST:4242[#PRESET]``: the public HuMI recorder's tracker link
  (:mod:`humi.interop.humi_rpc`), its poses in humi's keypoint frames by that pipeline's
  first-frame calibration (``PRESET``: its task config, default ``default``).
"""

from __future__ import annotations

from pathlib import Path

from humi.capture.session import Session
from humi.capture.source import PacedSource, Source, session_targets
from humi.errors import ConfigError, InputError


def make_source(spec: str, speed: float = 1.0) -> Source:
    """A source from its ``--source`` spelling (see the module docstring)."""
    kind, _, arg = spec.partition(":")
    if kind == "bvh":
        if not arg:
            raise ConfigError("--source bvh:FILE needs a file")
        from humi.capture.mocap import BVHSource

        clip = BVHSource(Path(arg))
        return PacedSource(clip.robot_targets(), loop=True, speed=speed, name=f"bvh:{arg}")
    if kind == "replay":
        if not arg:
            raise ConfigError("--source replay:SESSION needs a session directory")
        session = Session.open(arg)
        if session.calibration is None:  # raw tracker poses: the preview can calibrate them
            return PacedSource(session_targets(session), loop=False, speed=speed,
                               name=f"replay:{arg}", raw_trackers=True)
        return PacedSource(session_targets(session).in_robot_convention(
            session.calibration.pelvis_height_scale), loop=False, speed=speed,
            name=f"replay:{arg}")
    if kind == "openvr":
        from humi.capture.openvr import OpenVRSource

        return OpenVRSource.from_session_config(arg or None)
    if kind == "humi-rpc":
        from humi.interop.humi_rpc import HumiRpcSource

        endpoint, _, preset = arg.partition("#")
        if not endpoint.startswith("tcp://"):
            raise ConfigError(f"--source {spec!r}: humi-rpc:tcp://HOST:PORT[#PRESET]")
        return HumiRpcSource(endpoint, preset=preset or "default")
    raise InputError(f"unknown source {spec!r}: use openvr, bvh:FILE, replay:SESSION or "
                    "humi-rpc:tcp://HOST:PORT")
