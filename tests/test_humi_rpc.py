"""The public HuMI recorder's tracker link: humi's client against humi's server, and against
a minimal server written here from the documented messages alone (ZeroMQ ROUTER, frames
``[client_id, b"", json]``, ``{id, method, params}`` / ``{id, result}`` / ``{code,
message}``)."""

import json
import threading

import numpy as np
import pytest
import zmq

from humi.robot import KEYPOINT_NAMES
from tests.conftest import free_port_pair, run_cli
from tests.test_interop import _motion, _poses

ROLES = ("root", "left_hand", "right_hand", "left_foot", "right_foot")


@pytest.fixture(scope="module")
def standing(robot):
    """Their role poses and humi's keypoints (truth) of a G1 standing level, as a tracker
    rig on it would see them (tilted mounts, a floor 3 cm up)."""
    q = _motion(robot, 0.05)[:1]
    roles, truth_pos, truth_quat = _poses(robot, q)
    rows = ([roles[r][0][0].tolist() for r in ROLES], [roles[r][1][0].tolist() for r in ROLES])
    return rows, truth_pos[0], truth_quat[0]


class MinimalServer:
    """Their recorder's RPC as its protocol file describes it, nothing of humi's."""

    def __init__(self, rows, silent=("is_recording",), missing=()) -> None:
        self.port = free_port_pair()
        self.rows, self.silent, self.missing, self.calls = rows, silent, missing, []
        self.socket = zmq.Context.instance().socket(zmq.ROUTER)
        self.socket.bind(f"tcp://127.0.0.1:{self.port}")
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        while not self.stop.is_set():
            if not self.socket.poll(20):
                continue
            client, empty, payload = self.socket.recv_multipart()
            assert empty == b""
            req = json.loads(payload)
            self.calls.append((req["method"], req.get("params")))
            if req["method"] in self.silent:
                continue  # never answers: the client must time out
            result = {"ping": "pong", "start_recording": {"status": "ok"},
                      "stop_recording": {"path": "x.json", "frames": 3, "error": "All correct!"},
                      "delete_last_episode": None,
                      "get_pose_data": {"pos": self.rows[0], "quat_wxyz": self.rows[1]}}
            reply = ({"id": req["id"], "result": result[req["method"]]}
                     if req["method"] in result and req["method"] not in self.missing else
                     {"code": "unknown_method", "message": f"Unknown method: {req['method']}"})
            self.socket.send_multipart([client, b"", json.dumps(reply).encode()])

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.socket.close(linger=0)


def test_the_client_reads_a_minimal_server_and_drives_its_recorder(standing):
    from humi.errors import HumiError
    from humi.interop.humi_rpc import HumiRpcSource, RpcClient

    rows, truth_pos, truth_quat = standing
    server = MinimalServer(rows)
    try:
        source = HumiRpcSource(f"tcp://127.0.0.1:{server.port}", rate=100.0)
        frames = []
        for frame in source.frames():
            frames.append(frame)
            if len(frames) == 5:
                break
        assert all(f.valid.all() for f in frames)
        # Their role frames became humi's keypoints (TCP, sole, pelvis) of the same G1.
        np.testing.assert_allclose(frames[-1].pos, truth_pos, atol=1e-9)
        np.testing.assert_allclose(np.abs(np.sum(frames[-1].quat * truth_quat, axis=1)), 1.0,
                                   atol=1e-9)
        assert frames[-1].time > 1.7e9  # stamped on arrival, Unix clock
        source.start_recording("pick up the ring")
        assert source.stop_recording()["frames"] == 3
        source.discard_last()
        methods = [c for c in server.calls if c[0] != "get_pose_data"]
        assert methods == [("ping", None), ("start_recording", {"prompt": "pick up the ring"}),
                           ("stop_recording", None), ("delete_last_episode", None)]
        client = RpcClient(f"tcp://127.0.0.1:{server.port}", timeout_s=0.2)
        with pytest.raises(HumiError, match="unknown_method"):
            client.call("no_such_method")
        with pytest.raises(HumiError, match="no answer to is_recording"):
            client.call("is_recording")
        assert client.call("ping") == "pong"  # a late answer never confuses the next call
        client.close()
        source.close()
    finally:
        server.close()


def test_no_server_is_a_clear_error():
    from humi.errors import HumiError
    from humi.interop.humi_rpc import HumiRpcSource

    with pytest.raises(HumiError, match="no answer to ping"):
        HumiRpcSource(f"tcp://127.0.0.1:{free_port_pair()}", connect_timeout_s=0.3)


