"""TWIST2's released tracker as humi's low level: its control step's cost, and how it tracks
motions in humi's simulated G1 and in TWIST2's own MuJoCo model.

1. **Speed.** One control step of ``humi deploy lowlevel --tracker twist2`` (the streaming IK
   of the chunk, TWIST2's observation, the ONNX policy), p50 and p99 over the bundled sample's
   oracle chunks, split into its parts, beside the same step of humi's student (the baseline
   of this machine's loop: ``--student FILE``, or a smoke-trained one). The goal: p99 < 5 ms.
2. **Both simulators** (with ``--their-model``, TWIST2's ``g1_sim2sim_29dof.xml``): every
   motion's own reference (their motion library's rule, :class:`MotionFrames`) through the
   tracker at 50 Hz in humi's ``SimulatedG1`` (200 Hz physics, position actuators with
   mjlab's armature, HuMI's grippers and GoPros) and in their model (1 kHz, PD in torque, no
   grippers): falls, joint error and gripper-TCP error side by side. Falls are counted, not
   hidden; the errors are over the time before a fall.
3. **The baseline for humi's own controller**: the same figures in humi's simulator are
   TWIST2's end-effector error on these motions (the paper reports 4-6 cm for released
   trackers); ``bench/gpu_student.sh`` prints humi's student beside them.

    python bench/tracker.py [--motions DIR_OR_FILE ...] [--their-model XML] [--json OUT]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
TWIST2 = REPO.parent / "shared" / "peers" / "twist2"
RELEASE = TWIST2 / "assets" / "ckpts" / "twist2_1017_20k.onnx"
THEIR_MODEL = TWIST2 / "assets" / "g1" / "g1_sim2sim_29dof.xml"
SAMPLE_MOTIONS = REPO / "demo_out" / "dataset" / "motions"
FALL_Z_M = 0.25
"""A fall: the pelvis this far from the reference's height (mjlab's anchor threshold)."""


def _percentiles(seconds: list[float]) -> dict:
    ms = 1e3 * np.asarray(seconds)
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "mean_ms": float(ms.mean())}


def step_cost(controller, sim, motion, steps: int) -> dict:
    """The tracker's control step on the oracle's chunks of ``motion``, timed whole and by
    part (the reference with its IK, observation and policy together; the policy alone)."""
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.highlevel.actions import ActionConfig

    keypoints = controller.config.keypoints
    chunker = OracleChunker(Demonstration.from_motion(motion, keypoints),
                            ActionConfig(keypoints=keypoints))
    sim.reset(motion.joint_pos[0], motion.body_pos_w[0, 0], motion.body_quat_w[0, 0])
    controller.reset()
    whole, reference, policy = [], [], []
    chunk = None
    for k in range(steps):
        state = sim.state(k * sim.control_dt)
        if k % 10 == 0:
            chunk = chunker.chunk(state.time, *controller.keypoint_poses(state))
        t0 = time.perf_counter()
        ref = controller.chunk_reference(state, chunk)
        t1 = time.perf_counter()
        out = controller._run(state, ref)
        t2 = time.perf_counter()
        controller.policy(out.observation)
        t3 = time.perf_counter()
        whole.append(t2 - t0)
        reference.append(t1 - t0)
        policy.append(t3 - t2)
        sim.step(out.joint_targets)
    return {"step": _percentiles(whole), "reference_and_ik": _percentiles(reference),
            "policy": _percentiles(policy)}


def student_cost(path: Path, motion, steps: int) -> dict:
    """The student's control step (observation and ONNX) on the same chunks: the baseline."""
    from humi.deploy.controller import LowLevelController
    from humi.deploy.onnx_policy import OnnxPolicy
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.deploy.sim import SimulatedG1
    from humi.highlevel.actions import ActionConfig

    policy = OnnxPolicy(path)
    controller = LowLevelController(policy)
    sim = SimulatedG1.from_policy(policy.metadata)
    keypoints = controller.config.keypoints
    chunker = OracleChunker(Demonstration.from_motion(motion, keypoints),
                            ActionConfig(keypoints=keypoints))
    sim.reset(motion.joint_pos[0], motion.body_pos_w[0, 0], motion.body_quat_w[0, 0])
    times, chunk = [], None
    for k in range(steps):
        state = sim.state(k * sim.control_dt)
        if k % 10 == 0:
            chunk = chunker.chunk(state.time, *controller.keypoint_poses(state))
        t0 = time.perf_counter()
        out = controller.step(state, chunk)
        times.append(time.perf_counter() - t0)
        sim.step(out.joint_targets)
    return _percentiles(times)


