"""The robot's node of the hierarchy: the 50 Hz loop with its safety hold.

**Low-level node** (:class:`LowLevelNode`, on the robot, 50 Hz): each tick drains the
inbox (every message schema-checked by :func:`humi.deploy.protocol.decode` and sequence-
gated; rejects are logged, never executed), reads the backend, checks safety, runs the
controller on the latest chunk and sends the targets with the policy's PD gains. It starts
in ``waiting`` and runs only after a ``resume`` command with a fresh chunk and heartbeat.
Any of these puts it in ``hold`` and logs why: no heartbeat for ``heartbeat_timeout_s``
(0.2 s), the chunk's start older than ``max_chunk_age_s`` (1 s), a joint past its limits, a
non-finite action. Only a new ``resume`` leaves the hold.

**Hostile or stale input.** A message is checked whole before anything about it is kept: a
rejected one moves no joint and does not advance the sequence gate (so a forged message
cannot lock out the real sender). A chunk is refused when it starts more than
``max_chunk_lead_s`` ahead of the robot's clock (it would pin the robot to one pose and
block every later chunk) or puts a keypoint out of reach
(:meth:`LowLevelNode._check_reach`). A new high-level session is adopted only once the
current one has gone quiet (no heartbeat for ``heartbeat_timeout_s``, so the robot is
already holding); adopting it drops the old session's chunk, so a reconnecting workstation
must send a fresh chunk and ``resume``. Messages are handled a bounded number at a time
between ticks, so a flood delays no tick; the excess waits in ZeroMQ's queue and is dropped there.

The hold is the student standing still: it keeps balancing on a stationary command (every
keypoint held where the robot has it at that moment, zero displacement for the blind ones),
because a humanoid on joint PD alone falls over (measured: the G1 in the default stance
collapses within 3 s even with 8 times the policy's gains). Only when the policy itself is
the fault (a non-finite action, a joint past its limits) does the node fall back to a
damped posture: targets blended from where the robot is to the default stance over
``hold_blend_s``, damping raised ``hold_damping_scale`` times. A controller that stands by
itself (it has ``stance_step``: :class:`humi.deploy.tracker.controller.TrackerController`)
holds in its ``stance`` instead, for a lost heartbeat or a stale chunk as for a fault of the
robot's own state (a joint past its limit): the policy brought to its standing reference
(holding a tracker's keypoints where they are froze a walking robot mid-step: it fell in 6
of 21 holds taken mid-walk on the sample, the stance in 1); only a non-finite action or
observation drops it to the damped posture. While ``waiting`` for the
first resume the robot holds its posture on PD (the simulated one hangs still, as on a
gantry); a controller that stands by itself stands in its stance instead, so a tracker
balances the robot before any high level connects.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from humi.deploy.backends import Backend
from humi.deploy.config import SafetyConfig
from humi.deploy.controller import LowLevelController, RobotState
from humi.deploy.links import EventLog, RobotLink
from humi.deploy.protocol import (
    ChunkMessage,
    Command,
    Heartbeat,
    ProtocolError,
    SequenceGate,
    StateMessage,
    SyncReply,
    SyncRequest,
    decode,
    encode,
)
from humi.errors import HumiError
from humi.highlevel.actions import Chunk

if TYPE_CHECKING:
    from humi.deploy.tracker.controller import TrackerController

Clock = Callable[[], float]
Mode = Literal["waiting", "run", "hold"]
"""``waiting`` for the first resume, ``run`` on the latest chunk, ``hold`` until a resume."""
HoldKind = Literal["", "stand", "stance", "posture"]
"""How the robot holds: ``stand`` (the policy on a stationary command), ``stance`` (a
controller that stands by itself, a released tracker, on its standing reference) or
``posture`` (damped PD towards the default stance); empty outside a hold."""
_HOLD_RANK = {"": 0, "stand": 1, "stance": 2, "posture": 3}


FALL_PELVIS_HEIGHT_M = 0.5
"""A pelvis below this has fallen (the G1 stands at 0.78 m, squats to about 0.55 m)."""
FALL_TILT_RAD = 0.8
"""A pelvis tilted further than this has fallen (mjlab's anchor termination)."""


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
    pelvis_height: list[float] = field(default_factory=list)
    """The pelvis's height after each tick, m."""
    pelvis_tilt: list[float] = field(default_factory=list)
    """The angle between the pelvis's up axis and the world's after each tick, rad."""

    def record_posture(self, state: RobotState) -> None:
        from humi.geometry import quat_rotate

        up = quat_rotate(state.base_quat, [0.0, 0.0, 1.0])
        self.pelvis_height.append(float(state.base_pos[2]))
        self.pelvis_tilt.append(float(np.arccos(np.clip(up[2], -1.0, 1.0))))

    def posture(self) -> dict:
        """The pelvis's lowest and last height and whether the robot fell: the pelvis below
        :data:`FALL_PELVIS_HEIGHT_M` or tilted past :data:`FALL_TILT_RAD` at any tick."""
        if not self.pelvis_height:
            return {"pelvis_min_m": None, "pelvis_last_m": None, "fell": None}
        z = np.asarray(self.pelvis_height)
        fell = bool(np.nanmin(z) < FALL_PELVIS_HEIGHT_M
                    or np.nanmax(self.pelvis_tilt) > FALL_TILT_RAD)
        return {"pelvis_min_m": float(np.nanmin(z)), "pelvis_last_m": float(z[-1]),
                "max_tilt_rad": float(np.nanmax(self.pelvis_tilt)), "fell": fell}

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

    def __init__(self, controller: LowLevelController | TrackerController, backend: Backend,
                 link: RobotLink | None = None,
                 safety: SafetyConfig | None = None, log: EventLog | None = None,
                 clock: Clock = time.monotonic) -> None:
        self.controller = controller
        self.backend = backend
        self.link = link
        self.safety = safety or SafetyConfig()
        self.log = log or EventLog(None)
        self.clock = clock
        self.mode: Mode = "waiting"
        self.reason = "no resume command yet"
        self.hold_kind: HoldKind = ""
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
        self._last_good_joint_pos: np.ndarray | None = None
        self.stats = LoopStats()
        self.max_messages_per_tick = 16
        """Messages a bare :meth:`tick` handles first. :meth:`run` handles none there: it
        takes them one at a time between ticks while at least 1.5 ms remain, so that a
        message (0.5 ms for a 48-step chunk's checks on a slow CPU) never delays a tick."""

    # ------------------------------------------------------------------ messages

    def receive(self, data: bytes, now: float) -> None:
        """Check one incoming message and act on it; a bad one is logged and dropped."""
        try:
            message = decode(data)
            if isinstance(message, SyncRequest):
                return self._handshake(message, now)
            if message.session != self.session:
                raise ProtocolError(f"{type(message).__name__} from session "
                                    f"{message.session}, not the current {self.session} "
                                    "(a high level must start with a clock handshake)")
            kind = type(message).__name__
            self.gate.check(kind, message.seq)
            if isinstance(message, ChunkMessage):
                chunk = self._admit(message.chunk, now)
                self.gate.accept(kind, message.seq)
                self.chunk = chunk
                self.last_heartbeat = now  # a chunk is a sign of life too
                self.stats.chunk_latency.append(now - message.sent)  # sent on our clock
                self.log.write({"t": now, "event": "chunk", "session": message.session,
                                "seq": message.seq})
            elif isinstance(message, Heartbeat):
                self.gate.accept(kind, message.seq)
                self.last_heartbeat = now
            elif isinstance(message, Command):
                self.gate.accept(kind, message.seq)
                if message.action == "resume":
                    self.resume(now)
                else:
                    self.hold(now, "hold commanded")
            else:
                raise ProtocolError(f"{kind} is not for the robot")
        except (ProtocolError, HumiError) as exc:
            self.rejected += 1
            self.log.write({"t": now, "event": "rejected", "reason": str(exc)})

    def _handshake(self, message: SyncRequest, now: float) -> None:
        """Answer a clock request; a new session is adopted only once the current one is
        quiet (the robot holds by then), dropping everything of the old one."""
        if message.session != self.session:
            if self.session is not None and self._alive(now):
                raise ProtocolError(f"handshake from session {message.session} refused: "
                                    f"session {self.session} is live (its heartbeat is "
                                    f"{now - self.last_heartbeat:.2f} s old)")
            if self.mode == "run":  # not reached while live; kept as the invariant
                self.hold(now, f"high-level session {message.session} took over")
            self.session = message.session
            self.gate.reset()
            self.chunk = None
            self.last_heartbeat = None
            self.log.write({"t": now, "event": "session", "reason":
                            f"high-level session {message.session}"})
        if self.link is not None:
            self.link.send(encode(SyncReply(message.seq, self.clock(), message.t0, now,
                                            self.clock(), session=message.session)))

    def _alive(self, now: float) -> bool:
        return (self.last_heartbeat is not None
                and now - self.last_heartbeat <= self.safety.heartbeat_timeout_s)

    def _admit(self, chunk: Chunk, now: float) -> Chunk:
        """The chunk as the controller uses it, or :class:`ProtocolError` saying why not."""
        chunk = chunk.select(self.controller.config.keypoints)
        start = chunk.start if chunk.start is not None else chunk.time[0]
        if start - now > self.safety.max_chunk_lead_s:
            raise ProtocolError(f"chunk made {start - now:.2f} s in the robot's future")
        if self.chunk is not None and chunk.start is not None and \
                self.chunk.start is not None and chunk.start < self.chunk.start:
            raise ProtocolError("chunk made before the current one")
        self._check_reach(chunk, self._last_state)
        return chunk

    def _check_reach(self, chunk: Chunk, state: RobotState | None) -> None:
        """Every target within ``max_target_distance_m`` of the pelvis, plus
        ``max_target_speed_mps`` times how far its due time lies ahead of the robot's clock
        (the reference pose counts as due now)."""
        if state is None or not np.all(np.isfinite(state.base_pos)):
            return  # checked again at the resume, the only way into motion
        s = self.safety
        lead = np.clip(chunk.time - state.time, 0.0, None)
        limit = s.max_target_distance_m + s.max_target_speed_mps * lead
        with np.errstate(over="ignore"):  # 1e300 m is simply out of reach
            dist = np.linalg.norm(chunk.pos - state.base_pos, axis=-1).max(axis=1)
            ref = float(np.linalg.norm(chunk.reference_pos - state.base_pos, axis=-1).max())
        step = int(np.argmax(dist - limit))
        if dist[step] > limit[step] or ref > s.max_target_distance_m:
            far, lim = ((dist[step], limit[step]) if dist[step] - limit[step]
                        > ref - s.max_target_distance_m else (ref, s.max_target_distance_m))
            raise ProtocolError(f"chunk puts a keypoint {far:.3g} m from the pelvis (limit "
                                f"{lim:.3g} m there)")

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
        if why is None:
            try:
                self._check_reach(self.chunk, state)
            except ProtocolError as exc:
                why = str(exc)
        if why is not None:
            self.log.write({"t": now, "event": "resume refused", "reason": why})
            return
        self.controller.reset()
        self.mode, self.reason = "run", ""
        self.log.write({"t": now, "event": "resume", "reason": "resume commanded"})

    def hold(self, now: float, reason: str, kind: HoldKind = "stand") -> None:
        """Enter the safe hold, or escalate it (stand, then stance, then posture). A
        controller that stands by itself holds in its stance where a student would stand."""
        if kind == "stand" and self._stands_alone():
            kind = "stance"
        if self.mode == "hold" and _HOLD_RANK[kind] <= _HOLD_RANK[self.hold_kind]:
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
            # A state not to act on holds the last good posture (the default before any).
            good = state.fault is None and np.all(np.isfinite(state.joint_pos))
            last = self._last_good_joint_pos
            self._hold_from = np.clip(state.joint_pos if good else
                                      (last if last is not None else c.default_joint_pos),
                                      c.lower, c.upper)
            self._hold_since = now
        # Waiting (never run yet) keeps the posture; a hold blends to the default stance.
        blend = 0.0 if self.mode == "waiting" else min(
            1.0, (now - self._hold_since) / max(self.safety.hold_blend_s, 1e-6))
        target = (1 - blend) * self._hold_from + blend * c.default_joint_pos
        target[c.gripper_index] = self._hold_from[c.gripper_index]
        return target, c.damping * self.safety.hold_damping_scale

    # ------------------------------------------------------------------ loop

    def tick(self, now: float, drain: int | None = None) -> None:
        """One control step; first handles up to ``drain`` waiting messages (default
        :attr:`max_messages_per_tick`; :meth:`run` handles them between ticks instead)."""
        if self.link is not None:
            limit = self.max_messages_per_tick if drain is None else drain
            for data in self.link.receive(limit) if limit else ():
                self.receive(data, now)
        state = self.backend.read(now)
        self._last_state = state
        c = self.controller
        if state.fault is not None:  # nothing to act on: the last good posture, damped
            self.hold(now, state.fault, "posture")
        elif np.all(np.isfinite(state.joint_pos)):
            self._last_good_joint_pos = state.joint_pos
        if self.mode == "run":
            why = self.fault(now, state)
            if why is None:
                if self._drive(state, self.chunk):
                    return self._report(now, state)
            else:  # the robot's own state at fault: no stand-in-place on it
                self.hold(now, why, "stand" if self._excursion(state) is None
                          else self._state_fault_hold())
        if self.mode == "hold" and self.hold_kind == "stand":
            excursion = self._excursion(state)
            if excursion is not None:
                self.hold(now, excursion, self._state_fault_hold())
            elif self._drive(state, self._stand(now, state)):
                return self._report(now, state)
        if self.mode == "hold" and self.hold_kind == "stance" and self._drive(state, None):
            return self._report(now, state)
        if self.mode == "waiting" and self._stands_alone() and self._drive(state, None):
            return self._report(now, state)  # a tracker stands by itself while it waits
        if not (self.mode == "waiting" and self.backend.idle()):
            targets, damping = self._hold_targets(now, state)
            self.backend.send(targets, c.stiffness, damping)
        self._report(now, state)

    def _stands_alone(self) -> bool:
        """The controller has a stance of its own (a released tracker)."""
        return hasattr(self.controller, "stance_step")

    def _state_fault_hold(self) -> HoldKind:
        """The hold for a fault of the robot's own state: the controller's stance where it
        has one, else the damped posture."""
        return "stance" if self._stands_alone() else "posture"

    def _drive(self, state: RobotState, chunk: Chunk | None) -> bool:
        """One policy step on ``chunk`` (None: the controller's stance); False (nothing sent,
        posture hold) where the observation or the action is not finite."""
        c = self.controller
        try:
            # The policies refuse a non-finite observation.
            out = c.step(state, chunk) if chunk is not None else c.stance_step(state)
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
            # times, chunks are ready for the next tick); none in the last 1.5 ms, so that
            # handling never delays a tick. Spinning keeps the wake-up latency of a sleeping
            # thread (milliseconds in a VM) out of both; without it the loop waits on the
            # socket and sleeps, and spins only the last millisecond.
            while (remaining := next_tick - self.clock()) > 0:
                if self.link is None:
                    if remaining > 1e-3:
                        time.sleep(remaining - 1e-3)
                elif spin:
                    if remaining > 1.5e-3:
                        for data in self.link.receive(1):
                            self.receive(data, self.clock())
                elif remaining > 2e-3:
                    if self.link.wait(remaining - 2e-3):
                        for data in self.link.receive(1):
                            self.receive(data, self.clock())
                elif remaining > 1e-3:
                    time.sleep(remaining - 1e-3)
            now = self.clock()
            if last is not None:
                self.stats.periods.append(now - last)
            last = now
            self.tick(now, drain=0)
            self.stats.compute.append(self.clock() - now)
            self.stats.modes.append(self.mode if self.mode != "hold" else
                                    f"hold-{self.hold_kind}")
            if self._last_state is not None:
                self.stats.record_posture(self._last_state)
            next_tick += period
            if self.clock() > next_tick + period:  # fell behind: skip, do not burst
                self.log.write({"t": now, "event": "overrun",
                                "reason": f"{(self.clock() - next_tick) * 1e3:.1f} ms late"})
                next_tick = self.clock()
        return self.stats

