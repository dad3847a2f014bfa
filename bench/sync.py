"""Seconds to synchronise a 10-minute recording (goal: under 1 s on this machine).

    .venv/bin/python bench/sync.py [--minutes 10]

The camera gyro is 10 minutes built from the real GoPro Max gyro in ../shared (random,
randomly rotated chunks; a smooth synthetic gyro when ../shared is absent); the tracker is
simulated from it at 90 Hz with jitter, noise, a 0.3 s dropout, a 3.21 s offset and 45 ppm
drift. Printed: wall time of ``synchronize`` (coarse correlation, vector refinement, drift),
the errors against the ground truth, and, as a baseline in the same run, the coarse
magnitude-only step alone.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from humi.geometry import quat_distance, so3_exp
from humi.process.sync import SyncConfig, synchronize
from humi.process.telemetry import read_telemetry
from humi.synthetic.tracker_simulation import lengthen_gyro, simulate_tracker

REPO = Path(__file__).resolve().parents[1]
VIDEO = REPO.parent / "shared/data/gopro/max-heromode.mp4"


def source_gyro(seconds: float) -> tuple[np.ndarray, np.ndarray, str]:
    if VIDEO.exists():
        tel = read_telemetry(VIDEO)
        t, w = lengthen_gyro(tel.gyro.time, tel.gyro.data, seconds, seed=0)
        return t, w, "real GoPro Max gyro, re-chunked"
    rng = np.random.default_rng(0)
    t = np.arange(int(seconds * 200)) / 200.0
    w = sum(rng.normal(scale=0.5, size=3) * np.sin(2 * np.pi * rng.uniform(0.1, 2) * t
                                                   + rng.uniform(0, 6.3))[:, None]
            for _ in range(12))
    return t, w, "synthetic gyro"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args()
    t, w, what = source_gyro(60.0 * args.minutes)
    mount = so3_exp([0.3, -1.2, 2.0])
    offset, drift = 3.21, 45.0
    tt, q, v = simulate_tracker(t, w, mount, offset=offset, drift_ppm=drift,
                                dropout=(120.0, 0.3), seed=1)
    print(f"{args.minutes:g} min recording ({what}): {len(t)} gyro samples, "
          f"{len(tt)} tracker samples")
    start = time.perf_counter()
    result = synchronize(t, w, tt, q, v)
    full = time.perf_counter() - start
    # Baseline: the magnitude correlation alone (a huge min_drift_span skips the drift step;
    # the refinement is what it lacks, so its coarse offset is the baseline's answer).
    start = time.perf_counter()
    coarse = synchronize(t, w, tt, q, v, SyncConfig(min_drift_span=1e9)).coarse_offset_s
    baseline = time.perf_counter() - start
    print(f"humi sync:      {full:.2f} s; offset error {1000 * (result.offset_s - offset):+.3f} ms,"
          f" drift {result.drift_ppm:+.1f} ppm (true {drift:+.1f}), rotation error "
          f"{np.degrees(quat_distance(result.camera_to_tracker_quat, mount)):.3f} deg")
    print(f"magnitude-only: offset error {1000 * (coarse - offset):+.3f} ms (no drift model: "
          f"{1e3 * drift * 1e-6 * t[-1]:.1f} ms off by the end); without drift {baseline:.2f} s")
    print(f"ratio of full sync time to the run without drift: {full / baseline:.2f}")


if __name__ == "__main__":
    main()
