"""The ZeroMQ links between the workstation and the robot, and the nodes' event log.

**Links.** The robot binds two sockets on ``PORT`` and ``PORT + 1``: a PULL socket that
receives chunks, heartbeats, commands and clock requests, and a PUB socket that publishes
the state (every control step) and clock replies. The workstation connects a PUSH and a SUB
socket to them (``--robot tcp://HOST:PORT``). Nothing blocks: a message that cannot be queued
is dropped and counted (a stale chunk is worth less than a late control step).

**Who can connect.** The robot binds ``127.0.0.1`` unless given an address; binding any other
address needs CURVE keys (:mod:`humi.deploy.keys`: both sockets encrypted, only listed
workstation keys accepted, the state stream included) or an explicit ``insecure``. Failed
handshakes and refused keys are reported through ``refused`` (the node's event log).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from humi.errors import ConfigError, InputError

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def is_loopback(host: str) -> bool:
    return host in LOOPBACK or host.startswith("127.")


def parse_endpoint(endpoint: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` to ``(HOST, PORT)``."""
    if not endpoint.startswith("tcp://") or ":" not in endpoint[6:]:
        raise InputError(f"{endpoint!r}: expected tcp://HOST:PORT")
    host, port = endpoint[6:].rsplit(":", 1)
    try:
        return host, int(port)
    except ValueError:
        raise InputError(f"{endpoint!r}: the port is not a number") from None


class RobotLink:
    """The robot's side: PULL on ``port`` (inbox), PUB on ``port + 1`` (state, replies)."""

    def __init__(self, port: int, host: str = "127.0.0.1", keys=None, insecure: bool = False,
                 refused: Callable[[str], None] | None = None) -> None:
        import zmq

        from humi.deploy.keys import serve_curve, start_authenticator

        if not 1 <= port <= 65534:
            raise InputError(f"port {port}: use 1..65534 (the state goes out on port + 1)")
        if keys is None and not insecure and not is_loopback(host):
            raise ConfigError(f"binding {host} without keys would let anyone on that network "
                            "drive the robot: pass --keys DIR (`humi deploy keys`), or "
                            "--insecure on a network you trust")
        self._zmq = zmq
        self.refused = refused or (lambda reason: None)
        self._own_context = keys is not None  # one ZAP handler per context
        ctx = zmq.Context() if self._own_context else zmq.Context.instance()
        self._context = ctx
        self._auth = start_authenticator(ctx, keys, self.refused) if keys else None
        self.inbox = ctx.socket(zmq.PULL)
        self.inbox.setsockopt(zmq.LINGER, 0)
        self.inbox.setsockopt(zmq.RCVHWM, 100)
        self.outbox = ctx.socket(zmq.PUB)
        self.outbox.setsockopt(zmq.LINGER, 0)
        self.outbox.setsockopt(zmq.SNDHWM, 100)
        self._monitors = []
        if keys is not None:
            failed = (zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                      | zmq.EVENT_HANDSHAKE_FAILED_AUTH)
            for sock in (self.inbox, self.outbox):
                serve_curve(sock, keys)
                self._monitors.append(sock.get_monitor_socket(failed))
        self.endpoint = f"tcp://{host}:{port}"
        try:
            self.inbox.bind(f"tcp://{host}:{port}")
            self.outbox.bind(f"tcp://{host}:{port + 1}")
        except zmq.ZMQError as exc:
            self.close()
            raise InputError(f"cannot listen on {host}, ports {port} and {port + 1}: {exc}"
                            ) from None
        self.dropped = 0

    def _check_monitors(self) -> None:
        from zmq.utils.monitor import recv_monitor_message

        for mon in self._monitors:
            while True:
                try:
                    event = recv_monitor_message(mon, self._zmq.NOBLOCK)
                except self._zmq.Again:
                    break
                addr = event.get("endpoint", b"")
                addr = addr.decode("utf-8", "replace") if isinstance(addr, bytes) else addr
                self.refused(f"handshake failed on {addr} (no or wrong CURVE keys)")

    def receive(self, limit: int | None = None) -> list[bytes]:
        """The waiting messages, at most ``limit`` of them (the rest stay queued)."""
        if self._monitors:
            self._check_monitors()
        out = []
        while limit is None or len(out) < limit:
            try:
                out.append(self.inbox.recv(self._zmq.NOBLOCK))
            except self._zmq.Again:
                break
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
        for mon in self._monitors:
            mon.close(0)
        self._monitors = []
        self.inbox.close()
        self.outbox.close()
        if self._auth is not None:
            self._auth.stop()
            self._auth = None
        if self._own_context:
            self._context.term()
            self._own_context = False


class WorkstationLink:
    """The workstation's side: PUSH to the robot's inbox, SUB to its state (with CURVE
    when ``keys``, :class:`humi.deploy.keys.WorkstationKeys`, are given)."""

    def __init__(self, endpoint: str, keys=None) -> None:
        import zmq

        from humi.deploy.keys import connect_curve

        self._zmq = zmq
        host, port = parse_endpoint(endpoint)
        if not 1 <= port <= 65534:
            raise InputError(f"{endpoint}: port {port} not in 1..65534")
        self.secure = keys is not None
        ctx = zmq.Context.instance()
        self.outbox = ctx.socket(zmq.PUSH)
        self.outbox.setsockopt(zmq.LINGER, 0)
        self.outbox.setsockopt(zmq.SNDHWM, 20)
        self.inbox = ctx.socket(zmq.SUB)
        self.inbox.setsockopt(zmq.LINGER, 0)
        self.inbox.setsockopt(zmq.SUBSCRIBE, b"")
        if keys is not None:
            connect_curve(self.outbox, keys)
            connect_curve(self.inbox, keys)
        self.outbox.connect(f"tcp://{host}:{port}")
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
    """JSON lines: one record per event and, when ``ticks``, per control step.

    Events are also printed to stderr, except the routine ones (ticks, overruns, accepted
    chunks); the ones that can come many a second (rejected messages, late chunks) are
    printed at most once a second each, with the count of those left out since (the file
    has every one).
    """

    QUIET = (None, "tick", "overrun", "chunk")
    THROTTLED = ("rejected", "late chunk")

    def __init__(self, path: str | Path | None, ticks: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path) if path else None
        self.ticks = ticks
        self._file = open(self.path, "w", buffering=1) if self.path else None  # noqa: SIM115
        self._lock = threading.Lock()  # refused peers are reported from the ZAP thread
        self._clock = clock
        self._last_printed: dict[str, float] = {}
        self._unprinted: dict[str, int] = {}

    def write(self, record: dict) -> None:
        with self._lock:
            event = record.get("event")
            if event not in self.QUIET:
                self._print(record)
            if self._file is not None and (self.ticks or event != "tick"):
                self._file.write(json.dumps(record) + "\n")

    def _print(self, record: dict) -> None:
        event = record["event"]
        line = f"humi deploy: {event}: {record.get('reason', '')}".rstrip(": ")
        if event in self.THROTTLED:
            now = self._clock()
            if now - self._last_printed.get(event, -np.inf) < 1.0:
                self._unprinted[event] = self._unprinted.get(event, 0) + 1
                return
            if self._unprinted.get(event):
                line += f" (and {self._unprinted[event]} more in the last second)"
            self._last_printed[event], self._unprinted[event] = now, 0
        print(line, file=sys.stderr)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()

