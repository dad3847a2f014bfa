"""Hostile traffic for the robot link: a seeded generator of messages the robot must refuse,
and a bounded flooder that sends them at a running node (loopback only).

Used by ``tests/test_link_fuzz.py`` (every message refused, nothing of it executed) and by
``bench/deploy_latency.py --flood`` (the 50 Hz loop's jitter while it runs).

Every kind is invalid whatever the node's state: garbage bytes, truncated and oversized
frames, well-formed msgpack of the wrong shape, replays of what the real high level sent
(already accepted, so out of order), and chunks of the live session that are non-finite,
absurdly large, or made far in the robot's future, each with a sequence number far ahead so
that a node that let it advance its gate would lock the real sender out. Besides those, a
second session tries to take over with a clock handshake while the live one beats.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import msgpack
import numpy as np

from humi.deploy.protocol import (
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    ChunkMessage,
    Command,
    Heartbeat,
    SyncRequest,
    encode,
)
from humi.highlevel.actions import Chunk

KINDS = ("random bytes", "truncated", "oversized", "wrong types", "not for the robot",
         "replayed", "future chunk", "non-finite chunk", "huge chunk", "foreign session",
         "takeover")
"""What :class:`HostileMessages` makes, in turn."""

REASONS = {
    "random bytes": ("not msgpack", "not a message map", "protocol version"),
    "truncated": ("not msgpack", "not a message map", "protocol version"),
    "oversized": ("byte limit",),
    "wrong types": ("not a message map", "expected", "bytes for shape", "boolean",
                    "protocol version", "unknown message type", "negative sequence",
                    "command"),
    "not for the robot": ("is not for the robot",),
    "replayed": ("out of order",),
    "future chunk": ("in the robot's future",),
    "non-finite chunk": ("non-finite",),
    "huge chunk": ("from the pelvis",),
    "foreign session": ("a high level must start with a clock handshake",),
    "takeover": ("is live",),
}
"""Words the node's refusal of each kind contains."""

KEYPOINTS = ("pelvis", "left_gripper", "right_gripper")


def _chunk(now: float, steps: int = 8) -> Chunk:
    k = len(KEYPOINTS)
    return Chunk(time=now + np.arange(1, steps + 1) * 0.05, keypoints=KEYPOINTS,
                 pos=np.tile([0.0, 0.0, 0.75], (steps, k, 1)),
                 quat=np.tile([1.0, 0, 0, 0], (steps, k, 1)), widths=np.full((steps, 2), 0.05),
                 reference_pos=np.tile([0.0, 0.0, 0.75], (k, 1)),
                 reference_quat=np.tile([1.0, 0, 0, 0], (k, 1)), start=now)


class HostileMessages:
    """Seeded hostile messages; ``session()`` is the live session (from the robot's state
    stream), ``replays`` holds bytes the real high level has sent."""

    def __init__(self, seed: int, session: Callable[[], int], replays: deque[bytes]) -> None:
        self.rng = np.random.default_rng(seed)
        self.session = session
        self.replays = replays
        self._ahead = 10**12

    def make(self, kind: str, now: float) -> bytes:
        rng, live = self.rng, self.session()
        self._ahead += 1  # far ahead of any real sequence number
        if kind == "random bytes":
            return rng.bytes(int(rng.integers(1, 600)))
        if kind == "truncated":
            data = encode(ChunkMessage(self._ahead, now, _chunk(now), session=live))
            return data[:int(rng.integers(1, len(data) - 1))]
        if kind == "oversized":
            return b"\x00" * (MAX_MESSAGE_BYTES + 1 + int(rng.integers(0, 1000)))
        if kind == "wrong types":
            return msgpack.packb(self._wrong_types(live, now), use_bin_type=True)
        if kind == "not for the robot":
            return msgpack.packb({"v": PROTOCOL_VERSION, "type": "sync_reply",
                                  "seq": self._ahead, "sent": now, "session": live, "t0": now,
                                  "t1": now, "t2": now})
        if kind == "replayed":
            if self.replays:
                return self.replays[int(rng.integers(len(self.replays)))]
            return encode(Heartbeat(0, now, session=live))  # the oldest a sender can have
        if kind == "future chunk":
            lead = float(rng.uniform(5.0, 1e6))
            return encode(ChunkMessage(self._ahead, now, _chunk(now + lead), session=live))
        if kind == "non-finite chunk":
            chunk = _chunk(now)
            field = ("pos", "widths", "reference_pos")[int(rng.integers(3))]
            getattr(chunk, field).flat[int(rng.integers(getattr(chunk, field).size))] = \
                rng.choice([np.nan, np.inf, -np.inf])
            return encode(ChunkMessage(self._ahead, now, chunk, session=live))
        if kind == "huge chunk":
            chunk = _chunk(now)
            chunk.pos = chunk.pos + rng.choice([-1, 1]) * 10.0 ** rng.uniform(2, 300)
            return encode(ChunkMessage(self._ahead, now, chunk, session=live))
        if kind == "foreign session":
            other = live + 1 + int(rng.integers(1000))
            message = [Heartbeat(1, now, session=other),
                       Command(1, now, "resume", session=other),
                       ChunkMessage(1, now, _chunk(now), session=other)][int(rng.integers(3))]
            return encode(message)
        if kind == "takeover":
            return encode(SyncRequest(1, now, now, session=live + 1 + int(rng.integers(1000))))
        raise ValueError(kind)

    def _wrong_types(self, live: int, now: float) -> object:
        rng = self.rng
        base = {"v": PROTOCOL_VERSION, "type": "chunk", "seq": self._ahead, "sent": now,
                "session": live}
        choice = int(rng.integers(9))
        if choice == 0:
            return [1, 2, 3]
        if choice == 1:
            return {**base, "seq": "seven"}
        if choice == 2:
            return {**base, "type": "heartbeat", "sent": True}
        if choice == 3:
            return {**base, "keypoints": list(KEYPOINTS), "time": [0.1, 0.2]}
        if choice == 4:
            return {**base, "keypoints": list(KEYPOINTS),
                    "time": {"shape": [2], "data": b"\x00" * 7}}
        if choice == 5:
            return {**base, "type": "launch"}
        if choice == 6:
            return {**base, "type": "command", "action": "jump"}
        if choice == 7:
            return {**base, "v": 99}
        return {**base, "type": "heartbeat", "seq": -5}


