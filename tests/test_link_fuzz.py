"""Hostile traffic at a running robot node (loopback, seeded, bounded): nothing it refuses is
executed, the real high level keeps control, and every refusal is logged with its reason."""

import json
import signal
import threading
import time
from collections import deque

from humi.deploy.links import WorkstationLink
from tests.conftest import wait_for
from tests.link_fuzz import KINDS, REASONS, FloodProcess
from tests.test_deploy import start_lowlevel


class RecordingLink(WorkstationLink):
    """The real workstation link, keeping what it sent (for the fuzzer's replays)."""

    def __init__(self, endpoint: str) -> None:
        super().__init__(endpoint)
        self.sent: deque[bytes] = deque(maxlen=200)
        self.chunk_seqs: set[int] = set()

    def send(self, data: bytes) -> None:
        from humi.deploy.protocol import ChunkMessage, SyncRequest, decode

        message = decode(data)
        if isinstance(message, ChunkMessage):
            self.chunk_seqs.add(message.seq)
        super().send(data)
        if not isinstance(message, SyncRequest):  # a repeated handshake is simply answered
            self.sent.append(data)


def test_hostile_traffic_moves_no_joint_and_locks_nobody_out(lowlevel_chain, tmp_path):
    from humi.datasets import Motion
    from humi.deploy.highlevel_node import HighLevelNode, OracleSource
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.highlevel.actions import ActionConfig
    from humi.robot import INTERFACES

    log = tmp_path / "ll.jsonl"
    # The smoke student may fall: keep it running past its joint limits. The heartbeat
    # timeout is 1 s, not 0.2 s: on a loaded 2-core machine a late beat would end the live
    # session (after which a takeover is rightly adopted); the refusal logic is the same at
    # any timeout.
    ll, port, motion = start_lowlevel(lowlevel_chain, log, 90, "--joint-limit-margin", "10",
                                      "--heartbeat-timeout-s", "1.0")
    keypoints = INTERFACES["ee_pelvis"]
    demo = Demonstration.from_motion(Motion.load(motion), keypoints, source="targets")
    source = OracleSource(OracleChunker(demo, ActionConfig(keypoints=keypoints),
                                        reference="executed"), loop=True)
    stop = threading.Event()
    thread = None
    try:
        assert wait_for(lambda: log.exists() and log.stat().st_size > 0, 120), \
            "the low-level node did not start"
        link = RecordingLink(f"tcp://127.0.0.1:{port}")
        node = HighLevelNode(source, link)
        node.sync_clock()
        thread = threading.Thread(target=node.run, kwargs={"stop": stop.is_set})
        thread.start()
        assert wait_for(lambda: '"event": "resume"' in log.read_text(), 30), \
            "the hierarchy never started"
        # The flood comes from its own process, as an attacker's would: under one GIL with
        # the real high level it could starve that high level's heartbeats.
        flooder = FloodProcess(f"tcp://127.0.0.1:{port}", 18, node.session, list(link.sent),
                               count=300 * len(KINDS), rate=1000.0).start()
        flood_start = time.monotonic()
        flooder.join(timeout=120)
        flood_end = time.monotonic()
        # The node takes what was sent as fast as its ticks leave time for (a slow machine
        # is slower): wait until every sent message has been refused, at most 60 s.
        wait_for(lambda: log.read_text().count('"event": "rejected"') >= flooder.total, 60)
    finally:
        stop.set()
        if thread is not None:
            thread.join(timeout=10)
        ll.send_signal(signal.SIGINT)
        out, err = ll.communicate(timeout=60)
    assert ll.returncode == 0, err[-2000:]
    records = [json.loads(line) for line in log.read_text().splitlines()]

    # One session the whole time: every takeover was refused.
    sessions = [r for r in records if r["event"] == "session"]
    assert [r["reason"] for r in sessions] == [f"high-level session {node.session}"]
    # Only the real high level's chunks ran, each once; one resume, its own.
    accepted = [(r["session"], r["seq"]) for r in records if r["event"] == "chunk"]
    assert accepted and all(s == node.session and q in link.chunk_seqs for s, q in accepted)
    assert len(set(accepted)) == len(accepted)
    assert [r["event"] for r in records].count("resume") == 1
    # Every hostile message refused, with its reason.
    assert flooder.total > 0.9 * flooder.count
    rejected = [r["reason"] for r in records if r["event"] == "rejected"]
    assert flooder.total <= len(rejected) <= flooder.total + 5
    for kind in KINDS:
        assert flooder.sent[kind] > 0, kind
        assert any(any(word in r for word in REASONS[kind]) for r in rejected), kind
    # The real high level kept the robot running through the flood, tick after tick.
    ticks = [r for r in records if r["event"] == "tick" and flood_start <= r["t"] <= flood_end]
    assert len(ticks) >= 0.9 * 50 * (flood_end - flood_start)
    assert sum(r["mode"] == "run" for r in ticks) >= 0.95 * len(ticks)
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["rejected"] == len(rejected)
