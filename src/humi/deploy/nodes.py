"""The two nodes of the hierarchy and the ZeroMQ links between them.

**Links.** The robot binds two sockets on ``PORT`` and ``PORT + 1``: a PULL socket that
receives chunks, heartbeats, commands and clock requests, and a PUB socket that publishes
the state (every control step) and clock replies. The workstation connects a PUSH and a SUB
socket to them (``--robot tcp://HOST:PORT``). Nothing blocks: a message that cannot be queued
is dropped and counted (a stale chunk is worth less than a late control step).

**Low-level node** (:class:`LowLevelNode`, on the robot, 50 Hz): each tick drains the
inbox (every message schema-checked by :func:`humi.deploy.protocol.decode` and sequence-
gated; rejects are logged, never executed), reads the backend, checks safety, runs the
controller on the latest chunk and sends the targets with the policy's PD gains. It starts
in ``waiting`` and runs only after a ``resume`` command with a fresh chunk and heartbeat.
Any of these puts it in ``hold`` and logs why: no heartbeat for ``heartbeat_timeout_s``
(0.2 s), the chunk's start older than ``max_chunk_age_s`` (1 s), a joint past its limits, a
non-finite action. Only a new ``resume`` leaves the hold.

The hold is the student standing still: it keeps balancing on a stationary command (every
keypoint held where the robot has it at that moment, zero displacement for the blind ones),
because a humanoid on joint PD alone falls over (measured: the G1 in the default stance
collapses within 3 s even with 8 times the policy's gains). Only when the policy itself is
the fault (a non-finite action, a joint past its limits) does the node fall back to a
damped posture: targets blended from where the robot is to the default stance over
``hold_blend_s``, damping raised ``hold_damping_scale`` times. While ``waiting`` for the
first resume the robot holds its posture on PD (the simulated one hangs still, as on a
gantry).

**High-level node** (:class:`HighLevelNode`, on the workstation, 5 Hz): a clock handshake
(the robot's clock is the shared clock), then heartbeats at 20 Hz and a chunk every 0.2 s
from its source: the trained policy on camera frames (:class:`PolicySource`) or a recorded
demonstration (:class:`OracleSource`), both referenced to the previous chunk's target.
"""

from __future__ import annotations

import json
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from humi.deploy.controller import KeypointKinematics, LowLevelController, RobotState
from humi.deploy.protocol import (
    ChunkMessage,
    Command,
    Heartbeat,
    ProtocolError,
    SequenceGate,
    StateMessage,
    SyncReply,
    SyncRequest,
    clock_offset,
    decode,
    encode,
)
from humi.errors import HumiError
from humi.highlevel.actions import Chunk

Clock = Callable[[], float]


