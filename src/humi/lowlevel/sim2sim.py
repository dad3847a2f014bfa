"""``humi eval sim2sim``: the exported student on plain MuJoCo (CPU), fed as on the robot.

For every motion: the simulated G1 (:class:`humi.deploy.sim.SimulatedG1`, 200 Hz physics,
the policy's PD gains) starts in the motion's first pose; every 0.2 s the oracle high level
(:class:`humi.deploy.oracle.OracleChunker`) publishes a chunk of the motion's keypoints
referenced to the previous chunk's target; every 0.02 s the deployment controller
(:class:`humi.deploy.controller.LowLevelController`) builds the student's observation from
the simulated sensors and that chunk and sends joint targets.

Reported per run: the gripper TCP position error against the demonstration at the same
instant (mean and p95, mm), the rotation error (deg), the pelvis's horizontal drift at the
end (mm), and success: the motion played to its end without a fall
(:func:`humi.deploy.evaluate.fell`: mjlab's anchor termination thresholds).
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import numpy as np

from humi.errors import HumiError


def _motions(path: Path):
    from humi.datasets import Motion, MotionLibrary

    if path.is_dir():
        library = MotionLibrary(path)
        return list(zip(library.names, library.motions, strict=True))
    if path.is_file():
        return [(path.stem, Motion.load(path))]
    raise HumiError(f"{path}: no such motion directory or file")


def evaluate_sim2sim(policy_path: str | Path, motions: str | Path, max_seconds: float | None = None,
                     video: str | Path | None = None, chunk_hz: float = 5.0,
                     reference: str = "target") -> dict:
    """Run the policy over every motion; returns the figures (see the module docstring)."""
    from tqdm import tqdm

    from humi.deploy.controller import LowLevelController
    from humi.deploy.evaluate import fell
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.deploy.policy import OnnxPolicy
    from humi.deploy.sim import SimulatedG1
    from humi.geometry import quat_distance
    from humi.highlevel.actions import ActionConfig

    policy = OnnxPolicy(policy_path)
    meta = policy.metadata
    controller = LowLevelController(policy)
    with contextlib.redirect_stdout(sys.stderr):
        sim = SimulatedG1(meta["joint_names"], meta["joint_stiffness"], meta["joint_damping"])
    if abs(sim.control_dt - controller.control_dt) > 1e-9:
        raise HumiError(f"the simulator steps control at {sim.control_dt} s, the policy at "
                        f"{controller.control_dt} s")
    keypoints = controller.config.keypoints
    grippers = [i for i, k in enumerate(keypoints) if k.endswith("gripper")]
    writer = _VideoWriter(Path(video), round(1 / sim.control_dt)) if video else None
    per_motion, pos_err, rot_err = [], [], []
    for name, motion in _motions(Path(motions)):
        demo = Demonstration.from_motion(motion, tuple(dict.fromkeys(
            (*keypoints, "pelvis"))))
        oracle = OracleChunker(demo, ActionConfig(keypoints=keypoints), reference=reference)
        sim.reset(motion.joint_pos[0], motion.body_pos_w[0, 0], motion.body_quat_w[0, 0],
                  motion.joint_vel[0])
        controller.reset()
        duration = demo.duration if max_seconds is None else min(demo.duration, max_seconds)
        steps = round(duration / sim.control_dt)
        every = max(1, round(1.0 / (chunk_hz * sim.control_dt)))
        fell_at, chunk, errors = None, None, []
        for step in tqdm(range(steps), desc=name, unit="step", leave=False,
                         disable=not sys.stderr.isatty()):
            t = step * sim.control_dt
            state = sim.state(time=t)
            kp_pos, kp_quat = controller.keypoint_poses(state)
            if step % every == 0:
                chunk = oracle.chunk(t, kp_pos, kp_quat)
            demo_pos, demo_quat, _ = demo.sample([t])
            d_pelvis = demo.keypoints.index("pelvis")
            if fell(state.base_pos, state.base_quat, demo_pos[0, d_pelvis],
                    demo_quat[0, d_pelvis]):
                fell_at = t
                break
            for g in grippers:
                d = demo.keypoints.index(keypoints[g])
                errors.append((np.linalg.norm(kp_pos[g] - demo_pos[0, d]),
                               quat_distance(kp_quat[g], demo_quat[0, d])))
            out = controller.step(state, chunk)
            sim.step(out.joint_targets)
            if writer is not None:
                writer.add(sim.render())
        e = np.array(errors).reshape(-1, 2)
        pos_err.append(e[:, 0])
        rot_err.append(e[:, 1])
        final = sim.state()
        demo_end, _, _ = demo.sample([min(sim.time, demo.duration)])
        drift = np.linalg.norm(final.base_pos[:2] - demo_end[0, demo.keypoints.index(
            "pelvis"), :2])
        per_motion.append({
            "motion": name, "seconds": duration, "success": fell_at is None,
            "fell_at_s": fell_at,
            "ee_position_mean_mm": float(1000 * e[:, 0].mean()) if len(e) else None,
            "pelvis_drift_mm": float(1000 * drift)})
    if writer is not None:
        writer.close()
    pe = np.concatenate(pos_err) if pos_err else np.zeros(0)
    re = np.degrees(np.concatenate(rot_err)) if rot_err else np.zeros(0)
    if len(pe) == 0:
        pe = re = np.full(1, np.nan)
    return {"policy": str(policy_path), "interface": controller.config.interface,
            "reference": reference, "motions": len(per_motion),
            "success_rate": float(np.mean([m["success"] for m in per_motion])),
            "ee_position_mean_mm": float(1000 * np.mean(pe)),
            "ee_position_p95_mm": float(1000 * np.percentile(pe, 95)),
            "ee_rotation_mean_deg": float(np.mean(re)),
            "ee_rotation_p95_deg": float(np.percentile(re, 95)),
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
