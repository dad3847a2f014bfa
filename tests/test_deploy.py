"""The deployment runtime: protocol, low-level node safety, the hierarchy over ZeroMQ."""

import json
import signal
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest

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
from humi.highlevel.actions import Chunk
from tests.conftest import REPO, free_port_pair, run_main, wait_for

SAMPLE = REPO / "data" / "sample" / "session"


def _chunk(start=0.0, steps=4, keypoints=("pelvis", "left_gripper", "right_gripper")):
    k = len(keypoints)
    return Chunk(time=start + np.arange(1, steps + 1) * 0.05, keypoints=keypoints,
                 pos=np.zeros((steps, k, 3)), quat=np.tile([1.0, 0, 0, 0], (steps, k, 1)),
                 widths=np.full((steps, 2), 0.05), reference_pos=np.zeros((k, 3)),
                 reference_quat=np.tile([1.0, 0, 0, 0], (k, 1)), start=start)


def _state():
    from humi.deploy.controller import RobotState

    return RobotState(time=1.5, joint_pos=np.arange(29) * 0.01, joint_vel=np.zeros(29),
                      imu_lin_vel=np.ones(3), imu_ang_vel=np.zeros(3),
                      base_pos=np.array([0, 0, 0.8]), base_quat=np.array([1.0, 0, 0, 0]))


def test_every_message_round_trips():
    c = decode(encode(ChunkMessage(7, 1.0, _chunk(2.0), session=3)))
    assert (c.seq, c.session) == (7, 3)
    np.testing.assert_allclose(c.chunk.time, _chunk(2.0).time)
    assert list(c.chunk.blind) == [True, False, False] and c.chunk.start == 2.0
    s = decode(encode(StateMessage(2, 1.0, _state(), "run", "")))
    np.testing.assert_allclose(s.state.joint_pos, np.arange(29) * 0.01)
    assert s.mode == "run"
    assert isinstance(decode(encode(Heartbeat(1, 0.5))), Heartbeat)
    assert decode(encode(Command(1, 0.5, "resume"))).action == "resume"
    assert decode(encode(SyncRequest(1, 0.5, 0.25))).t0 == 0.25
    r = decode(encode(SyncReply(1, 0.5, 0.25, 10.0, 10.001)))
    assert (r.t1, r.t2) == (10.0, 10.001)


def _raw(**changes):
    raw = msgpack.unpackb(encode(ChunkMessage(1, 0.0, _chunk())), raw=False)
    raw.update(changes)
    return msgpack.packb(raw, use_bin_type=True)


def _array(a):
    a = np.asarray(a, "<f8")
    return {"shape": list(a.shape), "data": a.tobytes()}


@pytest.mark.parametrize("data, reason", [
    (b"\xc1garbage", "not msgpack"),
    (msgpack.packb([1, 2]), "not a message map"),
    (_raw(v=2), "protocol version 2"),
    (_raw(type="launch"), "unknown message type"),
    (_raw(seq="1"), "chunk.seq"),
    (_raw(keypoints=["pelvis", "head", "left_gripper"]), "chunk.keypoints"),
    (_raw(time=_array([0.1, 0.1, 0.2, 0.3])), "do not increase"),
    (_raw(pos=_array(np.zeros((4, 2, 3)))), "chunk.pos: shape"),
    (_raw(pos=_array(np.full((4, 3, 3), np.nan))), "non-finite"),
    (_raw(quat=_array(np.full((4, 3, 4), 0.9))), "not unit quaternions"),
    (_raw(start=5.0), "after the first due time"),
    (_raw(blind=[1, 0, 0]), "one boolean per keypoint"),
])
def test_malformed_messages_are_rejected_with_the_reason(data, reason):
    with pytest.raises(ProtocolError, match=reason):
        decode(data)


def test_clock_offset_takes_the_fastest_exchange():
    # Robot clock = ours + 100 s; one exchange queued 20 ms on the way in.
    exchanges = [(0.0, 100.0201, 100.0202, 0.0205), (1.0, 101.0001, 101.0002, 1.0004)]
    offset, rtt = clock_offset(exchanges)
    assert offset == pytest.approx(100.0, abs=1e-4) and rtt == pytest.approx(3e-4)


@pytest.fixture(scope="module")
def node_parts(lowlevel_chain):
    from humi.datasets import MotionLibrary
    from humi.deploy.controller import LowLevelController
    from humi.deploy.onnx_policy import OnnxPolicy
    from humi.deploy.sim import SimulatedG1

    policy = OnnxPolicy(lowlevel_chain["policy"])
    meta = policy.metadata
    sim = SimulatedG1(meta["joint_names"], meta["joint_stiffness"], meta["joint_damping"])
    motion = MotionLibrary(lowlevel_chain["motions"]).motions[0]
    return LowLevelController(policy), sim, motion


