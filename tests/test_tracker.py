"""TWIST2's released tracker as the low level of humi's node, in humi's simulated G1 (the
training scene with HuMI's grippers and GoPros): it stands with no high level, every hold
keeps the robot up for 20 s, a non-finite action never reaches a motor, and the hierarchy runs
the bundled sample through it. Its observation and reference are tested against TWIST2's own
code in tests/test_twist2_peer.py."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from humi.deploy.protocol import ChunkMessage, Command, Heartbeat, SyncRequest, encode
from tests.conftest import TWIST2_RELEASE as RELEASE
from tests.conftest import free_port_pair, require_shared, run_main, wait_for

STANDING_M = 0.65
"""The pelvis stays above this: the robot stands."""

pytestmark = pytest.mark.xdist_group("tracker")


@pytest.fixture(scope="module")
def tracker():
    """The controller and its simulated G1 (built once: mjlab compiles the scene)."""
    from humi.deploy.sim import SimulatedG1
    from humi.deploy.tracker.controller import TrackerController
    from humi.deploy.tracker.twist2 import Twist2Policy

    require_shared(RELEASE)
    controller = TrackerController(Twist2Policy(RELEASE))
    return controller, SimulatedG1.for_tracker(controller)


@pytest.fixture(scope="module")
def walk(processed):
    """The first of the bundled sample's processed episodes (a 0.9 m/s walk)."""
    from humi.datasets import Motion

    return Motion.load(sorted((processed[0] / "motions").glob("*.npz"))[0])


class _KneeOut:
    """A backend whose left knee reads far past its limit for 0.1 s from ``at``."""

    def __init__(self, inner, at: float) -> None:
        self.inner, self.joint_names, self.at = inner, inner.joint_names, at

    def read(self, now: float):
        state = self.inner.read(now)
        if self.at <= now < self.at + 0.1:
            state.joint_pos[3] = 5.0
        return state

    def send(self, *args) -> None:
        self.inner.send(*args)

    def idle(self) -> bool:
        return self.inner.idle()


def _run(tracker, motion, fault: str, seconds: float = 21.0) -> tuple[object, np.ndarray]:
    """The oracle's chunks of ``motion`` to the node, resumed at 0.02 s; at 1 s ``fault``
    (heartbeat: the high level goes silent, as when it is killed; stale: heartbeats but no
    new chunk; knee: a joint past its limit). Returns the node and the pelvis heights."""
    from humi.deploy.backends import SimBackend
    from humi.deploy.lowlevel_node import LowLevelNode
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.highlevel.actions import ActionConfig

    controller, sim = tracker
    keypoints = controller.config.keypoints
    chunker = OracleChunker(Demonstration.from_motion(motion, keypoints),
                            ActionConfig(keypoints=keypoints))
    backend = SimBackend(sim, motion.joint_pos[0], motion.body_pos_w[0, 0],
                         motion.body_quat_w[0, 0])
    if fault == "knee":
        backend = _KneeOut(backend, 1.0)
    node = LowLevelNode(controller, backend)
    node.receive(encode(SyncRequest(0, 0.0, 0.0, session=5)), 0.0)
    seq, heights = 0, []
    for k in range(round(seconds / 0.02)):
        t = k * 0.02
        live = t < 1.0 or fault in ("stale", "knee")
        if live:
            seq += 1
            node.receive(encode(Heartbeat(seq, t, session=5)), t)
        if k % 10 == 0 and (t < 1.0 or fault == "knee") and live:
            pos, quat = controller.keypoint_poses(backend.read(t))
            seq += 1
            node.receive(encode(ChunkMessage(seq, t, chunker.chunk(t, pos, quat), session=5)),
                         t)
        if k == 1:
            seq += 1
            node.receive(encode(Command(seq, t, "resume", session=5)), t)
        node.tick(t)
        heights.append(node._last_state.base_pos[2])
    return node, np.array(heights)


@pytest.mark.parametrize(("fault", "reason", "kind"), [
    ("heartbeat", "heartbeat lost", "stance"),
    ("stale", "stale chunk", "stance"),
    ("knee", "joint limit excursion: left_knee_joint", "stance"),
])
def test_every_hold_keeps_the_g1_standing_for_20_s(tracker, walk, fault, reason, kind):
    """Walking the sample, then the fault at 1 s: the node holds the tracker in its stance
    (the standing reference, reached over 2 s) and the robot stands 20 s more, the pelvis
    above 0.65 m throughout."""
    node, heights = _run(tracker, walk, fault)
    assert node.mode == "hold" and node.hold_kind == kind and node.reason.startswith(reason)
    assert heights.min() > STANDING_M, (fault, heights.min())
    assert heights[-50:].min() > 0.72


