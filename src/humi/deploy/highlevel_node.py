"""The workstation's node of the hierarchy and its chunk sources.

**High-level node** (:class:`HighLevelNode`, on the workstation, 5 Hz): a clock handshake
(the robot's clock is the shared clock), then heartbeats at 20 Hz and a chunk every 0.2 s
from its source: the trained policy on camera frames (:class:`PolicySource`) or a recorded
demonstration (:class:`OracleSource`), both referenced to the previous chunk's target.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from humi.deploy.controller import KeypointKinematics, RobotState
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
from humi.errors import HumiError
from humi.highlevel.actions import Chunk


class ChunkSource(Protocol):
    keypoints: tuple[str, ...]

    def chunk(self, t: float, state: RobotState) -> Chunk | None: ...

    def done(self, t: float) -> bool: ...


class OracleSource:
    """A recorded demonstration replayed as chunks from the first call on (its clock starts
    then), referenced like a trained policy's (:class:`humi.deploy.oracle.OracleChunker`)."""

    def __init__(self, chunker, kinematics: KeypointKinematics | None = None,
                 loop: bool = False) -> None:
        """``loop`` replays the demonstration again and again (for soak tests)."""
        self.chunker = chunker
        self.keypoints = chunker.config.keypoints
        self.kinematics = kinematics or KeypointKinematics(self.keypoints)
        self.t_start: float | None = None
        self.loop = loop

    def chunk(self, t: float, state: RobotState) -> Chunk:
        if self.t_start is None:
            self.t_start = t
        while self.loop and t - self.t_start > self.chunker.demo.duration:
            self.t_start += self.chunker.demo.duration
        pos, quat = self.kinematics.poses(state)
        return self.chunker.chunk(t - self.t_start, pos, quat, clock_offset=self.t_start)

    def done(self, t: float) -> bool:
        return (not self.loop and self.t_start is not None
                and t - self.t_start > self.chunker.demo.duration)


class PolicySource:
    """The trained high-level policy on the latest camera frames and the robot's recent
    joint angles (3 steps at 20 Hz), referenced to the previous chunk's target."""

    def __init__(self, policy, cameras, kinematics: KeypointKinematics | None = None,
                 reference: str = "target") -> None:
        from humi.highlevel.actions import ChunkReference

        self.policy = policy
        self.cameras = cameras
        self.keypoints = policy.action_config.keypoints
        self.kinematics = kinematics or KeypointKinematics(self.keypoints)
        self.reference = ChunkReference(reference)
        self._joints: list[tuple[float, np.ndarray]] = []

    def observe(self, state: RobotState) -> None:
        self._joints.append((state.time, np.asarray(state.joint_pos)))
        self._joints = self._joints[-64:]

    def chunk(self, t: float, state: RobotState) -> Chunk:
        self.observe(state)
        times = np.array([j[0] for j in self._joints])
        wanted = t - np.arange(2, -1, -1) * 0.05
        idx = np.clip(np.searchsorted(times, wanted), 0, len(times) - 1)
        pos, quat = self.kinematics.poses(state)
        ref_pos, ref_quat = self.reference.reference(t, pos, quat)
        frames = self.cameras.read(t)
        obs = {"camera0_rgb": frames[0], "camera1_rgb": frames[1],
               "joint_pos": np.stack([self._joints[i][1] for i in idx]), "time": t,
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
        self.chunks_sent = 0

    def _next(self) -> int:
        self._seq += 1
        return self._seq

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
                raise HumiError(f"no clock reply from the robot in {timeout_s:.0f} s (is "
                                "`humi deploy lowlevel` running and reachable? this node "
                                f"connects {keys})")
            seq = self._next()
            self.link.send(encode(SyncRequest(seq, self.clock(), self.clock(),
                                              session=self.session)))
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
        next_chunk = next_beat = start
        resumed = not resume
        while duration_s is None or self.clock() - start < duration_s:
            if stop is not None and stop():
                break
            self._drain(0.005)
            now = self.clock()
            if now >= next_beat:
                self.link.send(encode(Heartbeat(self._next(), now, session=self.session)))
                next_beat += 1.0 / self.heartbeat_hz
            if now >= next_chunk and self.state is not None:
                t = self.robot_time()
                if self.source.done(t):
                    break
                chunk = self.source.chunk(t, self.state)
                if chunk is not None:
                    # Stamped on the robot's clock, so the robot can measure the latency.
                    self.link.send(encode(ChunkMessage(self._next(), self.robot_time(), chunk,
                                                       session=self.session)))
                    self.chunks_sent += 1
                    if not resumed:
                        self.link.send(encode(Command(self._next(), now, "resume",
                                                      session=self.session)))
                        resumed = True
                next_chunk += 1.0 / self.rate
        return self.chunks_sent