def track(controller, sim, motion, seconds: float | None) -> dict:
    """``motion``'s own reference through the tracker in ``sim`` (either simulator): whether
    it fell, and the joint and gripper-TCP errors before that: in the world (what a keypoint
    target asks for) and in the pelvis's frame (the body's shape, without the root's drift:
    a velocity tracker's position drifts by design)."""
    from humi.deploy.controller import KeypointKinematics, RobotState
    from humi.deploy.tracker.twist2 import MotionFrames
    from humi.geometry import quat_conjugate, quat_rotate

    frames = MotionFrames.from_motion(motion)
    grippers = KeypointKinematics(("left_gripper", "right_gripper"))
    sim.reset(motion.joint_pos[0], motion.body_pos_w[0, 0], motion.body_quat_w[0, 0])
    sim.set_gains(controller.stiffness, controller.damping)
    controller.reset()
    n = int(min(frames.length, seconds or frames.length) / controller.control_dt)
    joint_err, tcp_err, local_err, fell_at = [], [], [], None
    for k in range(n):
        t = k * controller.control_dt
        state = sim.state(t)
        i = min(round(t * motion.fps), motion.num_frames - 1)
        if abs(state.base_pos[2] - motion.body_pos_w[i, 0, 2]) > FALL_Z_M:
            fell_at = t
            break
        ref_state = RobotState(t, motion.joint_pos[i], np.zeros(29), np.zeros(3), np.zeros(3),
                               motion.body_pos_w[i, 0], motion.body_quat_w[i, 0])
        joint_err.append(np.abs(state.joint_pos - motion.joint_pos[i]).mean())
        mine, wanted = grippers.poses(state)[0], grippers.poses(ref_state)[0]
        tcp_err.append(np.linalg.norm(mine - wanted, axis=-1))
        local_err.append(np.linalg.norm(
            quat_rotate(quat_conjugate(state.base_quat), mine - state.base_pos)
            - quat_rotate(quat_conjugate(ref_state.base_quat), wanted - ref_state.base_pos),
            axis=-1))
        ref = frames.reference(t + controller.spec.reference_lead_steps * controller.control_dt)
        ref[6 + controller.gripper_index] = 0.0  # the grippers closed
        out = controller._run(state, ref)
        sim.step(out.joint_targets)
    tcp = np.concatenate(tcp_err) if tcp_err else np.full(1, np.nan)
    local = np.concatenate(local_err) if local_err else np.full(1, np.nan)
    return {"seconds": n * controller.control_dt, "fell_at_s": fell_at,
            "joint_error_mean_rad": float(np.mean(joint_err)) if joint_err else None,
            "tcp_error_mean_mm": float(1000 * np.nanmean(tcp)),
            "tcp_error_p95_mm": float(1000 * np.nanpercentile(tcp, 95)),
            "tcp_in_pelvis_error_mean_mm": float(1000 * np.nanmean(local)),
            "tcp_in_pelvis_error_p95_mm": float(1000 * np.nanpercentile(local, 95))}


def _motions(paths: list[Path]):
    from humi.datasets import Motion

    files = []
    for p in paths:
        files += sorted(p.glob("*.npz")) if p.is_dir() else [p]
    if not files:
        raise SystemExit(f"no motion files in {[str(p) for p in paths]} (run make demo, or "
                         "pass --motions)")
    return [(f.stem, Motion.load(f)) for f in files]


