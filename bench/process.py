"""``humi process`` speed on the bundled sample session, as a multiple of real time.

    .venv/bin/python bench/process.py [--workers N]

The bundled sample (data/sample/session: three episodes, six 672x504 gripper videos at
30 fps, 38 s of video in all) is processed from scratch into a temporary directory, then
again without changes. Printed: seconds, the multiple of real time (recorded seconds of all
cameras over processing seconds; goal at least 4x on this 2-core machine), the same run with
one worker (the baseline: no parallelism) and the rerun's share of the first run's time
(goal under 10%).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from humi.capture.session import Session
from humi.process.pipeline import ProcessConfig, process_session
from humi.process.telemetry import read_telemetry

SAMPLE = Path(__file__).resolve().parents[1] / "data/sample/session"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=0, help="0: one per core")
    args = parser.parse_args()
    session = Session.open(SAMPLE)
    recorded = sum(read_telemetry(SAMPLE / "videos" / name).duration
                   for name in session.meta["videos"])
    with tempfile.TemporaryDirectory() as tmp:
        base = process_session(SAMPLE, Path(tmp) / "serial", ProcessConfig(workers=1))
        first = process_session(SAMPLE, Path(tmp) / "dataset",
                                ProcessConfig(workers=args.workers))
        again = process_session(SAMPLE, Path(tmp) / "dataset",
                                ProcessConfig(workers=args.workers))
    files = len(session.meta["videos"])
    print(f"humi process: {recorded:.1f} s of video ({files} files, two cameras) in "
          f"{first.seconds:.2f} s = {recorded / first.seconds:.1f}x real time; kept "
          f"{len(first.kept)} episode(s)")
    print(f"one worker (baseline): {base.seconds:.2f} s = {recorded / base.seconds:.1f}x real "
          f"time; parallel speed-up {base.seconds / first.seconds:.2f}x")
    print(f"rerun without changes: {again.seconds:.3f} s = "
          f"{100 * again.seconds / first.seconds:.1f}% of the first run")


if __name__ == "__main__":
    main()
