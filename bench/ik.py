"""Whole-body IK speed and accuracy on a real mocap clip, beside a GMR-style baseline.

    .venv/bin/python bench/ik.py [--clip BVH] [--fps 50] [--seconds S]

Runs on one core (CPU affinity and single-threaded BLAS), on the same 50 Hz keypoint targets:

* humi streaming: warm-started, the default fixed budget, per-frame latency percentiles;
* humi batch: every frame to tolerance, collision avoidance on, null-space smoothing;
* baseline, the GMR-style loop: mink, one ``FrameTask`` per keypoint, two stages (coarse:
  orientations plus pelvis and feet positions; then all), up to 10 solves per stage until
  the error improves by less than 1e-3, GMR's damping 0.5, joint limits, no collision limit;
  like humi it holds the gripper-driving wrist-yaw joints at zero (same robot).

Residuals are measured the same way for all three (humi's feasibility monitor).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import sys
import time
from pathlib import Path

import mink
import numpy as np

from humi.capture import BVHSource
from humi.ik import IKConfig
from humi.ik.feasibility import FeasibilityReport
from humi.ik.solver import WholeBodyIK
from humi.keypoints import KeypointTargets
from humi.robot import default_robot

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CLIP = REPO.parent / "shared/data/mocap/cmu_13_29_squats_bendover_jumpingjacks.bvh"
SAMPLE_CLIP = REPO / "data/sample/cmu_12_01_walk.bvh"


def gmr_style_baseline(ik: WholeBodyIK, targets: KeypointTargets) -> tuple[np.ndarray, float]:
    """The GMR-style loop on humi's robot model; returns (qpos, solve seconds)."""
    robot = ik.robot
    configuration = mink.Configuration(robot.model, q=robot.natural_qpos.copy())
    coarse_position = {"pelvis": 100.0, "left_foot": 100.0, "right_foot": 100.0}
    stage1 = [
        mink.FrameTask(k.frame_name, k.frame_type, coarse_position.get(k.name, 0.0), 10.0)
        for k in robot.keypoints
    ]
    stage2 = [mink.FrameTask(k.frame_name, k.frame_type, 100.0, 10.0) for k in robot.keypoints]
    limits = [mink.ConfigurationLimit(robot.model)]
    # Same robot as humi's: the wrist-yaw motors drive the grippers, so they stay at zero.
    frozen = [mink.DofFreezingTask(robot.model, [int(i) for i in robot.gripper_dof_adr])]
    qpos = np.empty((targets.num_frames, robot.model.nq))
    dt = 1.0 / 50.0
    start = time.perf_counter()
    for t in range(targets.num_frames):
        for k in range(len(robot.keypoints)):
            pose = mink.SE3(wxyz_xyz=np.concatenate([targets.quat[t, k], targets.pos[t, k]]))
            stage1[k].set_target(pose)
            stage2[k].set_target(pose)
        if t == 0:
            q0 = robot.natural_qpos.copy()
            q0[:3], q0[3:7] = targets.pos[0, 0], targets.quat[0, 0]
            configuration.update(q0)
        for tasks in (stage1, stage2):
            prev = np.inf
            for _ in range(10):
                v = mink.solve_ik(
                    configuration,
                    tasks,
                    dt,
                    "daqp",
                    damping=0.5,
                    limits=limits,
                    constraints=frozen,
                )
                configuration.integrate_inplace(v, dt)
                err = np.linalg.norm(
                    np.concatenate([task.compute_error(configuration) for task in tasks])
                )
                if prev - err < 1e-3:
                    break
                prev = err
        qpos[t] = configuration.q
    return qpos, time.perf_counter() - start


def report_of(ik: WholeBodyIK, targets: KeypointTargets, qpos: np.ndarray) -> FeasibilityReport:
    frames = []
    for t in range(targets.num_frames):
        ik.set_targets(targets.pos[t], targets.quat[t], targets.valid[t])
        ik.configuration.update(qpos[t])
        frames.append(ik.evaluate())
    return FeasibilityReport.from_frames(targets.time, frames, 0, ik.robot.joint_names)


