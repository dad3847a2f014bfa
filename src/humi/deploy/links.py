"""The ZeroMQ links between the workstation and the robot, and the nodes' event log.

**Links.** The robot binds two sockets on ``PORT`` and ``PORT + 1``: a PULL socket that
receives chunks, heartbeats, commands and clock requests, and a PUB socket that publishes
the state (every control step) and clock replies. The workstation connects a PUSH and a SUB
socket to them (``--robot tcp://HOST:PORT``). Nothing blocks: a message that cannot be queued
is dropped and counted (a stale chunk is worth less than a late control step).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from humi.errors import HumiError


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

