"""Gripper-width throughput against UMI's way, on a rendered 2.7k video with known widths.

    .venv/bin/python bench/gripper.py [--frames 240] [--resolution 2704x2028]

Baseline, in the same run: what UMI's detect step does, one process, full-frame ArUco
detection on every decoded frame, then pose and width (humi's code with the region of
interest off and one worker). humi: region of interest tracked frame to frame, decoding and
detection in parallel over all cores. Both are scored against the rendered ground truth.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from humi.process.gripper import GripperWidthConfig, measure_gripper_widths
from humi.process.render import render_gripper_video


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=240)
    parser.add_argument("--resolution", default="2704x2028")
    args = parser.parse_args()
    w, h = (int(x) for x in args.resolution.split("x"))
    t = np.arange(args.frames) / 30.0
    widths = 0.03 + 0.025 * (1 - np.cos(2 * np.pi * t / 3.0))
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "gripper.mp4"
        start = time.perf_counter()
        truth = render_gripper_video(video, widths, fps=30.0, resolution=(w, h), seed=1)
        print(f"rendered {args.frames} frames at {w}x{h} in {time.perf_counter() - start:.1f} s;"
              f" {os.cpu_count()} cores")
        runs = {
            "UMI-style baseline (1 process, full frame)": GripperWidthConfig(use_roi=False,
                                                                             workers=1),
            "humi (ROI tracking, all cores)": GripperWidthConfig(),
        }
        fps = {}
        for name, config in runs.items():
            start = time.perf_counter()
            result = measure_gripper_widths(video, config=config)
            elapsed = time.perf_counter() - start
            fps[name] = args.frames / elapsed
            err = np.abs(result.width - truth["width"])
            err = err[np.isfinite(err)]
            print(f"{name:<44} {fps[name]:6.1f} frames/s, "
                  f"valid {100 * result.valid_fraction:5.1f}%, "
                  f"error median {1000 * np.median(err):.2f} mm, "
                  f"p95 {1000 * np.percentile(err, 95):.2f} mm")
        base, ours = fps.values()
        print(f"speed-up over the baseline: {ours / base:.1f}x")


if __name__ == "__main__":
    main()
