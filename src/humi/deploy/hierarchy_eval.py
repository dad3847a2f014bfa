"""``humi eval hierarchy``: the hierarchy over recorded episodes in simulation (the oracle
or the learned high level), and the paper's two interface ablations.

Every episode (a ``humi process`` motion file: the demonstrator's calibrated keypoints, the
gripper widths, the IK's robot motion for the start pose) runs through the deployment
pieces in lock step with simulated time: a high level publishes 5 Hz chunks (encoded, sent
and checked as protocol messages) to the low-level node (safety included), which runs the
student at 50 Hz on the plain-MuJoCo G1 with HuMI's grippers. The high level is the oracle
(the demonstrator's keypoints replayed) or, with ``--highlevel``, the trained policy on the
two wrist cameras rendered from that simulated robot (offscreen OpenGL: Mesa's EGL or
OSMesa on a CPU), its joint history sampled at 20 Hz from every 50 Hz state, exactly as
``humi deploy highlevel`` feeds it. Lock step means inference time does not delay the
chunk (it is reported, ``chunk_ms_mean``).

Per policy (its metadata says whether it tracks the blind keypoints relative within the
chunk or absolute in the world) and per chunk reference (``target``: the previous chunk's
scheduled target, the paper's; ``executed``: the robot's executed pose, the ablation):

* gripper TCP error against the demonstrator's keypoints (mean, p95, mm);
* chunk-boundary discontinuity of the commanded gripper trajectory: the jump at each chunk
  switch beyond the motion's own step (the change of the per-step displacement, mm),
  direction reversals (the step across the boundary against the motion just
  before it), and the peak jerk within 0.1 s of a boundary (third differences, m/s³);
* pelvis drift: the pelvis's horizontal distance from the demonstrator's at the end (mm);
* success: the robot ran from the resume to the end (``run_fraction``: the share of steps
  it ran), with no fall (:func:`fell`) and no safety hold;
* chunks published, and how closely the student tracked what they commanded (gripper TCP
  against the commanded trajectory, mean and p95 mm).

``blind_drift`` (m/s) makes the oracle's blind keypoints wander as an open-loop policy's do
(the paper saw the pelvis height drift over 5 cm): that is what separates relative from
absolute blind tracking, since the oracle itself never drifts.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from humi.deploy.config import TRACKER_INTERFACE
from humi.errors import ConfigError, InputError
from humi.geometry import quat_distance, quat_rotate
from humi.stats import mean_p95

if TYPE_CHECKING:
    from humi.deploy.highlevel_node import ChunkSource

FALL_HEIGHT_M = 0.25
FALL_TILT_RAD = 0.8
BOUNDARY_WINDOW_S = 0.1
MOVING_M_PER_STEP = 2e-4
"""Below this commanded speed (1 cm/s at 50 Hz) a boundary step is not a reversal."""


def fell(base_pos: np.ndarray, base_quat: np.ndarray, demo_pos: np.ndarray,
         demo_quat: np.ndarray) -> bool:
    """The pelvis more than 0.25 m above or below the demonstration's, or its up axis more
    than 0.8 rad from the demonstration's (mjlab's anchor termination thresholds)."""
    up, demo_up = quat_rotate(base_quat, [0.0, 0.0, 1.0]), quat_rotate(demo_quat, [0, 0, 1.0])
    tilt = np.arccos(np.clip(up @ demo_up, -1.0, 1.0))
    return bool(abs(base_pos[2] - demo_pos[2]) > FALL_HEIGHT_M or tilt > FALL_TILT_RAD)


def episode_files(path: Path) -> list[Path]:
    """Motion files of a ``humi process`` dataset (its ``motions/``), a directory, or one."""
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise InputError(f"{path}: no such motion directory or file")
    if (path / "motions").is_dir():
        path = path / "motions"
    files = sorted(path.glob("*.npz"))
    if not files:
        raise InputError(f"{path}: no motion files (pass humi process's dataset or its "
                        "motions/ directory)")
    return files


def boundary_metrics(targets: np.ndarray, chunk_ids: np.ndarray, dt: float) -> dict:
    """Discontinuity of a commanded ``(T, G, 3)`` trajectory at the steps where the chunk
    changes (``chunk_ids`` (T,))."""
    boundaries = [k for k in range(2, len(chunk_ids) - 1) if chunk_ids[k] != chunk_ids[k - 1]]
    jumps, reversals, checked = [], 0, 0
    jerk = np.linalg.norm(np.diff(targets, n=3, axis=0), axis=-1) / dt ** 3  # (T-3, G)
    window = max(1, round(BOUNDARY_WINDOW_S / dt))
    peak = []
    for k in boundaries:
        step = targets[k] - targets[k - 1]
        before = targets[k - 1] - targets[k - 2]
        jumps.append(np.linalg.norm(step - before, axis=-1))  # beyond the motion's own step
        for g in range(targets.shape[1]):
            if np.linalg.norm(before[g]) > MOVING_M_PER_STEP:
                checked += 1
                reversals += int(step[g] @ before[g] < 0)
        lo, hi = max(0, k - window - 3), min(len(jerk), k + window)
        if hi > lo:
            peak.append(jerk[lo:hi].max())
    j = np.concatenate(jumps) if jumps else np.zeros(1)
    return {"boundaries": len(boundaries), "boundary_jump_mean_mm": float(1000 * j.mean()),
            "boundary_jump_max_mm": float(1000 * j.max()),
            "direction_reversals": reversals, "boundaries_while_moving": checked,
            "boundary_peak_jerk_m_s3": float(np.max(peak)) if peak else 0.0}


def check_interfaces(policy, controller) -> None:
    """The high level must command the keypoints the low-level policy tracks."""
    keypoints = tuple(policy.action_config.keypoints)
    if keypoints != tuple(controller.config.keypoints):
        raise ConfigError(f"the high level commands {list(keypoints)}, the low-level policy "
                        f"tracks {list(controller.config.keypoints)}: train both on one "
                        "interface")


def policy_source(policy, sim, controller, reference: str = "target"):
    """The learned high level in lock step: :class:`~humi.deploy.highlevel_node.PolicySource`
    on the wrist cameras of the simulation that runs the robot, rendered in the training
    data's view (:class:`~humi.deploy.cameras.SimCameras`)."""
    from humi.deploy.cameras import SimCameras
    from humi.deploy.highlevel_node import PolicySource

    check_interfaces(policy, controller)
    return PolicySource(policy, SimCameras(sim, policy.image_view), controller.kinematics,
                        reference=reference)


