"""``humi eval sim2sim``: the exported student on plain MuJoCo (CPU), fed as on the robot.

The low level is the exported student, or with ``tracker`` a released whole-body tracker
(:mod:`humi.deploy.tracker`, absolute blind keypoints on all five) on the training scene.
For every motion: the simulated G1 (:class:`humi.deploy.sim.SimulatedG1`, 200 Hz physics,
the policy's PD gains) starts in the motion's first pose; every 0.2 s the oracle high level
(:class:`humi.deploy.oracle.OracleChunker`) publishes a chunk of the motion's keypoints
referenced to the previous chunk's target; every 0.02 s the deployment controller
(:class:`humi.deploy.controller.LowLevelController`) builds the student's observation from
the simulated sensors and that chunk and sends joint targets.

Reported per run: the gripper TCP position error against the demonstration at the same
instant (mean and p95, mm), the rotation error (deg), the pelvis's horizontal drift at the
end (mm), and success: the motion played to its end without a fall
(:func:`humi.deploy.hierarchy_eval.fell`: mjlab's anchor termination thresholds) or a hold.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from humi.deploy.config import TRACKER_INTERFACE, Sim2SimConfig
from humi.errors import InputError
from humi.stats import mean_p95


def evaluate_sim2sim(config: Sim2SimConfig) -> dict:
    """Run the policy over every motion; returns the figures (see the module docstring)."""
    from tqdm import tqdm

    from humi.datasets import Motion
    from humi.datasets.motion import check_joint_order
    from humi.deploy.hierarchy_eval import controllers, episode_files, run_episode

    policy_path, video, reference = config.policy, config.video, config.reference
    [(controller, sim)] = controllers(policy_path, config.tracker, TRACKER_INTERFACE,
                                      ("absolute",))
    if abs(sim.control_dt - controller.control_dt) > 1e-9:
        raise InputError(f"the simulator steps control at {sim.control_dt} s, the policy at "
                        f"{controller.control_dt} s")
    writer = _VideoWriter(Path(video), round(1 / sim.control_dt)) if video else None
    per_motion, pos_err, rot_err = [], [], []
    for path in tqdm(episode_files(Path(config.motions)), desc="sim2sim", unit="motion",
                     disable=not sys.stderr.isatty()):
        name, motion = path.stem, Motion.load(path)
        check_joint_order(motion, tuple(controller.joint_names), path)
        r = run_episode(controller, sim, motion, reference, config.max_seconds,
                        chunk_hz=config.chunk_hz,
                        keypoints_from="reference",
                        frame_sink=writer.add if writer is not None else None)
        e, q = r["ee_errors_m"], r["ee_rot_errors_rad"]
        pos_err.append(e[np.isfinite(e)])
        rot_err.append(q[np.isfinite(q)])
        per_motion.append({
            "motion": name, "seconds": r["seconds"], "success": r["success"],
            "fell_at_s": r["fell_at_s"], "hold_at_s": r["hold_at_s"],
            "ee_position_mean_mm": float(1000 * e.mean()) if np.isfinite(e).any() else None,
            "pelvis_drift_mm": r["pelvis_drift_mm"]})
    if writer is not None:
        writer.close()
    pe = np.concatenate(pos_err) if pos_err else np.zeros(0)
    re = np.degrees(np.concatenate(rot_err)) if rot_err else np.zeros(0)
    return {"policy": str(policy_path), "lowlevel": config.tracker or "student",
            "interface": controller.config.interface,
            "reference": reference, "motions": len(per_motion),
            "success_rate": float(np.mean([m["success"] for m in per_motion])),
            **mean_p95(pe, "ee_position", "mm", 1000.0), **mean_p95(re, "ee_rotation", "deg"),
            "per_motion": per_motion,
            "video": str(video) if writer is not None and writer.frames else None}


class _VideoWriter:
    """H.264 through PyAV; frames that could not be rendered (no GL) are skipped."""

    def __init__(self, path: Path, fps: int) -> None:
        self.path, self.fps, self.frames = path, fps, 0
        self._container = self._stream = None

    def add(self, frame: np.ndarray | None) -> None:
        if frame is None:
            return
        import av

        if self._container is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._container = av.open(str(self.path), "w")
            self._stream = self._container.add_stream("libx264", rate=self.fps)
            self._stream.height, self._stream.width = frame.shape[:2]
            self._stream.pix_fmt = "yuv420p"
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._container is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