def _node(node_parts, tmp_path, backend_wrapper=None):
    from humi.deploy.backends import SimBackend
    from humi.deploy.links import EventLog
    from humi.deploy.lowlevel_node import LowLevelNode

    controller, sim, motion = node_parts
    backend = SimBackend(sim, motion.joint_pos[0], motion.body_pos_w[0, 0],
                         motion.body_quat_w[0, 0])
    if backend_wrapper is not None:
        backend = backend_wrapper(backend)
    log = EventLog(tmp_path / "events.jsonl", ticks=False)
    node = LowLevelNode(controller, backend, log=log)
    node.receive(encode(SyncRequest(0, 0.0, 0.0, session=5)), 0.0)
    return node, log


def _events(tmp_path):
    return [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]


def _demo_chunk(node_parts, node, t):
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.highlevel.actions import ActionConfig

    controller, _, motion = node_parts
    demo = Demonstration.from_motion(motion, controller.config.keypoints)
    chunker = OracleChunker(demo, ActionConfig(keypoints=controller.config.keypoints))
    pos, quat = controller.keypoint_poses(node.backend.read(t))
    return chunker.chunk(t, pos, quat)


def test_node_runs_only_on_command_and_holds_on_a_lost_heartbeat(node_parts, tmp_path):
    node, log = _node(node_parts, tmp_path)
    dt = 0.02
    node.tick(0.0)
    node.receive(encode(Command(1, 0.0, "resume", session=5)), 0.0)
    assert node.mode == "waiting"  # no chunk, no heartbeat: resume refused
    node.receive(encode(ChunkMessage(2, 0.0, _demo_chunk(node_parts, node, 0.0), session=5)),
                 0.0)
    node.receive(encode(Heartbeat(3, 0.0, session=5)), 0.0)
    node.receive(encode(Command(4, 0.0, "resume", session=5)), 0.0)
    assert node.mode == "run"
    seq, t = 4, 0.0
    for step in range(1, 11):  # heartbeats for 0.2 s
        t = step * dt
        seq += 1
        node.receive(encode(Heartbeat(seq, t, session=5)), t)
        node.tick(t)
    assert node.mode == "run"
    last_beat = t
    while node.mode == "run":  # the high level goes silent
        t += dt
        node.tick(t)
    assert node.reason == "heartbeat lost" and node.hold_kind == "stand"
    assert t - last_beat <= node.safety.heartbeat_timeout_s + dt + 1e-9
    # Heartbeats and chunks come back; the robot stays in the hold until told.
    for _ in range(3):
        t += dt
        seq += 1
        node.receive(encode(Heartbeat(seq, t, session=5)), t)
        seq += 1
        node.receive(encode(ChunkMessage(seq, t, _demo_chunk(node_parts, node, t),
                                         session=5)), t)
        node.tick(t)
    assert node.mode == "hold"
    seq += 1
    node.receive(encode(Command(seq, t, "resume", session=5)), t)
    assert node.mode == "run"
    # Another high level's handshake is refused while this one is alive.
    node.receive(encode(SyncRequest(0, t, t, session=6)), t)
    assert node.mode == "run" and node.session == 5 and node.rejected == 1
    log.close()
    events = _events(tmp_path)
    kinds = [e["event"] for e in events]
    assert kinds.count("resume") == 2 and kinds.count("hold") == 1
    assert "resume refused" in kinds
    assert "session 5 is live" in events[-1]["reason"]