def test_humi_serves_its_sources_to_its_client_and_records_their_files(standing, tmp_path):
    """humi on both ends: a keypoint source served in their role frames, read back as
    keypoints, and a recording started over the link written in their episode format, which
    humi import reads."""
    from humi.capture.source import PacedSource
    from humi.interop.humi_rpc import HumiRpcSource, TrackerServer
    from humi.keypoints import KeypointTargets

    _, truth_pos, truth_quat = standing
    n = 240
    targets = KeypointTargets.create(np.arange(n) / 120.0, np.tile(truth_pos, (n, 1, 1)),
                                     np.tile(truth_quat, (n, 1, 1)), np.ones((n, 5), bool))
    out = tmp_path / "recordings_htc"
    server = TrackerServer(PacedSource(targets, loop=True), f"tcp://127.0.0.1:{free_port_pair()}",
                           out)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        source = HumiRpcSource(server.endpoint, rate=100.0)
        frames = []
        for frame in source.frames():
            if frame.valid.all():
                frames.append(frame)
            if len(frames) == 3:
                break
        np.testing.assert_allclose(frames[-1].pos, truth_pos, atol=1e-9)
        source.start_recording("wipe the table")
        for i, _ in enumerate(source.frames()):
            if i == 30:
                break
        saved = source.stop_recording()
        source.close()
    finally:
        server.close()
        thread.join(2)
    files = sorted(out.glob("recording_*.json"))
    assert [str(f) for f in files] == [saved["path"]] and saved["frames"] > 10
    data = json.loads(files[0].read_text())
    assert data["prompt"] == "wipe the table"
    assert set(data["episode"][0]) == {"timestamp", *(f"{r}_pose" for r in ROLES)}
    report = json.loads(run_cli("import", "humi-recordings", str(out), "--out",
                                str(tmp_path / "session"), "--json").stdout)
    assert report["episodes"][0]["prompt"] == "wipe the table" and not report["skipped"]
    from humi.capture.session import Session

    session = Session.open(tmp_path / "session")
    calibration = session.calibration
    for k, role in enumerate(KEYPOINT_NAMES):
        stream = session.streams[role]
        pos, _ = calibration.apply(role, stream.pos[:1], stream.quat[:1])
        np.testing.assert_allclose(pos[0] + [0, 0, calibration.floor_height], truth_pos[k],
                                   atol=1e-6)


def test_humi_record_drives_the_remote_recorder(standing, tmp_path):
    rows, _, _ = standing
    server = MinimalServer(rows)
    try:
        run_cli("record", "--source", f"humi-rpc:tcp://127.0.0.1:{server.port}", "--duration",
                "0.5", "--out", str(tmp_path / "s"), "--prompt", "toss")
    finally:
        server.close()
    methods = [c for c in server.calls if c[0] != "get_pose_data"]
    assert ("start_recording", {"prompt": "toss"}) in methods
    assert ("stop_recording", None) in methods
    assert (tmp_path / "s" / "session.json").exists()


def test_a_recorder_without_a_method_is_one_line_and_humi_keeps_its_session(standing,
                                                                          tmp_path):
    """A recorder that answers ``unknown_method`` to ``start_recording``: humi record ends with
    one line naming the method and the session humi kept."""
    import subprocess
    import sys

    from humi.capture.session import Session

    rows, _, _ = standing
    server = MinimalServer(rows, missing=("start_recording",))
    try:
        proc = subprocess.run([sys.executable, "-m", "humi.cli", "record", "--source",
                               f"humi-rpc:tcp://127.0.0.1:{server.port}", "--duration", "0.5",
                               "--out", str(tmp_path / "s")], capture_output=True, text=True,
                              timeout=120)
    finally:
        server.close()
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "start_recording" in lines[0] and "unknown_method" in lines[0]
    assert f"humi's own session {tmp_path / 's'} is kept" in lines[0]
    assert Session.open(tmp_path / "s").meta is not None


def test_serve_trackers_from_the_command_line(tmp_path):
    import subprocess
    import sys
    import time

    from humi.interop.humi_rpc import RpcClient, pose_rows
    from tests.conftest import SAMPLE_WALK

    port = free_port_pair()
    proc = subprocess.Popen([sys.executable, "-m", "humi.cli", "serve-trackers", "--source",
                             f"bvh:{SAMPLE_WALK}", "--port", str(port), "--out",
                             str(tmp_path / "rec"), "--duration", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        client = RpcClient(f"tcp://127.0.0.1:{port}", timeout_s=1.0)
        deadline = time.monotonic() + 60
        rows = None
        while rows is None and time.monotonic() < deadline:
            try:
                rows = pose_rows(client.call("get_pose_data"))
            except Exception:  # still starting
                time.sleep(0.2)
        assert rows is not None and rows[0].shape == (5, 3)
        assert client.call("ping") == "pong" and client.call("is_recording") is False
        client.close()
    finally:
        proc.terminate()
        proc.wait(30)
