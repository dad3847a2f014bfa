"""The messages between the high-level workstation and the robot: msgpack, versioned,
schema-checked on arrival.

Every message is a msgpack map with ``v`` (:data:`PROTOCOL_VERSION`), ``type``, ``seq`` (a
per-sender counter), ``sent`` (the sender's clock; chunks: the robot's, as the high level
estimates it, so the robot can measure their latency) and ``session`` (a high-level node's run:
the robot adopts a new session only through a clock handshake, then ignores the old one).
Arrays travel as ``{"shape": [...], "data": <float64 little-endian bytes>}``. Types:

==============  =========================================================================
``chunk``       an action chunk: due times on the **robot's clock** (the shared clock),
                keypoint names, absolute positions and wxyz rotations, gripper widths, the
                reference pose, which keypoints are blind, when it was made
``state``       the robot: joint positions and velocities, pelvis IMU rates, pelvis pose
                (tracker), gripper widths, the controller's mode and why
``heartbeat``   the high level is alive
``command``     ``resume`` (leave the safe hold) or ``hold``
``sync``        clock handshake request (``t0``: high-level clock)
``sync_reply``  ``t0`` echoed, ``t1`` robot clock on arrival, ``t2`` robot clock on reply
==============  =========================================================================

:func:`decode` rejects, with the reason, anything else: another version, an unknown type, a
missing or mistyped field, an array of the wrong shape, a non-finite number, a rotation that
is not a unit quaternion, due times that do not increase. The clock handshake is NTP's: with
:math:`t_0..t_3` the offset (robot minus workstation) is
:math:`((t_1 - t_0) + (t_2 - t_3)) / 2`, taken from the exchange with the smallest round
trip :math:`(t_3 - t_0) - (t_2 - t_1)` (:func:`clock_offset`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from humi.deploy.controller import RobotState
from humi.errors import InputError
from humi.highlevel.actions import Chunk
from humi.robot import BLIND_KEYPOINTS, KEYPOINT_NAMES

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 1 << 20
MAX_CHUNK_STEPS = 256
COMMANDS = ("resume", "hold")
MODES = ("waiting", "run", "hold")


class ProtocolError(InputError):
    """A message that must not be executed (malformed, wrong version, out of order)."""


@dataclass
class ChunkMessage:
    seq: int
    sent: float
    chunk: Chunk
    session: int = 0


@dataclass
class StateMessage:
    seq: int
    sent: float
    state: RobotState
    mode: str = "waiting"
    reason: str = ""
    session: int = 0


@dataclass
class Heartbeat:
    seq: int
    sent: float
    session: int = 0


@dataclass
class Command:
    seq: int
    sent: float
    action: str
    session: int = 0


@dataclass
class SyncRequest:
    seq: int
    sent: float
    t0: float
    session: int = 0


@dataclass
class SyncReply:
    seq: int
    sent: float
    t0: float
    t1: float
    t2: float
    session: int = 0


Message = ChunkMessage | StateMessage | Heartbeat | Command | SyncRequest | SyncReply


def _array(value: Any) -> dict:
    a = np.ascontiguousarray(value, dtype="<f8")
    return {"shape": list(a.shape), "data": a.tobytes()}


def encode(message: Message) -> bytes:
    base = {"v": PROTOCOL_VERSION, "seq": int(message.seq), "sent": float(message.sent),
            "session": int(message.session)}
    if isinstance(message, ChunkMessage):
        c = message.chunk
        blind = c.blind if len(c.blind) else np.array([k in BLIND_KEYPOINTS for k in c.keypoints])
        body = {"type": "chunk", "keypoints": list(c.keypoints), "time": _array(c.time),
                "pos": _array(c.pos), "quat": _array(c.quat), "widths": _array(c.widths),
                "reference_pos": _array(c.reference_pos),
                "reference_quat": _array(c.reference_quat),
                "blind": [bool(b) for b in blind],
                "start": None if c.start is None else float(c.start)}
    elif isinstance(message, StateMessage):
        s = message.state
        body = {"type": "state", "time": float(s.time), "joint_pos": _array(s.joint_pos),
                "joint_vel": _array(s.joint_vel), "imu_lin_vel": _array(s.imu_lin_vel),
                "imu_ang_vel": _array(s.imu_ang_vel), "base_pos": _array(s.base_pos),
                "base_quat": _array(s.base_quat), "gripper_width": _array(s.gripper_width),
                "mode": message.mode, "reason": message.reason}
    elif isinstance(message, Heartbeat):
        body = {"type": "heartbeat"}
    elif isinstance(message, Command):
        body = {"type": "command", "action": message.action}
    elif isinstance(message, SyncRequest):
        body = {"type": "sync", "t0": float(message.t0)}
    elif isinstance(message, SyncReply):
        body = {"type": "sync_reply", "t0": float(message.t0), "t1": float(message.t1),
                "t2": float(message.t2)}
    else:
        raise TypeError(f"not a protocol message: {type(message).__name__}")
    return msgpack.packb({**base, **body}, use_bin_type=True)


@dataclass
class _Reader:
    raw: dict
    kind: str = field(default="")

    def get(self, key: str, types: type | tuple[type, ...]) -> Any:
        if key not in self.raw:
            raise ProtocolError(f"{self.kind} message without {key!r}")
        value = self.raw[key]
        if isinstance(value, bool) and bool not in (types if isinstance(types, tuple)
                                                    else (types,)):
            raise ProtocolError(f"{self.kind}.{key}: a boolean where a number belongs")
        if not isinstance(value, types):
            raise ProtocolError(f"{self.kind}.{key}: {type(value).__name__}, expected "
                                f"{getattr(types, '__name__', types)}")
        if isinstance(value, float) and not np.isfinite(value):
            raise ProtocolError(f"{self.kind}.{key}: not finite")
        return value

    def number(self, key: str) -> float:
        return float(self.get(key, (int, float)))

    def array(self, key: str, shape: tuple[int | None, ...]) -> np.ndarray:
        value = self.get(key, dict)
        try:
            dims, data = [int(d) for d in value["shape"]], value["data"]
        except (KeyError, TypeError, ValueError):
            raise ProtocolError(f"{self.kind}.{key}: not an array") from None
        if not isinstance(data, bytes) or any(d < 0 for d in dims):
            raise ProtocolError(f"{self.kind}.{key}: not an array")
        if len(dims) != len(shape) or any(s is not None and s != d for s, d in
                                          zip(shape, dims, strict=True)):
            raise ProtocolError(f"{self.kind}.{key}: shape {dims}, expected {list(shape)}")
        if len(data) != 8 * int(np.prod(dims)):
            raise ProtocolError(f"{self.kind}.{key}: {len(data)} bytes for shape {dims}")
        a = np.frombuffer(data, dtype="<f8").reshape(dims).astype(float)
        if not np.all(np.isfinite(a)):
            raise ProtocolError(f"{self.kind}.{key}: non-finite values")
        return a


def _unit(kind: str, key: str, quat: np.ndarray) -> None:
    if quat.size and np.max(np.abs(np.linalg.norm(quat, axis=-1) - 1.0)) > 1e-3:
        raise ProtocolError(f"{kind}.{key}: not unit quaternions")


def decode(data: bytes) -> Message:
    """A checked message from bytes; :class:`ProtocolError` says what is wrong."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ProtocolError("not bytes")
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"{len(data)} bytes: over the {MAX_MESSAGE_BYTES}-byte limit")
    try:
        raw = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types for garbage
        raise ProtocolError(f"not msgpack ({type(exc).__name__})") from None
    if not isinstance(raw, dict):
        raise ProtocolError("not a message map")
    version = raw.get("v")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version!r}, this side speaks "
                            f"{PROTOCOL_VERSION}")
    r = _Reader(raw, str(raw.get("type")))
    kind = r.get("type", str)
    seq, sent = int(r.get("seq", int)), r.number("sent")
    session = int(r.get("session", int))
    if seq < 0:
        raise ProtocolError(f"{kind}: negative sequence number")
    message = _decode_body(kind, r, raw, seq, sent)
    message.session = session
    return message


