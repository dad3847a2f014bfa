"""Recorder, session format, replay and OpenVR pose conversion (no hardware needed)."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from humi.capture.openvr import VR_TO_WORLD, convert_pose
from humi.capture.session import Session, SessionWriter
from humi.capture.source import PacedSource, session_targets
from humi.cli.sources import make_source
from humi.errors import HumiError
from humi.geometry import quat_identity, quat_to_matrix
from humi.keypoints import KeypointTargets
from humi.robot import KEYPOINT_NAMES
from tests.conftest import REPO

SAMPLE = REPO / "data" / "sample" / "cmu_12_01_walk.bvh"


def humi(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "humi.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def test_record_five_seconds_writes_every_role_at_the_source_rate(tmp_path):
    out = tmp_path / "s"
    proc = humi("record", "--source", f"bvh:{SAMPLE}", "--out", out, "--duration", 5)
    assert proc.wait(timeout=120) == 0, proc.stderr.read()
    info = Session.open(out).info()
    for role in KEYPOINT_NAMES:
        r = info["roles"][role]
        assert r["rate_hz"] == pytest.approx(120.0, rel=0.02), role
        assert r["duration_s"] == pytest.approx(5.0, abs=0.1)
        assert r["valid_fraction"] == 1.0
    (episode,) = info["episodes"]
    assert episode["complete"] and episode["duration_s"] == pytest.approx(5.0, abs=0.1)


def test_kill_9_loses_at_most_the_last_flush(tmp_path):
    out = tmp_path / "killed"
    proc = humi("record", "--source", f"bvh:{SAMPLE}", "--out", out, "--duration", 60)
    # Wait for recording to start (the first samples on disk), then 4 s more.
    deadline = time.monotonic() + 60
    while not (out / "episodes.jsonl").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(4.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    info = json.loads(subprocess.run([sys.executable, "-m", "humi.cli", "session", "info",
                                      str(out), "--json"], capture_output=True, text=True,
                                     check=True).stdout)
    for role in KEYPOINT_NAMES:
        assert info["roles"][role]["duration_s"] >= 3.0
    (episode,) = info["episodes"]
    assert not episode["complete"]


def test_torn_last_record_is_dropped(tmp_path):
    writer = SessionWriter(tmp_path / "s", source="test")
    writer.start_episode(0.0)
    for i in range(10):
        writer.add_frame(i * 0.01, np.zeros((5, 3)), quat_identity((5,)), np.ones(5, bool))
    writer.close()
    with (tmp_path / "s" / "trackers" / "pelvis.bin").open("ab") as f:
        f.write(b"\x01\x02\x03")  # half a record, as a crash mid-write leaves it
    session = Session.open(tmp_path / "s")
    assert len(session.streams["pelvis"].time) == 10
    assert not session.episodes[0].complete


def test_episode_marks_and_refusals(tmp_path):
    writer = SessionWriter(tmp_path / "s", source="test")
    with pytest.raises(HumiError):
        writer.mark_last(True)
    writer.start_episode(1.0, "kneel")
    with pytest.raises(HumiError):
        writer.start_episode(1.5)
    writer.stop_episode(2.0)
    writer.mark_last(False)
    writer.start_episode(3.0, "kneel")
    writer.stop_episode(4.0)
    writer.mark_last(True)
    writer.close()
    eps = Session.open(tmp_path / "s").episodes
    assert [(e.index, e.complete, e.accepted, e.label) for e in eps] == [
        (1, True, False, "kneel"), (2, True, True, "kneel")]
    with pytest.raises(HumiError, match="already exists"):
        SessionWriter(tmp_path / "s", source="test")


def test_dropout_is_recorded_invalid_and_replayed_invalid(tmp_path):
    n = 200
    t = np.arange(n) / 100.0
    pos = np.random.default_rng(0).normal(size=(n, 5, 3))
    valid = np.ones((n, 5), bool)
    valid[50:100, 1] = False  # the left gripper tracker drops out for 0.5 s
    pos[~valid] = np.nan
    targets = KeypointTargets.create(t, pos, quat_identity((n, 5)), valid)
    writer = SessionWriter(tmp_path / "s", source="test")
    for frame in PacedSource(targets, loop=False, speed=50.0).frames():
        writer.add_frame(frame.time, frame.pos, frame.quat, frame.valid)
    writer.close()
    session = Session.open(tmp_path / "s")
    assert (~session.streams["left_gripper"].valid).sum() == 50
    replay = session_targets(session)
    assert (~replay.valid[:, 1]).sum() == 50 and replay.valid[:, [0, 2, 3, 4]].all()


def test_paced_source_keeps_real_time():
    n = 31
    targets = KeypointTargets.create(np.arange(n) / 30.0, np.zeros((n, 5, 3)),
                                     quat_identity((n, 5)))
    start = time.monotonic()
    frames = list(PacedSource(targets, loop=False).frames())
    assert time.monotonic() - start == pytest.approx(1.0, abs=0.15)
    assert len(frames) == n


def test_openvr_pose_conversion():
    # A tracker 1 m ahead (-z in SteamVR), 1.2 m up, 0.3 m to the right (+x), unrotated.
    m = np.hstack([np.eye(3), [[0.3], [1.2], [-1.0]]])
    s = convert_pose(m, True, 200, True)
    assert s.valid and s.reason == "ok"
    np.testing.assert_allclose(s.pos, [1.0, -0.3, 1.2])  # forward, right is -y, up
    np.testing.assert_allclose(quat_to_matrix(s.quat), VR_TO_WORLD, atol=1e-12)
    assert np.linalg.det(VR_TO_WORLD) == pytest.approx(1.0)
    for args, reason in [((m, False, 200, True), "pose invalid"),
                         ((m, True, 201, True), "tracking lost (out of range)"),
                         ((m, True, 200, False), "disconnected")]:
        bad = convert_pose(*args)
        assert not bad.valid and bad.reason == reason and np.isnan(bad.pos).all()


def test_openvr_without_steamvr_gives_one_clear_error():
    with pytest.raises(HumiError, match=r"SteamVR|openvr package"):
        make_source("openvr")
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "record", "--source", "openvr",
                           "--out", "/tmp/never", "--duration", "1"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "SteamVR" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    preview = subprocess.run([sys.executable, "-m", "humi.cli", "preview", "--source", "openvr",
                              "--port", "0"], capture_output=True, text=True, timeout=60)
    assert preview.returncode == 2
    assert preview.stderr.startswith("humi: error:") and "SteamVR" in preview.stderr


def test_unknown_source():
    with pytest.raises(HumiError, match="unknown source"):
        make_source("kinect")
