"""Gripper-width throughput against a UMI-style extraction and the decode floor, on a 2.7K60
video at GoPro's bitrate.

    .venv/bin/python bench/gripper.py [--frames 480] [--resolution 2704x2028] [--fps 60]
                                      [--bitrate 60]

The video is rendered with known widths (textured background, blur, noise) and encoded as a
GoPro records: H.264 at ``--bitrate`` Mbit/s (60: a GoPro's 2.7K60). At a renderer's low
bitrate decoding is several times cheaper and every method looks faster than it is on a real
card. All three run as whole processes in the same bench run, timed from launch to exit
(imports, worker start-up and all):

* **decode only** (the floor of any method that reads every frame): PyAV with its frame
  threads, each frame's luma plane touched;
* **baseline, UMI-style** (what UMI's tag detection does, written plainly and competently):
  one process; PyAV decode with its frame threads (``thread_type = "AUTO"``); full-frame
  ``ArucoDetector.detectMarkers`` (subpixel corners) on every frame's grey image; fisheye
  undistortion of the corners, ``SOLVEPNP_IPPE_SQUARE`` per finger tag, UMI's depth gate;
  width = x_right - x_left.
* **humi**: ``humi gripper-width`` (region of interest tracked frame to frame, decoding and
  detection in parallel over all cores).

Printed: frames per second of each, humi over the baseline (goal at least 1.6x) and over
decode-only (goal at least 0.7x), and both methods' errors against the rendered truth.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BASELINE = r'''
import sys, json, time
import av, cv2, numpy as np
from humi.bundled import umi_file
from humi.camera import ArucoConfig, FisheyeIntrinsics

video, out = sys.argv[1], sys.argv[2]
aruco = ArucoConfig.from_umi_yaml(umi_file("aruco_config.yaml"))
params = cv2.aruco.DetectorParameters()
params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
detector = cv2.aruco.ArucoDetector(aruco.dictionary_object(), params)
widths = []
with av.open(video) as container:
    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    cam = FisheyeIntrinsics.from_umi_json(umi_file("gopro_intrinsics_2_7k.json")).scaled_to(
        stream.codec_context.width, stream.codec_context.height)
    for frame in container.decode(stream):
        corners, ids, _ = detector.detectMarkers(frame.to_ndarray(format="gray"))
        xs = {}
        for c, i in zip(corners, [] if ids is None else ids.ravel()):
            if int(i) not in (0, 1):
                continue
            side = aruco.size(int(i))
            obj = 0.5 * side * np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], float)
            norm = cv2.fisheye.undistortPoints(c.reshape(-1, 1, 2).astype(float), cam.K, cam.D)
            ok, _, t = cv2.solvePnP(obj, norm, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
            if ok and abs(t[2, 0] - 0.072) <= 0.008:
                xs[int(i)] = float(t[0, 0])
        if 0 in xs and 1 in xs:
            widths.append(xs[1] - xs[0])
        elif xs:
            widths.append(2 * abs(next(iter(xs.values()))))
        else:
            widths.append(float("nan"))
json.dump(widths, open(out, "w"))
'''


DECODE_ONLY = r'''
import sys
import av, numpy as np
with av.open(sys.argv[1]) as container:
    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    total = 0
    for frame in container.decode(stream):
        plane = frame.planes[0]
        total += int(np.frombuffer(plane, np.uint8)[:: 4096].sum())  # touch the luma
print(total)
'''


def bitrate(video: Path, frames: int, fps: float) -> float:
    """The file's Mbit/s."""
    return video.stat().st_size * 8 / (frames / fps) / 1e6


def _timed(cmd: list[str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{cmd[:4]} failed: {proc.stderr[-2000:]}")
    return time.perf_counter() - start


def _report(name: str, frames: int, seconds: float, width: np.ndarray, truth: np.ndarray
            ) -> float:
    err = np.abs(width - truth)
    err = err[np.isfinite(err)]
    fps = frames / seconds
    print(f"{name:<46} {fps:6.1f} frames/s ({seconds:5.1f} s), valid "
          f"{100 * np.isfinite(width).mean():5.1f}%, error median {1000 * np.median(err):.2f} "
          f"mm, p95 {1000 * np.percentile(err, 95):.2f} mm")
    return fps


def main() -> None:
    from humi.synthetic.render import render_gripper_video

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=480)
    parser.add_argument("--resolution", default="2704x2028")
    parser.add_argument("--fps", type=float, default=60.0)
    parser.add_argument("--bitrate", type=float, default=60.0,
                        help="Mbit/s of the re-encoded video (a GoPro's 2.7K60: about 60)")
    parser.add_argument("--texture-noise", type=float, default=3.0,
                        help="background grain (grey levels): 3 is a room as a GoPro sees it, "
                        "12 a grainy scene that makes full-frame detection twice as slow")
    args = parser.parse_args()
    w, h = (int(x) for x in args.resolution.split("x"))
    t = np.arange(args.frames) / args.fps
    widths = 0.03 + 0.025 * (1 - np.cos(2 * np.pi * t / 3.0))
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "GX010001.MP4"
        start = time.perf_counter()
        truth = render_gripper_video(video, widths, fps=args.fps, resolution=(w, h), seed=1,
                                     bitrate=args.bitrate, texture_noise=args.texture_noise)
        print(f"rendered {args.frames} frames at {w}x{h}, {args.fps:g} fps, H.264 at "
              f"{bitrate(video, args.frames, args.fps):.1f} Mbit/s in "
              f"{time.perf_counter() - start:.1f} s; {os.cpu_count()} cores")
        decode_script = Path(tmp) / "decode_only.py"
        decode_script.write_text(DECODE_ONLY)
        floor_s = _timed([sys.executable, str(decode_script), str(video)])
        script = Path(tmp) / "umi_style.py"
        script.write_text(BASELINE)
        base_out = Path(tmp) / "baseline.json"
        base_s = _timed([sys.executable, str(script), str(video), str(base_out)])
        humi_out = Path(tmp) / "humi.npz"
        humi_s = _timed([sys.executable, "-m", "humi.cli", "gripper-width", str(video),
                         "--out", str(humi_out)])
        floor = args.frames / floor_s
        print(f"{'decode only (PyAV frame threads, luma)':<46} {floor:6.1f} frames/s "
              f"({floor_s:5.1f} s)")
        base = _report("UMI-style baseline (1 process, full frame)", args.frames, base_s,
                       np.array(json.loads(base_out.read_text()), dtype=float), truth["width"])
        ours = _report("humi gripper-width", args.frames, humi_s,
                       np.load(humi_out)["width"], truth["width"])
        print(f"humi / baseline: {ours / base:.2f}x (goal 1.6x); humi / decode-only: "
              f"{ours / floor:.2f}x (goal 0.7x)")

if __name__ == "__main__":
    main()
