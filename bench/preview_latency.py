"""Preview latency: tracker sample to scene update sent, at 90 Hz input.

    .venv/bin/python bench/preview_latency.py [--seconds 20] [--draw-rate 90]

A BVH clip resampled to 90 Hz plays at real time through the preview (streaming IK,
feasibility, scene update of every body, target and keypoint frame). Latency is measured from
the moment the sample reaches the preview to the end of the scene update call (viser has
queued the messages for the browser). ``--draw-rate 90`` sends every sample (the default
preview sends at most 30 a second). Goal: p99 under 20 ms on this machine.
"""

from __future__ import annotations

import argparse
import socket
import time
from pathlib import Path

import numpy as np

from humi.capture.mocap import BVHSource
from humi.capture.source import PacedSource
from humi.preview.app import PreviewApp

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--draw-rate", type=float, default=90.0)
    args = parser.parse_args()
    clip = BVHSource(REPO / "data/sample/cmu_12_01_walk.bvh")
    source = PacedSource(clip.robot_targets().resampled(90.0), loop=True)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = PreviewApp(source, None, port=port, draw_rate=args.draw_rate)
    app.start()
    time.sleep(args.seconds)
    app.stop()
    lat = 1000 * app.latencies[90:]  # skip the first second (first-frame solve, JIT warm-up)
    rates = app.rates()
    print(f"preview latency at {rates['input_hz']:.0f} Hz input, {args.draw_rate:g} Hz scene "
          f"updates, {len(lat)} updates: p50 {np.percentile(lat, 50):.2f} ms, p99 "
          f"{np.percentile(lat, 99):.2f} ms, max {lat.max():.2f} ms; IK {rates['ik_ms']:.2f} "
          "ms/frame")


if __name__ == "__main__":
    main()
