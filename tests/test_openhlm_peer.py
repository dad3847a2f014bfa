"""The public HuMI pipeline's own code (``../shared/peers/openhlm``, OpenHLM's
``src/HuMI4OpenHLM``), run against humi: not a re-reading of its formats.

Their code runs in a virtualenv of its own (``.venv-openhlm``, made by ``make test`` from
their dependencies), through the drivers in ``tests/peers/``, which replace only what their
README names as the hardware boundary (the browser; for the recorder, SteamVR's device read):
the ``peer`` fixture and ``run_peer`` (tests/conftest.py). ``humi export openhlm`` against
their ``generate_final.py`` is in tests/test_pipeline.py, beside the processed sample.
"""

from __future__ import annotations

import json
import subprocess
import threading

import numpy as np
import pytest

from tests import test_humi_rpc
from tests.conftest import free_port_pair, run_peer

standing = test_humi_rpc.standing
"""A fixture: their role poses and humi's keypoints of a G1 standing level."""


@pytest.fixture
def tracker_server(standing, tmp_path):
    """``humi serve-trackers`` (in this process) on a G1 standing level, writing into
    ``tmp_path / "recordings_htc"``."""
    from humi.capture.source import PacedSource
    from humi.interop.humi_rpc import TrackerServer
    from humi.keypoints import KeypointTargets

    _, truth_pos, truth_quat = standing
    n = 240
    targets = KeypointTargets.create(np.arange(n) / 120.0, np.tile(truth_pos, (n, 1, 1)),
                                     np.tile(truth_quat, (n, 1, 1)), np.ones((n, 5), bool))
    server = TrackerServer(PacedSource(targets, loop=True),
                           f"tcp://127.0.0.1:{free_port_pair()}", tmp_path / "recordings_htc")
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    yield server
    server.close()
    thread.join(5)


def test_their_online_ik_app_records_against_humi_serve_trackers(peer, tracker_server):
    """Their whole app (IK loop, UI loop, state-alignment loop, client) against humi's server:
    it becomes ready, Start and Stop record two episodes (the counter follows), the status
    shows the live frame count, Stop reports their continuity check, and Remove Last's Yes
    deletes the newest file. No loop dies."""
    seen = run_peer(peer, "online_ik_app.py", tracker_server.endpoint, str(free_port_pair()))
    assert "error" not in seen, seen
    ready = seen["ready"]
    assert ready["status"] == "Ready to record." and ready["start_disabled"] is False
    assert ready["episodes"] == 0
    for take in (0, 1):
        recording = seen[f"recording_{take}"]
        assert recording["label"] == "Stop Recording"
        assert int(recording["status"].split()[1]) > 0, recording
        stopped = seen[f"stopped_{take}"]
        assert stopped["episodes"] == take + 1 and stopped["state"] == "READY_TO_RECORD"
        assert "Error summary: All correct!" in stopped["info"], stopped["info"]
        assert set(stopped["tasks"].values()) == {None}, stopped["tasks"]
    files = sorted((tracker_server.out).glob("recording_*.json"))
    assert len(files) == 1, "the discard removed the newest of the two"
    assert seen["peak_last"]["frames"] > 0
    assert seen["after_discard"]["episodes"] == 1 == seen["after_discard"]["server_count"]
    assert "Removed last recorded file" in seen["after_discard"]["info"]
    assert set(seen["after_discard"]["tasks"].values()) == {None}


