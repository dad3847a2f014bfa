"""The workstation's node of the hierarchy and its chunk sources.

**High-level node** (:class:`HighLevelNode`, on the workstation, 5 Hz): a clock handshake
(the robot's clock is the shared clock), then heartbeats at 20 Hz from their own thread and a
chunk every 0.2 s from its source: the trained policy on camera frames (:class:`PolicySource`)
or a recorded demonstration (:class:`OracleSource`), both referenced to the previous chunk's
target. Every state message from the robot is handed to the source as it arrives (the
policy's joint history is sampled from them at the training's 20 Hz). A chunk whose inference
overran the period is counted and logged (``late chunk``), and the schedule moves on from
now rather than bursting; the heartbeats never wait for inference, so a slow chunk does not
by itself make the robot hold (its own chunk-age check still does, if chunks stop coming).
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from humi.deploy.controller import KeypointKinematics, RobotState
from humi.deploy.joint_history import JointHistory
from humi.deploy.links import EventLog, WorkstationLink
from humi.deploy.lowlevel_node import Clock
from humi.deploy.protocol import (
    ChunkMessage,
    Command,
    Heartbeat,
    ProtocolError,
    StateMessage,
    SyncReply,
    SyncRequest,
    clock_offset,
    decode,
    encode,
)
from humi.errors import InputError
from humi.highlevel.actions import Chunk


class ChunkSource(Protocol):
    keypoints: tuple[str, ...]

    def observe(self, state: RobotState) -> None:
        """Each state from the robot's stream, as it arrives."""

    def chunk(self, t: float, state: RobotState) -> Chunk | None: ...

    def done(self, t: float) -> bool: ...


class OracleSource:
    """A recorded demonstration replayed as chunks from the first call on (its clock starts
    then), referenced like a trained policy's (:class:`humi.deploy.oracle.OracleChunker`)."""

    def __init__(self, chunker, kinematics: KeypointKinematics | None = None,
                 loop: bool = False, anchor: bool = False) -> None:
        """``loop`` replays the demonstration again and again (for soak tests); ``anchor``
        moves it, at the first chunk, to start where the robot's pelvis is
        (:meth:`humi.deploy.oracle.Demonstration.anchored`)."""
        self.chunker = chunker
        self.keypoints = chunker.config.keypoints
        self.kinematics = kinematics or KeypointKinematics(self.keypoints)
        self.t_start: float | None = None
        self.loop = loop
        self.anchor = anchor

    def observe(self, state: RobotState) -> None:
        """The demonstration needs no state history."""

    def chunk(self, t: float, state: RobotState) -> Chunk:
        if self.t_start is None:
            self.t_start = t
            if self.anchor:
                self.chunker.demo = self.chunker.demo.anchored(state.base_pos, state.base_quat)
        while self.loop and t - self.t_start > self.chunker.demo.duration:
            self.t_start += self.chunker.demo.duration
        pos, quat = self.kinematics.poses(state)
        return self.chunker.chunk(t - self.t_start, pos, quat, clock_offset=self.t_start)

    def done(self, t: float) -> bool:
        return (not self.loop and self.t_start is not None
                and t - self.t_start > self.chunker.demo.duration)


class PolicySource:
    """The trained high-level policy on the latest camera frames and the robot's recent
    joint angles (3 steps at 20 Hz, :class:`humi.deploy.joint_history.JointHistory`),
    referenced to the previous chunk's target."""

    def __init__(self, policy, cameras, kinematics: KeypointKinematics | None = None,
                 reference: str = "target") -> None:
        from humi.highlevel.actions import ChunkReference

        self.policy = policy
        self.cameras = cameras
        self.keypoints = policy.action_config.keypoints
        self.kinematics = kinematics or KeypointKinematics(self.keypoints)
        self.reference = ChunkReference(reference)
        self.history = JointHistory()
        self.history_steps = policy.policy_config.proprio_horizon
        self.history_dt = 1.0 / policy.action_config.fps

    def observe(self, state: RobotState) -> None:
        self.history.add(state.time, state.joint_pos)

    def joint_history(self, t: float) -> np.ndarray:
        """``(steps, 29)`` joint angles at the training's spacing up to ``t``."""
        return self.history.sample(t, self.history_steps, self.history_dt)

    def chunk(self, t: float, state: RobotState) -> Chunk:
        self.observe(state)
        pos, quat = self.kinematics.poses(state)
        ref_pos, ref_quat = self.reference.reference(t, pos, quat)
        frames = self.cameras.read(t)
        obs = {"camera0_rgb": frames[0], "camera1_rgb": frames[1],
               "joint_pos": self.joint_history(t), "time": t,
               "reference_pos": ref_pos, "reference_quat": ref_quat}
        chunk = self.policy.predict(obs)
        self.reference.update(chunk)
        return chunk

    def done(self, t: float) -> bool:
        return False