def _smoke_student(root: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).parent))
    from deploy_latency import smoke_policy

    return smoke_policy(root)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", type=Path, default=RELEASE, help="TWIST2's released ONNX")
    p.add_argument("--motions", type=Path, nargs="+", default=[SAMPLE_MOTIONS],
                   help="motion files or folders (default: make demo's processed sample)")
    p.add_argument("--their-model", type=Path, default=THEIR_MODEL,
                   help="TWIST2's G1 MJCF, for the side-by-side (missing: humi's only)")
    p.add_argument("--steps", type=int, default=300, help="control steps to time")
    p.add_argument("--seconds", type=float, default=None, help="at most this of each motion")
    p.add_argument("--student", type=Path, default=None,
                   help="a humi student's ONNX to time beside it (default: a smoke-trained one)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args()
    if not args.policy.is_file():
        raise SystemExit(f"{args.policy}: TWIST2's release is missing (../shared/peers/twist2)")

    from humi.deploy.sim import SimulatedG1
    from humi.deploy.tracker.controller import TrackerController
    from humi.deploy.tracker.torque_g1 import TorqueG1
    from humi.deploy.tracker.twist2 import Twist2Policy

    with contextlib.redirect_stdout(sys.stderr):
        controller = TrackerController(Twist2Policy(args.policy))
        ours = SimulatedG1.for_tracker(controller)
    motions = _motions(args.motions)
    result: dict = {"policy": str(args.policy)}
    cost = step_cost(controller, ours, motions[0][1], args.steps)
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(sys.stderr):
        student = args.student or _smoke_student(Path(tmp))
        cost["student_step"] = student_cost(student, motions[0][1], args.steps)
    result["speed"] = cost
    s, b = cost["step"], cost["student_step"]
    print(f"tracker step: p50 {s['p50_ms']:.2f} ms, p99 {s['p99_ms']:.2f} ms (goal < 5 ms); "
          f"reference+IK p50 {cost['reference_and_ik']['p50_ms']:.2f} ms, policy p50 "
          f"{cost['policy']['p50_ms']:.2f} ms")
    print(f"student step (baseline): p50 {b['p50_ms']:.2f} ms, p99 {b['p99_ms']:.2f} ms; "
          f"ratio tracker/student p99 {s['p99_ms'] / b['p99_ms']:.2f}")
    theirs = None
    if args.their_model.is_file():
        theirs = TorqueG1(args.their_model, controller.joint_names, controller.torque_limits)
    rows = []
    print(f"\n{'motion':<38} {'sim':<6} {'fell at':>8} {'joint rad':>10} {'TCP mm':>7} "
          f"{'p95':>6} {'in pelvis':>10} {'p95':>6}")
    for name, motion in motions:
        for label, sim in (("humi", ours), ("twist2", theirs)):
            if sim is None:
                continue
            r = {"motion": name, "sim": label, **track(controller, sim, motion, args.seconds)}
            rows.append(r)
            fell = "-" if r["fell_at_s"] is None else f"{r['fell_at_s']:.2f} s"
            joint = r["joint_error_mean_rad"]
            print(f"{name:<38} {label:<6} {fell:>8} "
                  f"{'-' if joint is None else f'{joint:.3f}':>10} "
                  f"{r['tcp_error_mean_mm']:>7.0f} {r['tcp_error_p95_mm']:>6.0f} "
                  f"{r['tcp_in_pelvis_error_mean_mm']:>10.0f} "
                  f"{r['tcp_in_pelvis_error_p95_mm']:>6.0f}")
    result["tracking"] = rows
    for label in ("humi", "twist2"):
        mine = [r for r in rows if r["sim"] == label]
        if mine:
            falls = sum(r["fell_at_s"] is not None for r in mine)
            tcp = np.nanmean([r["tcp_error_mean_mm"] for r in mine])
            local = np.nanmean([r["tcp_in_pelvis_error_mean_mm"] for r in mine])
            print(f"{label}: {falls} fall(s) in {len(mine)} motions; TCP error mean "
                  f"{tcp:.0f} mm in the world, {local:.0f} mm in the pelvis frame")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