def describe(name: str, report: FeasibilityReport, fps: float) -> dict:
    return {
        "name": name,
        "fps": fps,
        "pos_mean_mm": 1000 * float(np.nanmean(report.position_error)),
        "pos_p95_mm": 1000 * float(np.nanpercentile(report.position_error, 95)),
        "ori_mean_deg": float(np.nanmean(report.orientation_error_deg)),
        "feasible": report.feasible_fraction,
        "min_dist_mm": 1000 * float(report.min_collision_distance.min()),
        "per_keypoint_mm": np.round(1000 * np.nanmean(report.position_error, axis=0), 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--clip",
        type=Path,
        action="append",
        default=None,
        help="BVH clip (repeatable); default: the squat/jumping-jack clip in "
        "../shared and the bundled walk",
    )
    parser.add_argument("--fps", type=float, default=50.0)
    parser.add_argument("--seconds", type=float, default=20.0, help="clip length used")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    print("humi IK benchmark (bench/ik.py): one core, single-threaded BLAS")
    clips = args.clip or [c for c in (DEFAULT_CLIP, SAMPLE_CLIP) if c.exists()]
    for clip in clips:
        bench_clip(clip, args.fps, args.seconds)
    return 0


def bench_clip(clip: Path, fps: float, seconds: float) -> None:
    source = BVHSource(clip)
    robot = default_robot()
    targets = source.robot_targets(robot.standing_pelvis_height).resampled(fps)
    keep = targets.time <= targets.time[0] + seconds
    targets = KeypointTargets.create(targets.time[keep], targets.pos[keep], targets.quat[keep],
                                     targets.valid[keep], pelvis_height_scale=
                                     targets.pelvis_height_scale)
    config = IKConfig()
    ik = WholeBodyIK(robot, config)
    print(f"\nclip {clip.name}: {targets.num_frames} frames at {fps:g} Hz, one core")

    # Streaming: per-frame latency of the solve alone, then feasibility per frame.
    ik.reset()
    latency = np.empty(targets.num_frames)
    qpos_stream = np.empty((targets.num_frames, robot.model.nq))
    for t in range(targets.num_frames):
        t0 = time.perf_counter()
        qpos_stream[t] = ik.stream(
            targets.pos[t], targets.quat[t], targets.valid[t], float(targets.time[t])
        )
        latency[t] = time.perf_counter() - t0
    steady = latency[1:]  # frame 0 converges from the natural posture
    t0 = time.perf_counter()
    stream_report = report_of(ik, targets, qpos_stream)
    feasibility_ms = 1000 * (time.perf_counter() - t0) / targets.num_frames
    stream = describe("humi streaming", stream_report, 1.0 / float(np.mean(steady)))

    batch_result = WholeBodyIK(robot, config).solve_batch(targets)
    batch = describe("humi batch", batch_result.report, batch_result.frames_per_second)

    base_qpos, base_seconds = gmr_style_baseline(ik, targets)
    base = describe(
        "GMR-style baseline", report_of(ik, targets, base_qpos), targets.num_frames / base_seconds
    )

    header = (
        f"{'':<20}{'frames/s':>10}{'pos mean':>10}{'pos p95':>10}{'rot mean':>10}"
        f"{'feasible':>10}{'min dist':>10}"
    )
    print(header)
    for row in (stream, batch, base):
        print(
            f"{row['name']:<20}{row['fps']:>10.0f}{row['pos_mean_mm']:>8.1f}mm"
            f"{row['pos_p95_mm']:>8.1f}mm{row['ori_mean_deg']:>9.2f}°"
            f"{100 * row['feasible']:>9.1f}%{row['min_dist_mm']:>8.1f}mm"
        )
    for row in (stream, batch, base):
        print(
            f"  {row['name']}: mean position residual per keypoint (pelvis, grippers, feet) "
            f"{row['per_keypoint_mm'].tolist()} mm"
        )
    p50, p99 = np.percentile(steady, [50, 99]) * 1000
    print(
        f"streaming latency per frame: p50 {p50:.2f} ms, p99 {p99:.2f} ms, "
        f"max {steady.max() * 1000:.2f} ms; feasibility report {feasibility_ms:.2f} ms/frame"
    )
    print(
        f"ratios to baseline: streaming speed {stream['fps'] / base['fps']:.1f}x, "
        f"batch speed {batch['fps'] / base['fps']:.1f}x, batch mean residual "
        f"{batch['pos_mean_mm'] / base['pos_mean_mm']:.2f}x"
    )


if __name__ == "__main__":
    sys.exit(main())