class _Wire:
    """The high level's side of the link in lock step: numbered messages of one session,
    encoded and handed to the node as its link would hand them."""

    def __init__(self, node, session: int = 1) -> None:
        self.node, self.session, self.seq = node, session, 0

    def sync(self) -> None:
        from humi.deploy.protocol import SyncRequest, encode

        self.node.receive(encode(SyncRequest(0, 0.0, 0.0, session=self.session)), 0.0)

    def send(self, kind: type, t: float, *fields) -> None:
        from humi.deploy.protocol import encode

        self.seq += 1
        self.node.receive(encode(kind(self.seq, t, *fields, session=self.session)), t)


@dataclass
class _Measures:
    """What an episode records while the robot runs: gripper TCP errors against the
    demonstrator and against the command, and the commanded trajectory with its chunks."""

    grippers: list[int]
    """The grippers' places in the controller's keypoints."""
    demo_grippers: list[int]
    """...and in the demonstration's."""
    errors: list[np.ndarray] = field(default_factory=list)
    rot_errors: list[np.ndarray] = field(default_factory=list)
    tracking: list[np.ndarray] = field(default_factory=list)
    targets: list[np.ndarray] = field(default_factory=list)
    chunk_ids: list[int] = field(default_factory=list)
    chunk_ms: list[float] = field(default_factory=list)
    steps_run: int = 0

    def record(self, controller, node, state, t: float, demo_pos: np.ndarray,
               demo_quat: np.ndarray) -> None:
        g, d = self.grippers, self.demo_grippers
        self.steps_run += 1
        pos, quat = controller.kinematics.poses(state)
        self.errors.append(np.linalg.norm(pos[g] - demo_pos[d], axis=-1))
        self.rot_errors.append(quat_distance(quat[g], demo_quat[d]))
        commanded, _ = node.chunk.at(t)
        self.targets.append(commanded[0, g])
        self.tracking.append(np.linalg.norm(pos[g] - commanded[0, g], axis=-1))
        self.chunk_ids.append(id(node.chunk))

    def summary(self, steps: int, dt: float) -> dict:
        nan = np.full(1, np.nan)
        result = {"run_fraction": self.steps_run / steps,
                  "ee_errors_m": np.concatenate(self.errors) if self.errors else nan,
                  "ee_rot_errors_rad": np.concatenate(self.rot_errors) if self.rot_errors
                  else nan,
                  "chunks_published": len(self.chunk_ms),
                  "chunk_ms_mean": float(np.mean(self.chunk_ms)) if self.chunk_ms else None,
                  **mean_p95(np.concatenate(self.tracking) if self.tracking else np.zeros(0),
                             "command_tracking", "mm", 1000.0)}
        if len(self.targets) > 3:
            result.update(boundary_metrics(np.asarray(self.targets),
                                           np.asarray(self.chunk_ids), dt))
        return result