def test_a_reconnecting_high_level_must_handshake_and_resume(node_parts, tmp_path):
    """The link drops for good: the robot holds; a new session is adopted only through the
    handshake, nothing of the old one runs again, and motion needs a fresh chunk and resume."""
    node, log = _node(node_parts, tmp_path)
    node.tick(0.0)
    old_chunk = encode(ChunkMessage(1, 0.0, _demo_chunk(node_parts, node, 0.0), session=5))
    node.receive(old_chunk, 0.0)
    node.receive(encode(Command(2, 0.0, "resume", session=5)), 0.0)
    t = 0.0
    while node.mode == "run":  # the cable is pulled: nothing more arrives
        t += 0.02
        node.tick(t)
    assert node.reason == "heartbeat lost" and t <= 0.3
    node.receive(encode(SyncRequest(0, t, t, session=6)), t)
    assert node.session == 6 and node.chunk is None
    for late in (old_chunk, encode(Command(3, t, "resume", session=5))):  # the old session's
        node.receive(late, t)
    node.receive(encode(ChunkMessage(1, t, _demo_chunk(node_parts, node, t), session=5)), t)
    assert node.mode == "hold" and node.chunk is None and node.rejected == 3
    node.receive(encode(Heartbeat(1, t, session=6)), t)
    node.receive(encode(Command(2, t, "resume", session=6)), t)
    assert node.mode == "hold"  # no chunk of its own yet: refused
    node.receive(encode(ChunkMessage(3, t, _demo_chunk(node_parts, node, t), session=6)), t)
    node.receive(encode(Command(4, t, "resume", session=6)), t)
    assert node.mode == "run"
    log.close()
    assert [e["reason"] for e in _events(tmp_path) if e["event"] == "resume refused"] == [
        "no chunk"]


def test_a_rejected_message_never_advances_the_sequence_gate(node_parts, tmp_path):
    """A forged chunk (future, out of reach) with the live session's id and a huge sequence
    number is refused whole: the real sender's next chunk still gets in."""
    node, log = _node(node_parts, tmp_path)
    node.tick(0.0)
    node.receive(encode(ChunkMessage(1, 0.0, _demo_chunk(node_parts, node, 0.0), session=5)),
                 0.0)
    good = node.chunk
    future = _demo_chunk(node_parts, node, 0.0)
    future.time, future.start = future.time + 100.0, 100.0
    far = _demo_chunk(node_parts, node, 0.0)
    far.pos = far.pos + np.array([1e6, 0.0, 0.0])
    for seq, chunk in ((10**9, future), (10**9 + 1, far)):
        node.receive(encode(ChunkMessage(seq, 0.0, chunk, session=5)), 0.0)
    assert node.chunk is good and node.rejected == 2
    node.receive(encode(ChunkMessage(2, 0.02, _demo_chunk(node_parts, node, 0.02), session=5)),
                 0.02)
    assert node.chunk is not good and node.rejected == 2
    log.close()
    reasons = [e["reason"] for e in _events(tmp_path) if e["event"] == "rejected"]
    assert "in the robot's future" in reasons[0] and "from the pelvis" in reasons[1]


def test_bad_messages_are_logged_and_never_executed(node_parts, tmp_path):
    node, log = _node(node_parts, tmp_path)
    good = _demo_chunk(node_parts, node, 0.0)
    node.receive(encode(ChunkMessage(10, 0.0, good, session=5)), 0.0)
    assert node.chunk is not None
    before = node.chunk
    node.receive(encode(ChunkMessage(9, 0.0, _chunk(), session=5)), 0.0)  # out of order
    node.receive(encode(ChunkMessage(11, 0.0, _chunk(), session=99)), 0.0)  # no handshake
    node.receive(b"\x00\x01 not a message", 0.0)
    node.receive(encode(ChunkMessage(12, 0.0, _chunk(keypoints=("left_gripper",)),
                                     session=5)), 0.0)  # lacks the interface's pelvis
    assert node.chunk is before and node.rejected == 4
    log.close()
    reasons = [e["reason"] for e in _events(tmp_path) if e["event"] == "rejected"]
    assert any("out of order" in r for r in reasons)
    assert any("session 99" in r for r in reasons)
    assert any("not msgpack" in r for r in reasons)
    assert any("has no ['pelvis', 'right_gripper']" in r for r in reasons)


def test_stale_chunk_and_joint_excursion_hold_the_robot(node_parts, tmp_path):
    class Bent:  # a backend whose knee reads past its limit after 0.1 s
        def __init__(self, inner):
            self.inner, self.joint_names = inner, inner.joint_names

        def read(self, now):
            state = self.inner.read(now)
            if now > 0.1:
                state.joint_pos[3] = 5.0
            return state

        def send(self, *args):
            self.inner.send(*args)

        def idle(self):
            return self.inner.idle()

    node, _ = _node(node_parts, tmp_path)
    node.tick(0.0)
    node.receive(encode(ChunkMessage(1, 0.0, _demo_chunk(node_parts, node, 0.0), session=5)),
                 0.0)
    node.receive(encode(Command(2, 0.0, "resume", session=5)), 0.0)
    seq = 2
    t = 0.0
    while node.mode == "run" and t < 2.0:
        t += 0.02
        seq += 1
        node.receive(encode(Heartbeat(seq, t, session=5)), t)
        node.tick(t)
    assert node.reason.startswith("stale chunk") and 1.0 < t <= 1.05

    node, _ = _node(node_parts, tmp_path, Bent)
    node.tick(0.0)
    node.receive(encode(ChunkMessage(1, 0.0, _demo_chunk(node_parts, node, 0.0), session=5)),
                 0.0)
    node.receive(encode(Command(2, 0.0, "resume", session=5)), 0.0)
    for step in range(1, 10):
        node.receive(encode(Heartbeat(2 + step, step * 0.02, session=5)), step * 0.02)
        node.tick(step * 0.02)
    assert node.mode == "hold" and node.hold_kind == "posture"
    assert node.reason.startswith("joint limit excursion: left_knee_joint")