class HighLevelNode:
    """The workstation's loop (see the module docstring)."""

    def __init__(self, source: ChunkSource, link: WorkstationLink, rate: float = 5.0,
                 heartbeat_hz: float = 20.0, clock: Clock = time.monotonic,
                 log: EventLog | None = None) -> None:
        self.source, self.link, self.rate, self.heartbeat_hz = source, link, rate, heartbeat_hz
        self.clock = clock
        self.log = log or EventLog(None)
        self.session = random.getrandbits(31)
        self.offset: float | None = None
        self.state: RobotState | None = None
        self.robot_mode = ""
        self._seq = 0
        self._send_lock = threading.Lock()  # the heartbeat thread shares the socket
        self.chunks_sent = 0
        self.late_chunks = 0

    def _send(self, make: Callable[[int], object]) -> int:
        """Number (``make(seq)``), encode and send one message, atomically; its seq."""
        with self._send_lock:
            self._seq += 1
            self.link.send(encode(make(self._seq)))
            return self._seq

    def _beat(self, stop: threading.Event) -> None:
        period = 1.0 / self.heartbeat_hz
        while not stop.is_set():
            self._send(lambda seq: Heartbeat(seq, self.clock(), session=self.session))
            stop.wait(period)

    def _drain(self, timeout_s: float = 0.0) -> list:
        out = []
        for data in self.link.receive(timeout_s):
            try:
                message = decode(data)
            except ProtocolError as exc:
                self.log.write({"t": self.clock(), "event": "rejected", "reason": str(exc)})
                continue
            if isinstance(message, StateMessage):
                self.state, self.robot_mode = message.state, message.mode
                self.source.observe(message.state)
            out.append(message)
        return out

    def sync_clock(self, exchanges: int = 10, timeout_s: float = 5.0) -> float:
        """Offset of the robot's clock from ours (NTP over the link)."""
        samples = []
        deadline = self.clock() + timeout_s
        while len(samples) < exchanges:
            if self.clock() > deadline:
                keys = ("with these keys: the robot may hold another key pair"
                        if getattr(self.link, "secure", False) else
                        "without keys: a robot started with --keys refuses it")
                raise InputError(f"no clock reply from the robot in {timeout_s:.0f} s (is "
                                "`humi deploy lowlevel` running and reachable? this node "
                                f"connects {keys})")
            seq = self._send(lambda s: SyncRequest(s, self.clock(), self.clock(),
                                                   session=self.session))
            wait_until = self.clock() + 0.2
            while self.clock() < wait_until:
                got = [m for m in self._drain(0.02) if isinstance(m, SyncReply)
                       and m.seq == seq and m.session == self.session]
                if got:
                    r = got[0]
                    samples.append((r.t0, r.t1, r.t2, self.clock()))
                    break
        self.offset, rtt = clock_offset(samples)
        self.log.write({"t": self.clock(), "event": "clock", "reason":
                        f"offset {self.offset * 1e3:.3f} ms, round trip {rtt * 1e3:.3f} ms"})
        return self.offset

    def robot_time(self) -> float:
        return self.clock() + (self.offset or 0.0)

    def run(self, duration_s: float | None = None, resume: bool = True,
            stop: Callable[[], bool] | None = None) -> int:
        """Publish until the source is done, ``duration_s`` or ``stop()``; returns chunks
        sent."""
        if self.offset is None:
            self.sync_clock()
        start = self.clock()
        next_chunk = start
        resumed = not resume
        period = 1.0 / self.rate
        beating = threading.Event()
        beats = threading.Thread(target=self._beat, args=(beating,), daemon=True,
                                 name="humi-heartbeat")
        beats.start()
        try:
            while duration_s is None or self.clock() - start < duration_s:
                if stop is not None and stop():
                    break
                self._drain(0.005)
                now = self.clock()
                if now < next_chunk or self.state is None:
                    continue
                t = self.robot_time()
                if self.source.done(t):
                    break
                chunk = self.source.chunk(t, self.state)
                if chunk is not None:
                    # Stamped on the robot's clock, so the robot can measure the latency.
                    self._send(lambda s, c=chunk: ChunkMessage(s, self.robot_time(), c,
                                                               session=self.session))
                    self.chunks_sent += 1
                    if not resumed:
                        self._send(lambda s: Command(s, self.clock(), "resume",
                                                     session=self.session))
                        resumed = True
                took = self.clock() - now
                next_chunk += period
                if took > period:
                    self.late_chunks += 1
                    self.log.write({"t": self.clock(), "event": "late chunk", "reason":
                                    f"inference took {took * 1e3:.0f} ms, over the "
                                    f"{period * 1e3:.0f} ms period"})
                next_chunk = max(next_chunk, self.clock())  # behind: move on, never burst
        finally:
            beating.set()
            beats.join(timeout=1.0)
        return self.chunks_sent
