"""The robot link: loopback by default, CURVE keys, refused peers logged (loopback only)."""

import subprocess
import sys
import time

import pytest

from humi.deploy.keys import RobotKeys, WorkstationKeys, create_keys
from humi.deploy.links import RobotLink, WorkstationLink
from humi.errors import HumiError
from tests.conftest import free_port_pair


def _exchange(robot: RobotLink, station: WorkstationLink, seconds: float = 1.5
              ) -> tuple[list[bytes], list[bytes]]:
    """Send from both sides for a while; what each side received."""
    got_robot, got_station = [], []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        station.send(b"chunk")
        robot.send(b"state")
        got_robot += robot.receive()
        got_station += station.receive(0.02)
    return got_robot, got_station


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    root = tmp_path_factory.mktemp("keys")
    return create_keys(root / "good"), create_keys(root / "other")


def test_keys_are_written_once_in_pyzmq_format(keys, tmp_path):
    good, _ = keys
    names = sorted(p.name for p in good.rglob("*") if p.is_file())
    assert names == ["robot.key", "robot.key_secret", "workstation.key", "workstation.key",
                     "workstation.key_secret"]
    assert (good / "robot.key_secret").stat().st_mode & 0o077 == 0  # secrets not world-readable
    assert len(RobotKeys.load(good).allowed) == 1
    with pytest.raises(HumiError, match="already holds keys"):
        create_keys(good)
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "deploy", "keys", "--out",
                           str(tmp_path / "k")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and (tmp_path / "k" / "allowed" / "workstation.key").is_file()


def test_the_listed_workstation_talks_others_are_refused_and_logged(keys):
    good, other = keys
    port = free_port_pair()
    refused: list[str] = []
    robot = RobotLink(port, "127.0.0.1", RobotKeys.load(good), refused=refused.append)
    try:
        station = WorkstationLink(f"tcp://127.0.0.1:{port}", WorkstationKeys.load(good))
        got_robot, got_station = _exchange(robot, station)
        station.close()
        assert got_robot and got_station  # both directions, encrypted
        assert not refused
        time.sleep(0.3)
        robot.receive()  # what the workstation sent last
        stranger = WorkstationKeys.load(other)
        known_robot = WorkstationKeys(stranger.public, stranger.secret,
                                      WorkstationKeys.load(good).robot)
        for intruder_keys in (None, stranger, known_robot):
            intruder = WorkstationLink(f"tcp://127.0.0.1:{port}", intruder_keys)
            got_robot, got_station = _exchange(robot, intruder)
            intruder.close()
            # Nothing from it reaches the robot, and not even the state stream leaks to it.
            assert got_robot == [] and got_station == [], intruder_keys
        robot.receive()  # drains the handshake reports
        # A pair not in allowed/ (that knows the robot's key) is refused by name; no keys, or
        # another robot's key, fail the handshake itself.
        assert any("unknown CURVE key" in r for r in refused), refused
        assert any("handshake failed" in r for r in refused), refused
    finally:
        robot.close()


def test_a_workstation_without_keys_gets_a_clear_line_within_seconds(keys):
    from humi.deploy.highlevel_node import HighLevelNode, OracleSource

    good, _ = keys
    port = free_port_pair()
    robot = RobotLink(port, "127.0.0.1", RobotKeys.load(good))
    station = WorkstationLink(f"tcp://127.0.0.1:{port}")
    node = HighLevelNode(OracleSource.__new__(OracleSource), station)
    start = time.monotonic()
    try:
        with pytest.raises(HumiError, match="without keys: a robot started with --keys"):
            node.sync_clock(timeout_s=2.0)
        assert time.monotonic() - start < 4.0
    finally:
        station.close()
        robot.close()


def test_binding_beyond_loopback_needs_keys_or_insecure(keys):
    good, _ = keys
    port = free_port_pair()
    with pytest.raises(HumiError, match="--keys DIR"):
        RobotLink(port, "0.0.0.0")
    RobotLink(port, "0.0.0.0", insecure=True).close()  # the user's explicit choice
    # Another pair: ZeroMQ closes a socket's listener in its I/O thread, after close returns.
    RobotLink(free_port_pair(), "0.0.0.0", RobotKeys.load(good)).close()
    with pytest.raises(HumiError, match=r"1\.\.65534"):
        RobotLink(-1)


@pytest.mark.parametrize("argv, words", [
    (["deploy", "lowlevel", "--policy", "p.onnx", "--port", "-1"], "1..65534"),
    (["deploy", "lowlevel", "--policy", "p.onnx", "--port", "70000"], "1..65534"),
    (["deploy", "keys"], "--out"),
])
def test_bad_link_flags_are_refused_at_parse_time(argv, words):
    proc = subprocess.run([sys.executable, "-m", "humi.cli", *argv], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and words in proc.stderr