def run_episode(controller, sim, motion, reference: str = "target",
                max_seconds: float | None = None,
                blind_drift: tuple[float, float, float] = (0.0, 0.0, 0.0),
                chunk_hz: float = 5.0, keypoints_from: str = "targets",
                frame_sink: Callable[[np.ndarray | None], None] | None = None,
                source: ChunkSource | None = None) -> dict:
    """One episode through a high level and the low-level node, in lock step.

    ``source``: the chunks' source, fed every robot state as the high-level node feeds it
    (default: the oracle, the motion's keypoints replayed; :func:`policy_source` for the
    learned policy). ``keypoints_from`` (the oracle's): the demonstrator's ``targets`` (what
    a high-level policy predicts) or the motion's ``reference`` robot keypoints (training's
    command: the sim-to-sim check). ``frame_sink`` gets a rendered frame (or None without
    OpenGL) every control step. The episode starts in the motion's first pose; errors are
    measured against the demonstrator's keypoints.
    """
    from humi.deploy.backends import SimBackend
    from humi.deploy.highlevel_node import OracleSource
    from humi.deploy.lowlevel_node import LowLevelNode
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.deploy.protocol import ChunkMessage, Command, Heartbeat
    from humi.highlevel.actions import ActionConfig

    keypoints = controller.config.keypoints
    demo = Demonstration.from_motion(motion, tuple(dict.fromkeys((*keypoints, "pelvis"))),
                                     source=keypoints_from)
    if source is None:
        chunker = OracleChunker(demo, ActionConfig(keypoints=keypoints), reference=reference,
                                blind_drift=blind_drift)
        source = OracleSource(chunker, controller.kinematics)
    backend = SimBackend(sim, motion.joint_pos[0], motion.body_pos_w[0, 0],
                         motion.body_quat_w[0, 0])
    node = LowLevelNode(controller, backend)
    wire = _Wire(node)
    wire.sync()
    dt = sim.control_dt
    duration = demo.duration if max_seconds is None else min(demo.duration, max_seconds)
    every = max(1, round(1.0 / (chunk_hz * dt)))
    grippers = [i for i, k in enumerate(keypoints) if k.endswith("gripper")]
    measures = _Measures(grippers, [demo.keypoints.index(keypoints[i]) for i in grippers])
    pelvis = demo.keypoints.index("pelvis")
    fell_at, held_at = None, None
    for step in range(round(duration / dt)):
        t = step * dt
        state = backend.read(t)
        source.observe(state)
        wire.send(Heartbeat, t)
        if step % every == 0:
            started = time.perf_counter()
            chunk = source.chunk(t, state)
            measures.chunk_ms.append(1000 * (time.perf_counter() - started))
            wire.send(ChunkMessage, t, chunk)
        if step == 1:  # the node has a state, a chunk and a heartbeat: resume
            wire.send(Command, t, "resume")
        demo_pos, demo_quat, _ = demo.sample([t])
        if fell(state.base_pos, state.base_quat, demo_pos[0, pelvis], demo_quat[0, pelvis]):
            fell_at = t
            break
        if node.mode == "run":
            measures.record(controller, node, state, t, demo_pos[0], demo_quat[0])
        node.tick(t)
        if frame_sink is not None:
            frame_sink(sim.render())
        if node.mode == "hold" and held_at is None:
            held_at = t
    final = backend.read(duration)
    demo_end, _, _ = demo.sample([min(sim.time, demo.duration)])
    return {"seconds": duration,
            # Success: the robot ran (its resume was accepted) to the end, never fell, never
            # held; a high level whose chunks the node refuses has not succeeded.
            "success": fell_at is None and held_at is None and node.mode == "run",
            "mode_at_end": node.mode,
            "fell_at_s": fell_at, "hold_at_s": held_at, "hold_reason": node.reason or None,
            "pelvis_drift_mm": float(1000 * np.linalg.norm(
                final.base_pos[:2] - demo_end[0, pelvis, :2])),
            "rejected_messages": node.rejected,
            **measures.summary(max(1, round(duration / dt)), dt)}


