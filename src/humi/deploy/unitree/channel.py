"""DDS on one network interface: the participant, and topics to write and to read.

Unitree's robots speak DDS (Cyclone DDS) on the robot's wired network, domain 0; Unitree's
MuJoCo simulator uses domain 1 on ``lo`` (its ``config.py``). The participant is pinned to
one interface with Cyclone's ``General/Interfaces`` setting, as Unitree's SDK does, and is
made once per process (Cyclone allows one configuration per domain and process).

QoS is DDS's default on both sides, as in Unitree's SDK: a reliable writer, a best-effort
reader keeping the last sample. :class:`LatestReader` keeps the newest sample with its
arrival time (``time.monotonic``), which is what a 50 Hz loop wants of a 500 Hz state.
"""

from __future__ import annotations

import atexit
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from humi.errors import InputError

_CONFIG = """<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS><Domain Id="any"><General><Interfaces>
<NetworkInterface name="{name}" priority="default" multicast="default"/>
</Interfaces></General></Domain></CycloneDDS>"""

_participants: dict[int, tuple[str, Any, Any]] = {}
_lock = threading.Lock()
_listening: list[Any] = []
"""Readers with a listener: their listeners are removed at exit, before the interpreter
finalises (a listener's thread calling into a finalising interpreter hangs the exit)."""


@atexit.register
def _quiet() -> None:
    for reader in _listening:
        reader.set_listener(None)


def interfaces() -> list[str]:
    """The network interfaces of this machine (Linux: ``/sys/class/net``)."""
    net = Path("/sys/class/net")
    return sorted(p.name for p in net.iterdir()) if net.is_dir() else []


def check_interface(name: str) -> None:
    """Refuse an interface this machine does not have, naming those it has."""
    have = interfaces()
    if have and name not in have:
        raise InputError(f"network interface {name!r} does not exist here (this machine has: "
                         f"{', '.join(have)}); the G1 is usually on the wired one, its "
                         "simulator on lo")


def participant(domain_id: int, interface: str):
    """The process's DDS participant in ``domain_id`` on ``interface``."""
    from cyclonedds.domain import Domain, DomainParticipant

    with _lock:
        if domain_id in _participants:
            name, _, dp = _participants[domain_id]
            if name != interface:
                raise InputError(f"DDS domain {domain_id} is already on {name!r} in this "
                                 f"process, not {interface!r}")
            return dp
        check_interface(interface)
        domain = Domain(domain_id, _CONFIG.format(name=interface))
        dp = DomainParticipant(domain_id)
        _participants[domain_id] = (interface, domain, dp)
        return dp


def listening_reader(dp, topic_name: str, message_type, on_data: Callable[[Any], None]):
    """A reader of ``message_type`` on ``topic_name`` that calls ``on_data(reader)`` as
    samples arrive (in DDS's thread)."""
    from cyclonedds.core import Listener
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    reader = DataReader(dp, Topic(dp, topic_name, message_type),
                        listener=Listener(on_data_available=on_data))
    _listening.append(reader)
    return reader


def writer(dp, topic_name: str, message_type):
    """A writer of ``message_type`` on ``topic_name``."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    return DataWriter(dp, Topic(dp, topic_name, message_type))


class Repeater:
    """A writer that can publish its last sample again without serialising it again (a
    command re-published at 500 Hz costs 0.3 ms of Python a time through ``write``)."""

    def __init__(self, dp, topic_name: str, message_type) -> None:
        self._writer = writer(dp, topic_name, message_type)
        self._bytes: bytes | None = None
        self._lock = threading.Lock()

    def write(self, sample) -> None:
        """Publish ``sample`` and keep its bytes (cyclonedds's own ``write``, its steps)."""
        from cyclonedds._clayer import ddspy_write

        data = sample.serialize(use_version_2=self._writer._use_version_2)
        data = data.ljust((len(data) + 3) & ~3, b"\0")
        with self._lock:
            self._bytes = data
            self._publish(ddspy_write, data)

    def write_again(self) -> None:
        """Publish the last sample's bytes again."""
        from cyclonedds._clayer import ddspy_write

        with self._lock:
            if self._bytes is not None:
                self._publish(ddspy_write, self._bytes)

    def _publish(self, write, data: bytes) -> None:
        from cyclonedds.core import DDSException

        ret = write(self._writer._ref, data)
        if ret < 0:
            raise DDSException(ret, f"while writing on {self._writer}")


class LatestReader:
    """The newest sample of a topic and when it arrived (``time.monotonic``)."""

    def __init__(self, dp, topic_name: str, message_type) -> None:
        self._lock = threading.Lock()
        self.sample: Any = None
        self.arrived: float | None = None
        self.count = 0
        self._reader = listening_reader(dp, topic_name, message_type, self._on_data)

    def _on_data(self, reader) -> None:
        from cyclonedds.internal import InvalidSample

        for sample in reader.take(8):
            if isinstance(sample, InvalidSample):
                continue
            with self._lock:
                self.sample, self.arrived = sample, time.monotonic()
                self.count += 1

    def latest(self) -> tuple[Any, float | None]:
        """The newest sample (None before the first) and its arrival time."""
        with self._lock:
            return self.sample, self.arrived

    def wait_newer(self, than: float | None, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a sample that arrived after ``than``."""
        deadline = time.monotonic() + timeout_s
        while self.arrived == than:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.0005)
        return True

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a first sample."""
        deadline = time.monotonic() + timeout_s
        while self.arrived is None:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True