def test_a_non_finite_sensor_reading_holds_the_damped_posture(node_parts, tmp_path):
    """A NaN gyro makes the policy refuse its observation: the node holds, never crashes."""
    class BadGyro:
        def __init__(self, inner):
            self.inner, self.joint_names = inner, inner.joint_names

        def read(self, now):
            state = self.inner.read(now)
            if now > 0.1:
                state.imu_ang_vel[:] = np.nan
            return state

        def send(self, *args):
            self.inner.send(*args)

        def idle(self):
            return self.inner.idle()

    node, _ = _node(node_parts, tmp_path, BadGyro)
    node.tick(0.0)
    node.receive(encode(ChunkMessage(1, 0.0, _demo_chunk(node_parts, node, 0.0), session=5)),
                 0.0)
    node.receive(encode(Command(2, 0.0, "resume", session=5)), 0.0)
    for step in range(1, 10):
        node.receive(encode(Heartbeat(2 + step, step * 0.02, session=5)), step * 0.02)
        node.tick(step * 0.02)
    assert node.mode == "hold" and node.hold_kind == "posture"
    assert "non-finite observation" in node.reason


def start_lowlevel(chain, log, seconds: float, *extra: str):
    """``humi deploy lowlevel`` (sim) on a free loopback port, starting at the first motion's
    first frame; returns the process, its port and that motion."""
    port = free_port_pair()
    motion = sorted(chain["motions"].glob("*.npz"))[0]
    ll = subprocess.Popen([sys.executable, "-m", "humi.cli", "deploy", "lowlevel", "--policy",
                           str(chain["policy"]), "--start", str(motion), "--port", str(port),
                           "--duration", str(seconds), "--log", str(log), "--json", *extra],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return ll, port, motion


def test_killing_the_high_level_holds_the_robot_within_300_ms(lowlevel_chain, tmp_path):
    log = tmp_path / "ll.jsonl"
    ll, port, motion = start_lowlevel(lowlevel_chain, log, 60)
    hl = None
    try:
        assert wait_for(lambda: log.exists() and log.stat().st_size > 0, 120), \
            "the low-level node did not start"
        hl = subprocess.Popen([sys.executable, "-m", "humi.cli", "deploy", "highlevel",
                               "--oracle", str(motion), "--robot", f"tcp://127.0.0.1:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        assert wait_for(lambda: '"event": "resume"' in log.read_text(), 120), \
            "the hierarchy never started"
        time.sleep(0.4)
        killed_at = time.monotonic()
        hl.send_signal(signal.SIGKILL)
        hl.wait()
        assert wait_for(lambda: '"event": "hold"' in log.read_text(), 5)
        time.sleep(0.3)
    finally:
        ll.send_signal(signal.SIGINT)
        out, _ = ll.communicate(timeout=60)
        if hl is not None and hl.poll() is None:
            hl.kill()
    records = [json.loads(line) for line in log.read_text().splitlines()]
    hold = next(r for r in records if r["event"] == "hold")
    assert hold["reason"] == "heartbeat lost" and hold["kind"] == "stand"
    assert 0.0 < hold["t"] - killed_at < 0.3
    # It stays in the hold (no resume without a command).
    assert all(r["mode"] == "hold" for r in records if r["event"] == "tick"
               and r["t"] > hold["t"])
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["mode"] == "hold" and summary["rejected"] == 0
    assert summary["running"]["periods"] > 10


def test_oracle_hierarchy_on_the_bundled_sample(lowlevel_chain, tmp_path):
    from humi.process.pipeline import ProcessConfig, process_session

    if not SAMPLE.is_dir():
        pytest.skip("the bundled sample session is missing")
    dataset = tmp_path / "dataset"
    process_session(SAMPLE, dataset, ProcessConfig(min_feasible_fraction=0.3))
    assert sorted((dataset / "motions").glob("*.npz")), "the sample produced no episode"
    code, printed, err = run_main("eval", "hierarchy", "--policy", lowlevel_chain["policy"],
                                  "--episodes", dataset, "--max-seconds", "1.0", "--json")
    assert code == 0, err
    result = json.loads(printed)
    assert result["episodes"] >= 1 and len(result["runs"]) == 2
    assert {r["reference"] for r in result["runs"]} == {"target", "executed"}
    for run in result["runs"]:
        assert run["blind"] == "relative"
        episode = run["episodes"][0]
        assert episode["rejected_messages"] == 0
        assert np.isfinite(run["pelvis_drift_mm"])


def test_unitree_backend_says_what_it_needs(lowlevel_chain):
    """Each missing piece of the robot side is one line and exit status 2: the pelvis
    tracker, DDS (without humi[robot]), SteamVR, a network interface this machine lacks, a
    simulator that is not running."""
    import importlib.util

    base = [sys.executable, "-m", "humi.cli", "deploy", "lowlevel", "--policy",
            str(lowlevel_chain["policy"]), "--backend", "unitree"]

    def error(*extra: str) -> str:
        proc = subprocess.run([*base, *extra], capture_output=True, text=True, timeout=300)
        lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("humi: error:")]
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
        return lines[0]

    assert "--pelvis-tracker" in error()
    if importlib.util.find_spec("cyclonedds") is None:
        assert "humi[robot]" in error("--pelvis-tracker", "LHR-0")
        return
    assert "SteamVR" in error("--pelvis-tracker", "LHR-0")
    line = error("--unitree-sim", "--network-interface", "nosuch0")
    assert "'nosuch0' does not exist here" in line and "lo" in line
    assert "no rt/lowstate in 3 s on lo (DDS domain 17)" in error(
        "--unitree-sim", "--network-interface", "lo", "--dds-domain", "17")


def test_simulated_wrist_cameras_ride_on_the_grippers():
    from humi.deploy.sim import WRIST_CAMERAS, SimulatedG1
    from humi.errors import HumiError
    from humi.robot import default_robot

    sim = SimulatedG1(list(default_robot().joint_names))
    for side, name in zip(("left", "right"), WRIST_CAMERAS, strict=True):
        body = sim.model.body(int(sim.model.camera(name).bodyid[0])).name
        assert body == f"robot/{side}_wrist_pitch_link"
    try:
        images = sim.wrist_images(32)
    except HumiError as exc:  # no OpenGL backend on this machine: a clear error
        assert "OpenGL" in str(exc)
    else:
        assert [i.shape for i in images] == [(32, 32, 3)] * 2


def test_an_anchored_demonstration_starts_where_the_robot_stands():
    """``humi deploy highlevel --oracle --anchor``: the episode turned and shifted on the floor
    so that its first pelvis pose has the robot's floor position and heading; distances,
    heights and the relative headings are kept."""
    from humi.deploy.oracle import Demonstration
    from humi.errors import HumiError
    from humi.geometry import heading, quat_from_euler

    rng = np.random.default_rng(0)
    n = 6
    yaw = quat_from_euler(np.c_[np.zeros((n, 2)), np.linspace(0.3, 0.8, n)], "xyz")
    demo = Demonstration(np.arange(n) * 0.1, ("pelvis", "left_gripper"),
                         rng.normal(size=(n, 2, 3)), np.stack([yaw, yaw[::-1]], 1),
                         np.zeros((n, 2)))
    moved = demo.anchored([2.0, -1.0, 0.7], quat_from_euler([0.1, 0.0, -1.2], "xyz"))
    np.testing.assert_allclose(moved.pos[0, 0, :2], [2.0, -1.0])
    assert heading(moved.quat[0, 0]) == pytest.approx(-1.2)
    np.testing.assert_allclose(moved.pos[..., 2], demo.pos[..., 2])
    np.testing.assert_allclose(np.linalg.norm(moved.pos[:, 1] - moved.pos[:, 0], axis=-1),
                               np.linalg.norm(demo.pos[:, 1] - demo.pos[:, 0], axis=-1))
    turned = [heading(q) - heading(p) for q, p in zip(moved.quat[:, 1], demo.quat[:, 1],
                                                      strict=True)]
    np.testing.assert_allclose(np.unwrap(turned), -1.2 - 0.3, atol=1e-9)
    with pytest.raises(HumiError, match="pelvis"):
        Demonstration(demo.time, ("left_gripper", "right_gripper"), demo.pos, demo.quat,
                      demo.widths).anchored([0, 0, 0], [1.0, 0, 0, 0])