def test_stop_reports_their_continuity_check_on_the_same_frames(peer, tmp_path):
    """humi's ``stop_recording`` error text equals their ``_validate_episode`` (their
    recorder's own method) on frames with a time gap and a jumping hand."""
    from humi.interop.humi_rpc import ROLE_ORDER, continuity_errors

    rng = np.random.default_rng(3)
    frames = []
    for i in range(40):
        t = 1_700_000_000.0 + i / 120.0 + (0.25 if i >= 20 else 0.0)
        frames.append({"timestamp": t, **{
            f"{role}_pose": {"position": (rng.normal(size=3) * 0.002
                                          + [0.0, 0.3 if role == "left_hand" and i == 30
                                             else 0.0, 1.0]).tolist(),
                             "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]}
            for role in ROLE_ORDER}})
    (tmp_path / "frames.json").write_text(json.dumps(frames))
    theirs = run_peer(peer, "validate_episode.py", str(tmp_path / "frames.json"))
    ours = continuity_errors(frames)
    assert theirs["error"] is not None and "Time jump" in theirs["error"]
    assert "left_hand position jump" in theirs["error"]
    assert ours == theirs["error"]
    assert continuity_errors(frames[:20]) is None and run_peer(
        peer, "validate_episode.py", str(tmp_path / "frames.json"), "20")["error"] is None


@pytest.fixture
def their_recorder(peer, standing, tmp_path):
    """Their Windows recorder (``record_pose.py``'s ``main`` with ``--rpc.serve``) on this
    machine, SteamVR's device read replaced: the five trackers of their
    ``tracker_config.json`` on a G1 standing level (swaying 2 cm at 0.5 Hz)."""
    import signal
    import sys
    import time
    from types import SimpleNamespace

    from humi.errors import HumiError
    from humi.interop.humi_rpc import ROLE_ORDER, RpcClient
    from tests.conftest import PEER, PEER_DRIVERS, PEER_PYTHON

    rows, _, _ = standing
    roles = tmp_path / "roles.json"
    roles.write_text(json.dumps({role: [rows[0][k], rows[1][k]]
                                 for k, role in enumerate(ROLE_ORDER)}))
    endpoint = f"tcp://127.0.0.1:{free_port_pair()}"
    out = tmp_path / "their_recordings"
    log_path = tmp_path / "recorder.log"
    with log_path.open("w") as log:
        proc = subprocess.Popen([str(PEER_PYTHON), str(PEER_DRIVERS / "recorder.py"), str(PEER),
                                 endpoint, str(out), str(roles)], cwd=peer, stdout=log,
                                stderr=subprocess.STDOUT)
    client = RpcClient(endpoint, timeout_s=0.5)
    deadline = time.monotonic() + 60
    try:
        while True:
            try:
                if client.call("get_pose_data") is not None:
                    break
            except HumiError:
                pass
            assert proc.poll() is None and time.monotonic() < deadline, \
                log_path.read_text()[-3000:]
            time.sleep(0.2)
    finally:
        client.close()
    yield SimpleNamespace(endpoint=endpoint, out=out, proc=proc, log=log_path,
                          python=sys.executable)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def test_their_recorder_feeds_humi_record(their_recorder, standing, tmp_path):
    """``humi record --source humi-rpc:`` against their recorder: humi's session holds the
    standing G1's keypoints (their poses through their transform and humi's calibration, 2 cm
    of sway), and their recorder wrote the same episode with the prompt."""
    from humi.capture.session import Session

    _, truth_pos, _ = standing
    proc = subprocess.run([their_recorder.python, "-m", "humi.cli", "record", "--source",
                           f"humi-rpc:{their_recorder.endpoint}", "--duration", "1.5", "--out",
                           str(tmp_path / "s"), "--prompt", "toss the ball"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    session = Session.open(tmp_path / "s")
    assert len(session.episodes) == 1 and session.episodes[0].label == "toss the ball"
    for k, role in enumerate(("pelvis", "left_gripper", "right_gripper", "left_foot",
                              "right_foot")):
        stream = session.streams[role]
        assert len(stream.time) > 40 and stream.valid.all(), role
        error = np.abs(stream.pos - truth_pos[k]).max(axis=0)
        assert error[0] < 0.025 and error[1:].max() < 1e-6, (role, error)
    files = sorted(their_recorder.out.glob("recording_*.json"))
    assert len(files) == 1
    theirs = json.loads(files[0].read_text())
    assert theirs["prompt"] == "toss the ball" and len(theirs["episode"]) > 50


def test_their_recorder_feeds_humi_preview(their_recorder, standing):
    """``humi preview --source humi-rpc:`` against their recorder: the streaming IK solves
    every pose it is given, all five keypoints valid, near the standing G1's."""
    import time

    from humi.cli.sources import make_source
    from humi.preview.app import PreviewApp

    _, truth_pos, _ = standing
    app = PreviewApp(make_source(f"humi-rpc:{their_recorder.endpoint}"), None,
                     port=free_port_pair())
    solved, stream = [], app.ik.stream

    def spy(p, q, v, t):
        solved.append((np.array(p), np.array(v)))
        return stream(p, q, v, t)

    app.ik.stream = spy
    app.start()
    try:
        deadline = time.monotonic() + 30
        while len(solved) < 30 and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        app.stop()
    assert len(solved) >= 30
    for pos, valid in solved:
        assert valid.all() and np.abs(pos - truth_pos)[:, 1:].max() < 1e-6


def test_a_recorder_that_drops_mid_episode(their_recorder, tmp_path):
    """Their recorder killed in the middle of ``humi record``: one line says so, and humi's
    own session keeps what it recorded (the poses before the drop, the rest marked lost)."""
    import time

    from humi.capture.session import Session

    proc = subprocess.Popen([their_recorder.python, "-m", "humi.cli", "record", "--source",
                             f"humi-rpc:{their_recorder.endpoint}", "--duration", "3", "--out",
                             str(tmp_path / "s")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(their_recorder.out.parent.glob("s/trackers/*")) and \
            time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    their_recorder.proc.kill()
    their_recorder.proc.wait(10)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1, err
    assert lines[0].startswith("humi: error:") and "stop_recording" in lines[0], lines
    assert str(tmp_path / "s") in lines[0]
    session = Session.open(tmp_path / "s")
    pelvis = session.streams["pelvis"]
    assert pelvis.valid.sum() > 20 and not pelvis.valid[-5:].any()

