"""The student's keypoint command for one robot, as the 50 Hz controller computes it: humi's
NumPy version (what the robot runs now, without torch) against the torch version the
controller ran before (the training function, one environment, one CPU thread), in the same
process on the same random poses.

    .venv/bin/python bench/student_command.py [--calls 2000]

Prints ms per call for each and the ratio (torch / NumPy), and checks that both give the
same numbers.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from humi.lowlevel import student_torch
from humi.lowlevel.student import StudentObservationConfig, keypoint_command


def _poses(rng: np.random.Generator, config: StudentObservationConfig) -> tuple:
    w, m = config.waypoints, len(config.keypoints)

    def quats(*shape):
        q = rng.normal(size=(*shape, 4))
        return q / np.linalg.norm(q, axis=-1, keepdims=True)

    return (rng.normal(size=(1, w, m, 3)), quats(1, w, m), rng.normal(size=(1, m, 3)),
            quats(1, m), rng.normal(size=(1, m, 3)), quats(1, m), rng.normal(size=(1, 3)),
            quats(1))


def _time(fn, args: tuple, config: StudentObservationConfig, calls: int) -> float:
    for _ in range(50):
        fn(config, *args)
    start = time.perf_counter()
    for _ in range(calls):
        fn(config, *args)
    return 1e3 * (time.perf_counter() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=2000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = StudentObservationConfig()
    poses = _poses(np.random.default_rng(0), config)
    tensors = tuple(torch.as_tensor(p) for p in poses)
    diff = np.abs(keypoint_command(config, *poses)
                  - student_torch.keypoint_command(config, *tensors).numpy()).max()
    numpy_ms = _time(keypoint_command, poses, config, args.calls)
    torch_ms = _time(student_torch.keypoint_command, tensors, config, args.calls)
    print(f"interface {config.interface}, {config.waypoints} waypoints: NumPy "
          f"{numpy_ms:.3f} ms, torch (baseline) {torch_ms:.3f} ms per call; ratio "
          f"{torch_ms / numpy_ms:.2f}x; largest difference {diff:.1e}")


if __name__ == "__main__":
    main()