def _decode_body(kind: str, r: _Reader, raw: dict, seq: int, sent: float) -> Message:
    if kind == "chunk":
        names = r.get("keypoints", list)
        if not names or any(n not in KEYPOINT_NAMES for n in names) or len(set(names)) != len(
                names):
            raise ProtocolError(f"chunk.keypoints: {names!r} (use some of {KEYPOINT_NAMES})")
        k = len(names)
        t = r.array("time", (None,))
        h = len(t)
        if not 1 <= h <= MAX_CHUNK_STEPS:
            raise ProtocolError(f"chunk: {h} steps")
        if np.any(np.diff(t) <= 0):
            raise ProtocolError("chunk.time: due times do not increase")
        pos, quat = r.array("pos", (h, k, 3)), r.array("quat", (h, k, 4))
        ref_pos, ref_quat = r.array("reference_pos", (k, 3)), r.array("reference_quat", (k, 4))
        _unit(kind, "quat", quat)
        _unit(kind, "reference_quat", ref_quat)
        blind = r.get("blind", list)
        if len(blind) != k or not all(isinstance(b, bool) for b in blind):
            raise ProtocolError("chunk.blind: one boolean per keypoint")
        start = raw.get("start")
        if start is not None:
            start = r.number("start")
            if start > t[0]:
                raise ProtocolError("chunk.start: after the first due time")
        chunk = Chunk(time=t, keypoints=tuple(names), pos=pos, quat=quat,
                      widths=r.array("widths", (h, 2)), reference_pos=ref_pos,
                      reference_quat=ref_quat, blind=np.array(blind, bool), start=start)
        return ChunkMessage(seq, sent, chunk)
    if kind == "state":
        mode = r.get("mode", str)
        if mode not in MODES:
            raise ProtocolError(f"state.mode: {mode!r}")
        quat = r.array("base_quat", (4,))
        _unit(kind, "base_quat", quat)
        n = len(r.array("joint_pos", (None,)))
        state = RobotState(time=r.number("time"), joint_pos=r.array("joint_pos", (n,)),
                           joint_vel=r.array("joint_vel", (n,)),
                           imu_lin_vel=r.array("imu_lin_vel", (3,)),
                           imu_ang_vel=r.array("imu_ang_vel", (3,)),
                           base_pos=r.array("base_pos", (3,)), base_quat=quat,
                           gripper_width=r.array("gripper_width", (2,)))
        return StateMessage(seq, sent, state, mode, r.get("reason", str))
    if kind == "heartbeat":
        return Heartbeat(seq, sent)
    if kind == "command":
        action = r.get("action", str)
        if action not in COMMANDS:
            raise ProtocolError(f"command {action!r} (use one of {COMMANDS})")
        return Command(seq, sent, action)
    if kind == "sync":
        return SyncRequest(seq, sent, r.number("t0"))
    if kind == "sync_reply":
        return SyncReply(seq, sent, r.number("t0"), r.number("t1"), r.number("t2"))
    raise ProtocolError(f"unknown message type {kind!r}")