class Flooder:
    """Sends ``count`` hostile messages (kinds in turn) at ``rate`` per second from its own
    thread, once started; stops by itself. ``sent`` counts what ZeroMQ took, per kind."""

    def __init__(self, endpoint: str, messages: HostileMessages, count: int,
                 rate: float = 1000.0, clock: Callable[[], float] = time.monotonic) -> None:
        import zmq

        self._zmq = zmq
        self.socket = zmq.Context.instance().socket(zmq.PUSH)
        self.socket.setsockopt(zmq.LINGER, 0)
        # Room for the whole flood: a node slowed by a loaded machine (two test workers on
        # two cores) then takes every message later instead of ZeroMQ dropping them here, and
        # every one of them must still be refused.
        self.socket.setsockopt(zmq.SNDHWM, max(1000, count))
        self.socket.connect(endpoint)
        self.messages, self.count, self.rate, self.clock = messages, count, rate, clock
        self.sent = dict.fromkeys(KINDS, 0)
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Flooder:
        self._thread.start()
        return self

    def join(self, timeout: float | None = None) -> None:
        """Wait for the last message, then for ZeroMQ to hand over what it still queues (a
        slow node takes it later; ``sent`` counts it, so it must arrive)."""
        self._thread.join(timeout)
        self.socket.setsockopt(self._zmq.LINGER, 30_000)
        self.socket.close()

    @property
    def total(self) -> int:
        return sum(self.sent.values())

    def _run(self) -> None:
        start = self.clock()
        for i in range(self.count):
            wait = start + i / self.rate - self.clock()
            if wait > 0:
                time.sleep(wait)
            kind = KINDS[i % len(KINDS)]
            data = self.messages.make(kind, self.clock())
            try:
                self.socket.send(data, self._zmq.NOBLOCK)
                self.sent[kind] += 1
            except self._zmq.Again:
                self.dropped += 1


def _flood_in_child(endpoint: str, seed: int, session: int, replays: list[bytes], count: int,
                    rate: float, results) -> None:
    import zmq

    flooder = Flooder(endpoint, HostileMessages(seed, lambda: session, deque(replays)),
                      count=count, rate=rate)
    flooder.start().join(timeout=count / rate + 60)
    # A spawned process ends with os._exit, which never runs ZeroMQ's linger: what its I/O
    # thread still queued would vanish (a run lost the last 8% of a flood that way). End the
    # context here, which waits (up to the linger) until everything sent was handed over.
    zmq.Context.instance().term()
    results.put((flooder.sent, flooder.dropped))


class FloodProcess:
    """A :class:`Flooder` in its own process (spawned), so that the hostile traffic never
    shares a GIL with the real high level under test: a starved heartbeat would end the live
    session, after which a takeover is rightly adopted. ``replays`` is a snapshot of what the
    real high level sent before the flood; ``session`` the live session."""

    def __init__(self, endpoint: str, seed: int, session: int, replays: list[bytes],
                 count: int, rate: float = 1000.0) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._results = ctx.Queue()
        self.count = count
        self.sent = dict.fromkeys(KINDS, 0)
        self.dropped = 0
        self._process = ctx.Process(target=_flood_in_child, daemon=True, args=(
            endpoint, seed, session, list(replays), count, rate, self._results))

    def start(self) -> FloodProcess:
        self._process.start()
        return self

    def join(self, timeout: float) -> None:
        import contextlib
        import queue

        with contextlib.suppress(queue.Empty):  # a flooder that never reported sent nothing
            self.sent, self.dropped = self._results.get(timeout=timeout)
        self._process.join(10)
        if self._process.is_alive():
            self._process.kill()

    @property
    def total(self) -> int:
        return sum(self.sent.values())
