"""Deployment timing on this machine: chunk latency over loopback ZeroMQ, and the 50 Hz
loop's period jitter with the high-level node running beside it.

    .venv/bin/python bench/deploy_latency.py [--policy policy.onnx] [--seconds 40]

1. The protocol's cost: encode and decode (with its schema checks) of a 48-step chunk.
2. ``humi deploy lowlevel`` (sim backend) for ``--seconds`` while ``humi deploy highlevel
   --oracle`` runs beside it on the same two cores: the node's own statistics of the periods
   it spent running the student (following chunks or standing in the hold; jitter, compute)
   and of the chunks it accepted (arrival minus the high level's send stamp, on the robot's
   clock: loopback ZeroMQ plus the wait for the loop to pick the message up). Once spinning
   between ticks (the default), once sleeping (the baseline), and the node alone and idle.
3. The same, spinning, with hostile traffic beside it (``--flood`` messages/s from
   ``tests/link_fuzz.py``: garbage, replays, forged and future chunks, takeover attempts):
   the loop's jitter while it refuses them, against run 2's.

Without ``--policy`` it first builds a smoke student (1 teacher and 1 student iteration on
the bundled walk): untrained, so the simulated robot falls, but the loop's timing is the
deployed one (the same network, observation and physics work every step).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import deque
from math import nan
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
HUMI = [sys.executable, "-m", "humi.cli"]


def codec_cost(count: int = 2000) -> tuple[float, float]:
    """Mean encode and decode time (ms) of a 48-step, 3-keypoint chunk."""
    from humi.deploy.protocol import ChunkMessage, decode, encode
    from humi.highlevel.actions import Chunk

    h, k = 48, 3
    chunk = Chunk(time=np.arange(1, h + 1) / 20.0, keypoints=("pelvis", "left_gripper",
                                                              "right_gripper"),
                  pos=np.zeros((h, k, 3)), quat=np.tile([1.0, 0, 0, 0], (h, k, 1)),
                  widths=np.zeros((h, 2)), reference_pos=np.zeros((k, 3)),
                  reference_quat=np.tile([1.0, 0, 0, 0], (k, 1)), start=0.0)
    t = time.perf_counter()
    for i in range(count):
        data = encode(ChunkMessage(i, 0.0, chunk))
    t_enc = (time.perf_counter() - t) / count
    t = time.perf_counter()
    for _ in range(count):
        decode(data)
    return 1e3 * t_enc, 1e3 * (time.perf_counter() - t) / count


def smoke_policy(root: Path) -> Path:
    from humi.lowlevel.config import LowLevelTrainConfig, StudentTrainConfig
    from humi.lowlevel.distill import train_student
    from humi.lowlevel.export import export_lowlevel
    from humi.lowlevel.train import train_lowlevel

    motions = root / "motions"
    motions.mkdir()
    subprocess.run([*HUMI, "retarget", str(REPO / "data/sample/cmu_12_01_walk.bvh"), "--out",
                    str(motions / "walk.npz")], check=True, capture_output=True)
    teacher = train_lowlevel(LowLevelTrainConfig(motions=str(motions), out=str(root / "t"),
                                                 num_envs=8, max_iterations=1, device="cpu"))
    student = train_student(StudentTrainConfig(teacher=str(teacher), motions=str(motions),
                                               out=str(root / "s"), num_envs=8,
                                               max_iterations=1, device="cpu"))
    return export_lowlevel(student, root / "policy.onnx")


def live_session(port: int, timeout_s: float = 90.0) -> int:
    """The high-level session the robot serves, read from its state stream."""
    import zmq

    from humi.deploy.protocol import StateMessage, decode

    sub = zmq.Context.instance().socket(zmq.SUB)
    sub.setsockopt(zmq.SUBSCRIBE, b"")
    sub.setsockopt(zmq.LINGER, 0)
    sub.connect(f"tcp://127.0.0.1:{port + 1}")
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            if sub.poll(100):
                message = decode(sub.recv())
                if isinstance(message, StateMessage) and message.mode == "run":
                    return message.session
    finally:
        sub.close()
    raise SystemExit("the hierarchy never started running")


def flood(port: int, seconds: float, rate: float) -> dict:
    """Hostile traffic (tests/link_fuzz.py) at ``rate`` messages/s for ``seconds``."""
    sys.path.insert(0, str(REPO))
    from tests.link_fuzz import Flooder, HostileMessages

    session = live_session(port)
    flooder = Flooder(f"tcp://127.0.0.1:{port}",
                      HostileMessages(18, lambda: session, deque()),
                      count=int(seconds * rate), rate=rate).start()
    flooder.join(timeout=seconds + 60)
    return {"sent": flooder.total, "dropped": flooder.dropped}


def run_lowlevel(policy: Path, motion: Path | None, port: int, seconds: float,
                 with_highlevel: bool, log: Path, spin: bool = True,
                 flood_rate: float = 0.0) -> dict:
    cmd = [*HUMI, "deploy", "lowlevel", "--policy", str(policy), "--port", str(port),
           "--duration", str(seconds), "--log", str(log), "--json"]
    if not spin:
        cmd.append("--no-spin")
    # The smoke student falls and its joints leave their limits; keep it running anyway (the
    # timing of the policy-running loop is what is measured, not its posture).
    cmd += ["--joint-limit-margin", "10"]
    if motion is not None:
        cmd += ["--start", str(motion)]
    ll = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    hl = None
    if with_highlevel:
        deadline = time.monotonic() + 120
        while not (log.exists() and log.stat().st_size) and time.monotonic() < deadline:
            time.sleep(0.05)
        # The oracle on a loop at 10 Hz: enough chunks in --seconds for a p99.
        # Referenced to the executed pose, so that the untrained student, which falls, still
        # gets chunks within reach (the node refuses targets out of reach).
        hl = subprocess.Popen([*HUMI, "deploy", "highlevel", "--oracle", str(motion), "--loop",
                               "--rate", "10", "--reference", "executed",
                               "--robot", f"tcp://127.0.0.1:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        flooded = flood(port, seconds - 8.0, flood_rate) if flood_rate > 0 else None
        out, err = ll.communicate(timeout=seconds + 180)
    finally:
        for proc in (hl, ll):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    if ll.returncode != 0 or not out.strip():
        raise SystemExit(f"humi deploy lowlevel failed:\n{err[-2000:]}")
    result = json.loads(out.strip().splitlines()[-1])
    if flooded is not None:
        result["flood"] = flooded
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", type=Path, default=None)
    parser.add_argument("--motion", type=Path, default=None,
                        help="oracle demonstration (default: the bundled walk, retargeted)")
    parser.add_argument("--seconds", type=float, default=40.0)
    parser.add_argument("--port", type=int, default=6400)
    parser.add_argument("--flood", type=float, default=1000.0, metavar="MSG_PER_S",
                        help="also run with hostile traffic at this rate beside the high "
                        "level (0: skip)")
    args = parser.parse_args()

    enc, dec = codec_cost()
    print(f"protocol: encode {enc:.3f} ms, decode (schema check included) {dec:.3f} ms per "
          "48-step chunk")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        policy = args.policy
        motion = args.motion
        if policy is None:
            print("building a smoke student (about a minute) ...", flush=True)
            policy = smoke_policy(root)
            motion = motion or root / "motions" / "walk.npz"
        if motion is None:
            raise SystemExit("--motion is needed with --policy")
        alone = run_lowlevel(policy, motion, args.port, args.seconds, False,
                             root / "alone.jsonl")
        runs = {spin: run_lowlevel(policy, motion, args.port + 10 + 10 * spin, args.seconds,
                                   True, root / f"beside{spin}.jsonl", spin=spin)
                for spin in (False, True)}
        flooded = (run_lowlevel(policy, motion, args.port + 40, args.seconds, True,
                                root / "flood.jsonl", flood_rate=args.flood)
                   if args.flood > 0 else None)
    a = alone["all"]
    print(f"50 Hz loop alone (idle, waiting for a high level): {a['periods']} periods, jitter "
          f"p50 {a['jitter_p50_ms']:.3f} ms, p99 {a['jitter_p99_ms']:.3f} ms, max "
          f"{a['jitter_max_ms']:.3f} ms")
    for spin, label in ((False, "sleeping between ticks (baseline)"),
                        (True, "spinning between ticks (default)")):
        b = runs[spin]["running"]
        if b.get("periods", 0) == 0 or "chunks" not in b:
            print(f"{label}: the hierarchy never ran")
            continue
        print(f"50 Hz loop running the student with the high level beside it, {label}: "
              f"{b['periods']} periods, jitter p50 {b['jitter_p50_ms']:.3f} ms, p99 "
              f"{b['jitter_p99_ms']:.3f} ms, max {b['jitter_max_ms']:.3f} ms; compute p50 "
              f"{b['compute_p50_ms']:.2f} ms, p99 {b['compute_p99_ms']:.2f} ms; chunk latency "
              f"({b['chunks']} chunks) p50 {b['chunk_latency_p50_ms']:.3f} ms, p99 "
              f"{b['chunk_latency_p99_ms']:.3f} ms")
    if flooded is not None:
        b, f = flooded["running"], flooded["flood"]
        print(f"50 Hz loop running the student with the high level beside it and "
              f"{args.flood:g} hostile messages/s ({f['sent']} sent, {f['dropped']} refused by "
              f"ZeroMQ's queue, {flooded['rejected']} rejected by the node): "
              f"{b.get('periods', 0)} periods, jitter p50 {b.get('jitter_p50_ms', nan):.3f} ms, "
              f"p99 {b.get('jitter_p99_ms', nan):.3f} ms, max {b.get('jitter_max_ms', nan):.3f} "
              f"ms; chunks accepted {b.get('chunks', 0)}, mode at the end {flooded['mode']}")
        base = runs[True]["running"]
        if base.get("periods") and b.get("periods"):
            print(f"jitter p99 ratio (flooded / not flooded, spinning): "
                  f"{b['jitter_p99_ms'] / base['jitter_p99_ms']:.2f}")
    if all(runs[s]["running"].get("chunks") for s in (False, True)):
        ratio = (runs[True]["running"]["chunk_latency_p99_ms"]
                 / runs[False]["running"]["chunk_latency_p99_ms"])
        print(f"chunk latency p99 ratio (spinning / sleeping): {ratio:.2f}")


if __name__ == "__main__":
    main()