def controllers(path: str | Path, tracker: str | None, interface: str,
                blind_modes: tuple[str, ...] = ("relative", "absolute")):
    """``(controller, sim)`` pairs to run for one policy file: the student with its
    simulated G1, or a released tracker once per blind mode (relative, then absolute: the
    ablation a student answers with two files), on the training scene."""
    from humi.deploy.sim import SimulatedG1

    if tracker is not None:
        from humi.deploy.tracker.controller import TrackerConfig, TrackerController
        from humi.deploy.tracker.twist2 import Twist2Policy

        policy = Twist2Policy(path)
        pairs = []
        for blind in blind_modes:
            with contextlib.redirect_stdout(sys.stderr):
                config = TrackerConfig(interface=interface, blind_mode=blind)
                controller = TrackerController(policy, config)
                pairs.append((controller, SimulatedG1.for_tracker(controller)))
        return pairs
    from humi.deploy.controller import LowLevelController
    from humi.deploy.onnx_policy import OnnxPolicy

    student = OnnxPolicy(path)
    meta = student.metadata
    with contextlib.redirect_stdout(sys.stderr):
        sim = SimulatedG1(meta["joint_names"], meta["joint_stiffness"], meta["joint_damping"])
    return [(LowLevelController(student), sim)]


def evaluate_hierarchy(policies: list[str | Path], episodes: str | Path,
                       references: tuple[str, ...] = ("target", "executed"),
                       max_seconds: float | None = None,
                       blind_drift: tuple[float, float, float] = (0.0, 0.0, -0.02),
                       highlevel: str | Path | None = None, device: str = "auto",
                       tracker: str | None = None, interface: str = TRACKER_INTERFACE
                       ) -> dict:
    """Every policy x reference over every episode; see the module docstring. With
    ``highlevel`` (a ``humi train highlevel`` checkpoint) the chunks come from that policy on
    the simulated wrist cameras (:func:`policy_source`) instead of the oracle. With
    ``tracker`` (``twist2``) each policy is that released tracker's file, run with relative
    and with absolute blind keypoints on chunks of ``interface``."""
    from tqdm import tqdm

    from humi.datasets import Motion

    files = episode_files(Path(episodes))
    motions = [(f.stem, Motion.load(f)) for f in files]
    learned = None
    if highlevel is not None:
        from humi.highlevel.inference import Policy

        learned = Policy.load(highlevel, device=device)
    runs = []
    for path, (controller, sim) in ((p, pair) for p in policies
                                    for pair in controllers(p, tracker, interface)):
        if learned is not None:
            check_interfaces(learned, controller)
            sim.wrist_images(learned.image_view.size, learned.image_view.fov_deg)  # GL?
        for reference in references:
            per_episode = []
            for name, motion in tqdm(motions, desc=f"{Path(path).name} {reference}",
                                     unit="episode", disable=not sys.stderr.isatty()):
                source = (None if learned is None
                          else policy_source(learned, sim, controller, reference))
                r = run_episode(controller, sim, motion, reference, max_seconds, blind_drift,
                                source=source)
                per_episode.append({"episode": name, **r})
            runs.append(_summary(per_episode, str(path), controller.config.blind_mode,
                                 reference, highlevel))
    return {"episodes": len(motions), "lowlevel": tracker or "student",
            "highlevel": "oracle" if highlevel is None
            else str(highlevel), "blind_drift_m_s": list(blind_drift) if highlevel is None
            else None, "runs": runs}


def _summary(per_episode: list[dict], policy: str, blind: str, reference: str,
             highlevel: str | Path | None) -> dict:
    """One policy and reference over every episode: the episodes' results (their error
    arrays pooled into the TCP figures) and their means and sums."""
    for r in per_episode:
        r.pop("ee_rot_errors_rad")
    errors = np.concatenate([r.pop("ee_errors_m") for r in per_episode])
    errors = errors[np.isfinite(errors)]
    summary = {"policy": policy, "blind": blind, "reference": reference,
               "highlevel": "oracle" if highlevel is None else str(highlevel),
               "chunks_published": int(sum(r["chunks_published"] for r in per_episode)),
               "success_rate": float(np.mean([r["success"] for r in per_episode])),
               "falls": int(sum(r["fell_at_s"] is not None for r in per_episode)),
               "run_fraction": float(np.mean([r["run_fraction"] for r in per_episode])),
               **mean_p95(errors, "ee_position", "mm", 1000.0),
               "pelvis_drift_mm": float(np.mean([r["pelvis_drift_mm"] for r in per_episode]))}
    for key in ("boundary_jump_mean_mm", "boundary_jump_max_mm", "boundary_peak_jerk_m_s3"):
        values = [r[key] for r in per_episode if key in r]
        summary[key] = float(np.mean(values)) if values else None
    for key in ("direction_reversals", "boundaries_while_moving"):
        summary[key] = int(sum(r.get(key, 0) for r in per_episode))
    tracked = [r["command_tracking_mean_mm"] for r in per_episode
               if r["command_tracking_mean_mm"] is not None]
    summary["command_tracking_mean_mm"] = float(np.mean(tracked)) if tracked else None
    summary["episodes"] = per_episode
    return summary
