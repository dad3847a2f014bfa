"""``humi process`` speed on the sample session, as a multiple of real time.

    .venv/bin/python bench/process.py

Builds the synthetic sample session (two gripper videos of 10.5 s carrying the real GoPro
Max GPMF track; needs ../shared), processes it from scratch, then again without changes.
Printed: seconds, the multiple of real time (recorded seconds of both cameras over processing
seconds; goal at least 4x on this 2-core machine) and the rerun's share of the first run's time
(goal under 10%).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from humi.process.pipeline import ProcessConfig, process_session
from humi.process.sample import build_sample_session
from humi.process.telemetry import read_telemetry

REPO = Path(__file__).resolve().parents[1]
GOPRO = REPO.parent / "shared/data/gopro/max-heromode.mp4"


def main() -> None:
    if not GOPRO.exists():
        raise SystemExit(f"needs {GOPRO} (the real GPMF track of the sample videos)")
    with tempfile.TemporaryDirectory() as tmp:
        session = Path(tmp) / "session"
        build_sample_session(session, GOPRO, REPO / "data/sample/cmu_12_01_walk.bvh")
        recorded = sum(read_telemetry(v).duration for v in sorted((session / "videos").glob(
            "*.mp4")))
        config = ProcessConfig(min_feasible_fraction=0.3)
        start = time.perf_counter()
        result = process_session(session, Path(tmp) / "dataset", config)
        first = time.perf_counter() - start
        start = time.perf_counter()
        process_session(session, Path(tmp) / "dataset", config)
        again = time.perf_counter() - start
    print(f"humi process: {recorded:.1f} s of video (2 cameras) in {first:.1f} s = "
          f"{recorded / first:.1f}x real time; kept {len(result.kept)} episode(s)")
    print(f"rerun without changes: {again:.2f} s = {100 * again / first:.1f}% of the first run")


if __name__ == "__main__":
    main()