def clock_offset(exchanges: list[tuple[float, float, float, float]]) -> tuple[float, float]:
    """``(offset, round_trip)`` from NTP exchanges ``(t0, t1, t2, t3)``: the offset (robot
    clock minus ours) of the exchange with the smallest round trip."""
    if not exchanges:
        raise InputError("no clock exchanges")
    best = min(exchanges, key=lambda e: (e[3] - e[0]) - (e[2] - e[1]))
    t0, t1, t2, t3 = best
    return ((t1 - t0) + (t2 - t3)) / 2.0, (t3 - t0) - (t2 - t1)


class SequenceGate:
    """Accepts each sender's messages of a type only in increasing sequence order."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}

    def check(self, kind: str, seq: int) -> None:
        """Raise :class:`ProtocolError` unless ``seq`` is newer than the last accepted."""
        last = self.last.get(kind)
        if last is not None and seq <= last:
            raise ProtocolError(f"{kind} #{seq} out of order (last accepted #{last})")

    def accept(self, kind: str, seq: int) -> None:
        """:meth:`check`, then remember ``seq`` (call once the message is kept)."""
        self.check(kind, seq)
        self.last[kind] = seq

    def reset(self, kind: str | None = None) -> None:
        if kind is None:
            self.last.clear()
        else:
            self.last.pop(kind, None)
