"""``humi serve-trackers`` against thousands of malformed requests, in its own process: every
one gets an error reply (wrong types, deep nesting, oversized, undecodable), none kills the
server, and afterwards it still answers a ping and records an episode."""

import json
import random
import subprocess
import sys
import time

import zmq

from tests.conftest import SAMPLE_WALK, free_port_pair

EACH = 2000
"""Requests of each kind."""


def _types(rng: random.Random) -> bytes:
    values = [None, True, 0, -1, 1.5, 1e308, "", "ping", "x" * 300, [], ["ping"], {},
              {"a": 1}, [[[]]], {"ping": None}, "start_recording", "delete_last_episode"]
    request = {}
    for key in ("id", "method", "params"):
        if rng.random() < 0.85:
            request[key] = rng.choice(values)
    if rng.random() < 0.3:
        request["params"] = {rng.choice(["prompt", "confirm", "x", "1"]): rng.choice(values)}
    if rng.random() < 0.1:
        request = rng.choice(values)
    return json.dumps(request).encode()


def _depth(rng: random.Random) -> bytes:
    n = rng.choice([9, 50, 1000, 5000, 20000])
    open_, close = rng.choice([("[", "]"), ('{"a":', "}")])
    inner = open_ * n + "1" + close * n
    return ('{"id": "d", "method": "ping", "params": {"p": ' + inner + "}}").encode()


def _size(rng: random.Random) -> bytes:
    n = rng.choice([70_000, 300_000, 2_000_000])
    return json.dumps({"id": "s", "method": "ping", "params": {"p": "x" * n}}).encode()


def _encoding(rng: random.Random) -> bytes:
    kind = rng.randrange(5)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
    if kind == 1:
        return '{"id": "e", "method": "ping"}'.encode("utf-16")
    if kind == 2:
        return b'{"id": "e", "method": "\xff\xfe"}'
    if kind == 3:
        return b'{"id": NaN, "method": "ping"}'
    return b'{"id": "e", "method": "ping"'  # truncated


def test_serve_trackers_survives_malformed_requests(tmp_path):
    port = free_port_pair()
    proc = subprocess.Popen([sys.executable, "-m", "humi.cli", "serve-trackers", "--source",
                             f"bvh:{SAMPLE_WALK}", "--port", str(port), "--out",
                             str(tmp_path / "rec"), "--duration", "240"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    from humi.interop.humi_rpc import RpcClient

    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)

    def call(payload: bytes, timeout_ms: int = 5000) -> dict | None:
        sock.send_multipart([b"", payload])
        if not sock.poll(timeout_ms):
            return None
        frames = sock.recv_multipart()
        return json.loads(frames[-1])

    try:
        probe = RpcClient(f"tcp://127.0.0.1:{port}", timeout_s=0.5)
        deadline = time.monotonic() + 120
        while True:  # up once humi's own client gets its pong
            try:
                if probe.call("ping") == "pong":
                    break
            except Exception:  # still starting
                assert time.monotonic() < deadline and proc.poll() is None
        probe.close()
        sock.connect(f"tcp://127.0.0.1:{port}")
        rng = random.Random(36)
        for kind in (_types, _depth, _size, _encoding):
            for _ in range(EACH):
                reply = call(kind(rng))
                assert reply is not None, f"no answer to a {kind.__name__} message"
                assert proc.poll() is None, proc.stderr.read()[-3000:]
                if "code" not in reply:  # well-formed enough to answer
                    assert set(reply) == {"id", "result"}, reply
        assert call(b'{"id": "p", "method": "ping"}') == {"id": "p", "result": "pong"}
        # Well-formed requests among the fuzz may have started a recording: end it first.
        call(b'{"id": "q", "method": "stop_recording"}')
        before = len(list((tmp_path / "rec").glob("recording_*.json")))
        assert call(b'{"id": "r", "method": "start_recording", "params": {"prompt": "x"}}'
                    )["result"] == {"status": "ok"}
        time.sleep(0.5)
        stopped = call(b'{"id": "t", "method": "stop_recording"}')["result"]
        assert stopped["frames"] > 0
    finally:
        sock.close()
        proc.terminate()
        proc.wait(30)
    assert len(list((tmp_path / "rec").glob("recording_*.json"))) == before + 1