def parse_endpoint(endpoint: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` to ``(HOST, PORT)``."""
    if not endpoint.startswith("tcp://") or ":" not in endpoint[6:]:
        raise HumiError(f"{endpoint!r}: expected tcp://HOST:PORT")
    host, port = endpoint[6:].rsplit(":", 1)
    try:
        return host, int(port)
    except ValueError:
        raise HumiError(f"{endpoint!r}: the port is not a number") from None


class RobotLink:
    """The robot's side: PULL on ``port`` (inbox), PUB on ``port + 1`` (state, replies)."""

    def __init__(self, port: int, host: str = "*") -> None:
        import zmq

        self._zmq = zmq
        ctx = zmq.Context.instance()
        self.inbox = ctx.socket(zmq.PULL)
        self.inbox.setsockopt(zmq.LINGER, 0)
        self.inbox.setsockopt(zmq.RCVHWM, 100)
        self.outbox = ctx.socket(zmq.PUB)
        self.outbox.setsockopt(zmq.LINGER, 0)
        self.outbox.setsockopt(zmq.SNDHWM, 100)
        try:
            self.inbox.bind(f"tcp://{host}:{port}")
            self.outbox.bind(f"tcp://{host}:{port + 1}")
        except zmq.ZMQError as exc:
            raise HumiError(f"cannot listen on ports {port} and {port + 1}: {exc}") from None
        self.dropped = 0

    def receive(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.inbox.recv(self._zmq.NOBLOCK))
            except self._zmq.Again:
                return out

    def wait(self, timeout_s: float) -> bool:
        """Block until a message is waiting or ``timeout_s`` passes."""
        return bool(self.inbox.poll(max(0, int(timeout_s * 1000))))

    def send(self, data: bytes) -> None:
        try:
            self.outbox.send(data, self._zmq.NOBLOCK)
        except self._zmq.Again:
            self.dropped += 1

    def close(self) -> None:
        self.inbox.close()
        self.outbox.close()


class WorkstationLink:
    """The workstation's side: PUSH to the robot's inbox, SUB to its state."""

    def __init__(self, endpoint: str) -> None:
        import zmq

        self._zmq = zmq
        host, port = parse_endpoint(endpoint)
        ctx = zmq.Context.instance()
        self.outbox = ctx.socket(zmq.PUSH)
        self.outbox.setsockopt(zmq.LINGER, 0)
        self.outbox.setsockopt(zmq.SNDHWM, 20)
        self.outbox.connect(f"tcp://{host}:{port}")
        self.inbox = ctx.socket(zmq.SUB)
        self.inbox.setsockopt(zmq.LINGER, 0)
        self.inbox.setsockopt(zmq.SUBSCRIBE, b"")
        self.inbox.connect(f"tcp://{host}:{port + 1}")
        self.dropped = 0

    def send(self, data: bytes) -> None:
        try:
            self.outbox.send(data, self._zmq.NOBLOCK)
        except self._zmq.Again:
            self.dropped += 1

    def receive(self, timeout_s: float = 0.0) -> list[bytes]:
        out = []
        if self.inbox.poll(int(timeout_s * 1000)):
            while True:
                try:
                    out.append(self.inbox.recv(self._zmq.NOBLOCK))
                except self._zmq.Again:
                    break
        return out

    def close(self) -> None:
        self.inbox.close()
        self.outbox.close()


class EventLog:
    """JSON lines: one record per event and, when ``ticks``, per control step."""

    def __init__(self, path: str | Path | None, ticks: bool = True) -> None:
        self.path = Path(path) if path else None
        self.ticks = ticks
        self._file = open(self.path, "w", buffering=1) if self.path else None  # noqa: SIM115

    def write(self, record: dict) -> None:
        if record.get("event") not in (None, "tick", "overrun"):
            print(f"humi deploy: {record['event']}: {record.get('reason', '')}".rstrip(": "),
                  file=sys.stderr)
        if self._file is not None and (self.ticks or record.get("event") != "tick"):
            self._file.write(json.dumps(record) + "\n")

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


@dataclass
class SafetyConfig:
    heartbeat_timeout_s: float = 0.2
    """Four missed heartbeats at 20 Hz: a hold within 0.22 s of the last one."""
    max_chunk_age_s: float = 1.0
    """A chunk made longer ago than this is stale (its source has stopped)."""
    joint_limit_margin: float = 0.02
    """Radians past a joint's hard limit that count as an excursion."""
    hold_damping_scale: float = 2.0
    hold_blend_s: float = 1.0


@dataclass
class LoopStats:
    periods: list[float] = field(default_factory=list)
    """Tick start to tick start, s (one fewer than the ticks)."""
    compute: list[float] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    """The mode after each tick (``hold-stand``, ``hold-posture`` for the holds)."""
    chunk_latency: list[float] = field(default_factory=list)
    """Arrival minus the ``sent`` stamp (the high level stamps chunks on the robot's clock)
    of every accepted chunk, s."""

    def summary(self, rate: float, modes: tuple[str, ...] | None = None) -> dict:
        """Period jitter (|period - 1/rate|) and compute time, of the periods that ended in
        one of ``modes`` (all by default)."""
        keep = np.array([modes is None or m in modes for m in self.modes], bool)
        p = np.asarray(self.periods)[keep[1:len(self.periods) + 1]] * 1e3  # ending in mode
        c = np.asarray(self.compute)[keep[:len(self.compute)]] * 1e3
        if len(p) == 0:
            return {"ticks": 0}
        jitter = np.abs(p - 1e3 / rate)
        lat = np.asarray(self.chunk_latency) * 1e3
        latency = {} if len(lat) == 0 else {
            "chunks": len(lat), "chunk_latency_p50_ms": float(np.percentile(lat, 50)),
            "chunk_latency_p99_ms": float(np.percentile(lat, 99))}
        return {**latency,"periods": len(p), "period_mean_ms": float(p.mean()),
                "jitter_p50_ms": float(np.percentile(jitter, 50)),
                "jitter_p99_ms": float(np.percentile(jitter, 99)),
                "jitter_max_ms": float(jitter.max()),
                "compute_p50_ms": float(np.percentile(c, 50)),
                "compute_p99_ms": float(np.percentile(c, 99))}


class LowLevelNode:
    """The robot's 50 Hz loop (see the module docstring)."""

    def __init__(self, controller: LowLevelController, backend, link: RobotLink | None = None,
                 safety: SafetyConfig | None = None, log: EventLog | None = None,
                 clock: Clock = time.monotonic) -> None:
        self.controller = controller
        self.backend = backend
        self.link = link
        self.safety = safety or SafetyConfig()
        self.log = log or EventLog(None)
        self.clock = clock
        self.mode, self.reason = "waiting", "no resume command yet"
        self.hold_kind = ""
        """``stand`` (the policy on a stationary command) or ``posture`` (damped PD)."""
        self._stand_chunk: Chunk | None = None
        self.chunk: Chunk | None = None
        self.session: int | None = None
        self.gate = SequenceGate()
        self.last_heartbeat: float | None = None
        self.rejected = 0
        self._seq = 0
        self._hold_from: np.ndarray | None = None
        self._hold_since = 0.0
        self._last_state: RobotState | None = None
        self.stats = LoopStats()

    # ------------------------------------------------------------------ messages

    def receive(self, data: bytes, now: float) -> None:
        """Check one incoming message and act on it; a bad one is logged and dropped."""
        try:
            message = decode(data)
            if isinstance(message, SyncRequest):
                if message.session != self.session:  # a (new) high level: adopt it
                    if self.mode == "run":  # it takes over through the hold, never in motion
                        self.hold(now, f"high-level session {message.session} took over")
                    self.session = message.session
                    self.gate.reset()
                    self.log.write({"t": now, "event": "session", "reason":
                                    f"high-level session {message.session}"})
                if self.link is not None:
                    self.link.send(encode(SyncReply(message.seq, self.clock(), message.t0, now,
                                                    self.clock(), session=message.session)))
                return
            if message.session != self.session:
                raise ProtocolError(f"{type(message).__name__} from session "
                                    f"{message.session}, not the current {self.session} "
                                    "(a high level must start with a clock handshake)")
            kind = type(message).__name__
            self.gate.accept(kind, message.seq)
            if isinstance(message, ChunkMessage):
                chunk = message.chunk.select(self.controller.config.keypoints)
                if self.chunk is not None and chunk.start is not None and \
                        self.chunk.start is not None and chunk.start < self.chunk.start:
                    raise ProtocolError("chunk made before the current one")
                self.chunk = chunk
                self.last_heartbeat = now  # a chunk is a sign of life too
                self.stats.chunk_latency.append(now - message.sent)  # sent on our clock
            elif isinstance(message, Heartbeat):
                self.last_heartbeat = now
            elif isinstance(message, Command):
                if message.action == "resume":
                    self.resume(now)
                else:
                    self.hold(now, "hold commanded")
            else:
                raise ProtocolError(f"{kind} is not for the robot")
        except (ProtocolError, HumiError) as exc:
            self.rejected += 1
            self.log.write({"t": now, "event": "rejected", "reason": str(exc)})

    # ------------------------------------------------------------------ safety

    def fault(self, now: float, state: RobotState) -> str | None:
        s = self.safety
        if self.last_heartbeat is None or now - self.last_heartbeat > s.heartbeat_timeout_s:
            return "heartbeat lost" if self.last_heartbeat is not None else "no heartbeat"
        if self.chunk is None:
            return "no chunk"
        start = self.chunk.start if self.chunk.start is not None else self.chunk.time[0]
        if now - start > s.max_chunk_age_s:
            return f"stale chunk ({now - start:.2f} s old)"
        return self._excursion(state)

    def resume(self, now: float) -> None:
        state = self._last_state
        why = self.fault(now, state) if state is not None else "no state yet"
        if why is not None:
            self.log.write({"t": now, "event": "resume refused", "reason": why})
            return
        self.controller.reset()
        self.mode, self.reason = "run", ""
        self.log.write({"t": now, "event": "resume", "reason": "resume commanded"})

    def hold(self, now: float, reason: str, kind: str = "stand") -> None:
        """Enter (or, for ``posture``, escalate) the safe hold."""
        if self.mode == "hold" and (self.hold_kind == "posture" or kind == "stand"):
            return
        self.mode, self.reason, self.hold_kind = "hold", reason, kind
        self._hold_from = None
        self._hold_since = now
        self._stand_chunk = None
        self.log.write({"t": now, "event": "hold", "reason": reason, "kind": kind})

    def _stand(self, now: float, state: RobotState) -> Chunk:
        """A chunk that holds every keypoint where the robot has it now, forever."""
        if self._stand_chunk is None:
            pos, quat = self.controller.keypoint_poses(state)
            widths = (self.chunk.widths_at(now) if self.chunk is not None
                      else np.zeros((1, 2)))
            self._stand_chunk = Chunk(
                time=np.array([now + 0.05]), keypoints=self.controller.config.keypoints,
                pos=pos[None], quat=quat[None], widths=widths, reference_pos=pos,
                reference_quat=quat, start=now)
        return self._stand_chunk

    def _hold_targets(self, now: float, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        c = self.controller
        if self._hold_from is None:
            self._hold_from = np.clip(state.joint_pos, c.lower, c.upper)
            self._hold_since = now
        # Waiting (never run yet) keeps the posture; a hold blends to the default stance.
        blend = 0.0 if self.mode == "waiting" else min(
            1.0, (now - self._hold_since) / max(self.safety.hold_blend_s, 1e-6))
        target = (1 - blend) * self._hold_from + blend * c.default_joint_pos
        target[c.gripper_index] = self._hold_from[c.gripper_index]
        return target, c.damping * self.safety.hold_damping_scale

    # ------------------------------------------------------------------ loop

    def tick(self, now: float) -> None:
        if self.link is not None:
            for data in self.link.receive():
                self.receive(data, now)
        state = self.backend.read(now)
        self._last_state = state
        c = self.controller
        if self.mode == "run":
            why = self.fault(now, state)
            if why is None:
                if self._drive(state, self.chunk):
                    return self._report(now, state)
            else:  # the robot's own state at fault: no stand-in-place on it
                self.hold(now, why, "stand" if self._excursion(state) is None else "posture")
        if self.mode == "hold" and self.hold_kind == "stand":
            excursion = self._excursion(state)
            if excursion is not None:
                self.hold(now, excursion, "posture")
            elif self._drive(state, self._stand(now, state)):
                return self._report(now, state)
        if self.mode == "waiting" and hasattr(self.backend, "idle"):
            self.backend.idle()
        else:
            targets, damping = self._hold_targets(now, state)
            self.backend.send(targets, c.stiffness, damping)
        self._report(now, state)

    def _drive(self, state: RobotState, chunk: Chunk) -> bool:
        """One policy step on ``chunk``; False (nothing sent, posture hold) where the
        observation or the action is not finite."""
        c = self.controller
        try:
            out = c.step(state, chunk)  # OnnxPolicy refuses a non-finite observation
            why = None if np.all(np.isfinite(out.joint_targets)) else "non-finite action"
        except HumiError as exc:
            why = str(exc)
        if why is not None:
            self.hold(state.time, why, "posture")
            return False
        self.backend.send(out.joint_targets, c.stiffness, c.damping)
        return True

    def _excursion(self, state: RobotState) -> str | None:
        """A fault of the robot's own state (no stand-in-place on it)."""
        if not (np.all(np.isfinite(state.base_pos)) and np.all(np.isfinite(state.base_quat))):
            return "pelvis tracking lost"
        if not np.all(np.isfinite(state.joint_pos)):
            return "non-finite joint state"
        c, margin = self.controller, self.safety.joint_limit_margin
        over = (state.joint_pos < c.lower - margin) | (state.joint_pos > c.upper + margin)
        if over.any():
            return "joint limit excursion: " + ", ".join(c.joint_names[i] for i in
                                                          np.flatnonzero(over))
        return None

    def _report(self, now: float, state: RobotState) -> None:
        self._seq += 1
        if self.link is not None:
            self.link.send(encode(StateMessage(self._seq, self.clock(), state, self.mode,
                                               self.reason, session=self.session or 0)))
        self.log.write({"t": now, "event": "tick", "mode": self.mode, "hold": self.hold_kind,
                        "pelvis": [round(float(x), 4) for x in state.base_pos]})

    def run(self, duration_s: float | None = None, rate: float = 50.0,
            stop: Callable[[], bool] | None = None, spin: bool = True) -> LoopStats:
        """Tick at ``rate`` on the wall clock until ``duration_s`` or ``stop()``; ``spin``
        busy-waits between ticks (one core, as real-time loops do)."""
        period = 1.0 / rate
        start = self.clock()
        next_tick, last = start, None
        while duration_s is None or self.clock() - start < duration_s:
            if stop is not None and stop():
                break
            # Messages are handled on arrival, between ticks (clock replies carry their true
            # times, chunks are ready for the next tick); none in the last 0.5 ms, so that
            # handling never delays a tick. Spinning keeps the wake-up latency of a sleeping
            # thread (milliseconds in a VM) out of both; without it the loop waits on the
            # socket and sleeps, and spins only the last millisecond.
            while (remaining := next_tick - self.clock()) > 0:
                if self.link is None:
                    if remaining > 1e-3:
                        time.sleep(remaining - 1e-3)
                elif spin:
                    if remaining > 5e-4:
                        for data in self.link.receive():
                            self.receive(data, self.clock())
                elif remaining > 2e-3:
                    if self.link.wait(remaining - 2e-3):
                        for data in self.link.receive():
                            self.receive(data, self.clock())
                elif remaining > 1e-3:
                    time.sleep(remaining - 1e-3)
            now = self.clock()
            if last is not None:
                self.stats.periods.append(now - last)
            last = now
            self.tick(now)
            self.stats.compute.append(self.clock() - now)
            self.stats.modes.append(self.mode if self.mode != "hold" else
                                    f"hold-{self.hold_kind}")
            next_tick += period
            if self.clock() > next_tick + period:  # fell behind: skip, do not burst
                self.log.write({"t": now, "event": "overrun",
                                "reason": f"{(self.clock() - next_tick) * 1e3:.1f} ms late"})
                next_tick = self.clock()
        return self.stats


# ---------------------------------------------------------------------- high level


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
                raise HumiError(f"no clock reply from the robot in {timeout_s:.0f} s (is "
                                "`humi deploy lowlevel` running and reachable?)")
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
