"""``humi process`` speed, as a multiple of real time and against decoding alone.

    .venv/bin/python bench/process.py [--workers N] [--resolution sample|2.7k] [--episodes N]
                                      [--bitrate 60]

``sample`` (default): the bundled session (data/sample/session: three episodes, six
672x504 30 fps recordings on two cameras, one in two chapters) is processed from scratch
into a temporary directory, with one worker (the baseline: no parallelism) and with the
default workers, then again without changes.

``2.7k``: a session like the sample but as GoPro films it, 2704x2028 at 60 fps and
``--bitrate`` Mbit/s (60, a GoPro's; decoding costs grow with the bitrate), ``--episodes`` of
them (default 1), is rendered first; then, in the same run, every one of its files is
decoded once with PyAV's frame threads and nothing else (decode-only throughput: the floor
of any processing), and the session is processed. Goal: processing at least half the
decode-only throughput.

Both then process **two sessions into one dataset** (the session and a copy of it, named
apart: ``humi process DAY1 DAY2 --out``), from scratch and once more after a third session is
added (the copy again): the second run must compute only the new session.

Printed: seconds, recorded seconds of all cameras over processing seconds (real time), the
ratios.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from humi.capture.session import Session
from humi.process.pipeline import ProcessConfig, process_session
from humi.process.telemetry import join_chapters, read_telemetry

SAMPLE = Path(__file__).resolve().parents[1] / "data/sample/session"
BVH = Path(__file__).resolve().parents[1] / "data/sample/cmu_12_01_walk.bvh"


def recorded_seconds(session_path: Path) -> tuple[float, int, int]:
    """Seconds of video over all recordings, the number of files and of frames."""
    session = Session.open(session_path)
    seconds, files, frames = 0.0, 0, 0
    for rec in session.recordings:
        tel, _ = join_chapters([read_telemetry(session_path / "videos" / c)
                                for c in rec.chapters])
        seconds += tel.duration
        files += len(rec.chapters)
        frames += len(tel.frame_times)
    return seconds, files, frames


def decode_only(session_path: Path) -> float:
    """Seconds to decode every frame of every file once (PyAV, frame threads)."""
    import av

    start = time.perf_counter()
    for rec in Session.open(session_path).recordings:
        for chapter in rec.chapters:
            with av.open(str(session_path / "videos" / chapter)) as container:
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                for _ in container.decode(stream):
                    pass
    return time.perf_counter() - start


def bench_sessions(session: Path, tmp: Path, workers: int, one_session_s: float) -> None:
    """Two sessions into one dataset, then a third added."""
    import shutil

    from humi.process.session_set import process_sessions

    days = []
    for name in ("day1", "day2", "day3"):
        shutil.copytree(session, tmp / name)
        days.append(tmp / name)
    config = ProcessConfig(workers=workers)
    start = time.perf_counter()
    two = process_sessions(days[:2], tmp / "lab", config, echo=lambda _: None)
    two_s = time.perf_counter() - start
    start = time.perf_counter()
    three = process_sessions(days, tmp / "lab", config, echo=lambda _: None)
    three_s = time.perf_counter() - start
    computed = [s.name for s in three.sessions if s.result.computed_steps]
    print(f"two sessions into one dataset: {two_s:.1f} s ({len(two.kept)} episodes) = "
          f"{two_s / (2 * one_session_s):.2f}x two single-session runs; a third added: "
          f"{three_s:.1f} s, computed only {computed} ({len(three.kept)} episodes)")


def bench_sample(workers: int) -> None:
    recorded, files, _ = recorded_seconds(SAMPLE)
    with tempfile.TemporaryDirectory() as tmp:
        base = process_session(SAMPLE, Path(tmp) / "serial", ProcessConfig(workers=1))
        first = process_session(SAMPLE, Path(tmp) / "dataset", ProcessConfig(workers=workers))
        again = process_session(SAMPLE, Path(tmp) / "dataset", ProcessConfig(workers=workers))
        bench_sessions(SAMPLE, Path(tmp), workers, first.seconds)
    print(f"humi process: {recorded:.1f} s of video ({files} files, two cameras) in "
          f"{first.seconds:.2f} s = {recorded / first.seconds:.1f}x real time; kept "
          f"{len(first.kept)} episode(s)")
    print(f"one worker (baseline): {base.seconds:.2f} s = {recorded / base.seconds:.1f}x real "
          f"time; parallel speed-up {base.seconds / first.seconds:.2f}x")
    print(f"rerun without changes: {again.seconds:.3f} s = "
          f"{100 * again.seconds / first.seconds:.1f}% of the first run")


def bench_27k(workers: int, episodes: int, bitrate: float) -> None:
    from humi.synthetic.sample_session import SampleConfig, build_sample_session

    with tempfile.TemporaryDirectory() as tmp:
        session = Path(tmp) / "session"
        start = time.perf_counter()
        build_sample_session(session, BVH, SampleConfig(
            episodes=episodes, resolution=(2704, 2028), fps=60.0, bitrate=bitrate,
            chapter_episode=0, texture_noise=3.0))
        print(f"rendered a 2704x2028 60 fps session at {bitrate:g} Mbit/s ({episodes} "
              f"episode(s)) in {time.perf_counter() - start:.0f} s")
        recorded, files, frames = recorded_seconds(session)
        decode = decode_only(session)
        result = process_session(session, Path(tmp) / "dataset", ProcessConfig(workers=workers))
        bench_sessions(session, Path(tmp), workers, result.seconds)
    print(f"decode only (PyAV frame threads): {frames} frames in {decode:.1f} s = "
          f"{frames / decode:.0f} frames/s, {recorded / decode:.2f}x real time")
    print(f"humi process: {recorded:.1f} s of video ({files} files) in {result.seconds:.1f} s = "
          f"{frames / result.seconds:.0f} frames/s, {recorded / result.seconds:.2f}x real time; "
          f"kept {len(result.kept)} episode(s)")
    print(f"processing / decode-only throughput: {decode / result.seconds:.2f} (goal 0.5)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=0, help="0: one per core")
    parser.add_argument("--resolution", choices=("sample", "2.7k"), default="sample")
    parser.add_argument("--episodes", type=int, default=1, help="2.7k sessions only")
    parser.add_argument("--bitrate", type=float, default=60.0,
                        help="Mbit/s of the 2.7k session's videos (a GoPro's 2.7K60: 60)")
    args = parser.parse_args()
    if args.resolution == "2.7k":
        bench_27k(args.workers, args.episodes, args.bitrate)
    else:
        bench_sample(args.workers)


if __name__ == "__main__":
    main()