def test_waiting_it_stands_by_itself_and_a_nan_action_never_reaches_a_motor(tracker):
    """Before any high level the tracker balances the robot in its stance (the sim is
    stepped: no gantry); a policy that answers NaN puts the node in the damped posture, and
    every target sent is finite."""
    from humi.deploy.backends import SimBackend
    from humi.deploy.lowlevel_node import LowLevelNode

    controller, sim = tracker
    backend = SimBackend(sim, controller.default_joint_pos, np.array([0.0, 0.0, 0.793]),
                         np.array([1.0, 0.0, 0.0, 0.0]))
    node = LowLevelNode(controller, backend)
    for k in range(1000):
        node.tick(k * 0.02)
    assert node.mode == "waiting" and node.stats.modes == [] and sim.time > 19.9
    assert node._last_state.base_pos[2] > 0.75

    sent = []
    inner_send = backend.send
    backend.send = lambda targets, kp, kd: (sent.append(np.array(targets)),
                                            inner_send(targets, kp, kd))
    real = controller.policy
    controller.policy = lambda obs: np.full(29, np.nan)
    try:
        node.tick(20.0)
        node.tick(20.02)
    finally:
        controller.policy = real
    assert node.mode == "hold" and node.hold_kind == "posture"
    assert node.reason == "non-finite action"
    assert sent and all(np.all(np.isfinite(s)) for s in sent)


def test_deploy_lowlevel_tracker_reports_the_pelvis(tmp_path):
    """``humi deploy lowlevel --tracker twist2`` with no high level: the JSON summary names
    the tracker and reports the pelvis's lowest and last height and no fall."""
    require_shared(RELEASE)
    code, out, err = run_main("deploy", "lowlevel", "--backend", "sim", "--tracker", "twist2",
                              "--policy", str(RELEASE), "--duration", "2", "--port",
                              str(free_port_pair()), "--no-spin", "--json")
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["tracker"] == "twist2" and summary["mode"] == "waiting"
    assert summary["fell"] is False and summary["pelvis_min_m"] > 0.75
    assert summary["pelvis_last_m"] > 0.75


def test_eval_hierarchy_with_the_tracker_on_the_bundled_sample(processed):
    """The oracle hierarchy over the sample's three episodes (first 2 s each) on TWIST2's
    tracker: with absolute blind keypoints and the paper's chunk reference no episode falls
    or holds; both blind modes and both references are reported."""
    require_shared(RELEASE)
    code, out, err = run_main("eval", "hierarchy", "--tracker", "twist2", "--policy",
                              str(RELEASE), "--episodes", str(processed[0]), "--max-seconds", "2",
                              "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["lowlevel"] == "twist2" and result["episodes"] == 3
    runs = {(r["blind"], r["reference"]): r for r in result["runs"]}
    assert set(runs) == {(b, r) for b in ("relative", "absolute")
                         for r in ("target", "executed")}
    paper = runs[("absolute", "target")]
    assert paper["falls"] == 0 and paper["success_rate"] == 1.0
    assert paper["run_fraction"] >= 0.95
    assert paper["boundary_jump_mean_mm"] < 1.0  # target-referenced chunks join smoothly
    assert runs[("absolute", "executed")]["boundary_jump_mean_mm"] > 10.0


def test_kill_9_of_the_high_level_leaves_the_g1_standing(processed, tmp_path):
    """A real ``humi deploy lowlevel --tracker twist2`` (ZeroMQ, sim) driven by a real
    ``humi deploy highlevel --oracle`` on the sample's first episode; the high level is
    killed with SIGKILL a second into the episode: the node holds within 0.3 s and the G1
    stands on (the summary's pelvis never below 0.65 m, no fall). The 20 s after a lost
    heartbeat are test_every_hold_keeps_the_g1_standing_for_20_s's, in process."""
    require_shared(RELEASE)
    out, result, _ = processed
    motion = out / "motions" / result.kept[0]["motion"]
    log, port = tmp_path / "ll.jsonl", free_port_pair()
    ll = subprocess.Popen([sys.executable, "-m", "humi.cli", "deploy", "lowlevel", "--tracker",
                           "twist2", "--policy", str(RELEASE), "--start", str(motion),
                           "--port", str(port), "--duration", "60", "--log", str(log),
                           "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    hl = None
    try:
        assert wait_for(lambda: log.exists() and log.stat().st_size > 0, 180), \
            "the low-level node did not start"
        hl = subprocess.Popen([sys.executable, "-m", "humi.cli", "deploy", "highlevel",
                               "--oracle", str(motion), "--interface", "ee_pelvis_feet",
                               "--robot", f"tcp://127.0.0.1:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        assert wait_for(lambda: '"event": "resume"' in log.read_text(), 180), \
            "the hierarchy never started"
        time.sleep(1.0)
        killed_at = time.monotonic()
        hl.send_signal(signal.SIGKILL)
        hl.wait()
        assert wait_for(lambda: '"event": "hold"' in log.read_text(), 5)
        time.sleep(6.0)
    finally:
        ll.send_signal(signal.SIGINT)
        stdout, stderr = ll.communicate(timeout=60)
        if hl is not None and hl.poll() is None:
            hl.kill()
    records = [json.loads(line) for line in log.read_text().splitlines()]
    hold = next(r for r in records if r["event"] == "hold")
    assert hold["reason"] == "heartbeat lost" and 0.0 < hold["t"] - killed_at < 0.3
    after = [r["pelvis"][2] for r in records if r["event"] == "tick" and r["t"] > hold["t"]]
    assert len(after) > 250 and min(after) > STANDING_M, (len(after), min(after))
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["fell"] is False and summary["pelvis_min_m"] > STANDING_M, stderr[-2000:]
