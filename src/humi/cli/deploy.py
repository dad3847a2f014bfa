"""``humi deploy lowlevel``, ``humi deploy highlevel`` and ``humi eval hierarchy``."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import add_force, output_dir, output_file
from humi.deploy.config import (
    TRACKER_INTERFACE,
    HierarchyEvalConfig,
    HighLevelNodeConfig,
    LowLevelNodeConfig,
    RobotCalibrationConfig,
    SafetyConfig,
)
from humi.errors import ConfigError, InputError, MissingDependencyError
from humi.stats import figure


def add_commands(sub: argparse._SubParsersAction) -> None:
    deploy = sub.add_parser("deploy", help="run the 5 Hz / 50 Hz hierarchy (highlevel, "
                            "lowlevel)")
    deploy_sub = deploy.add_subparsers(dest="deploy_command", metavar="NODE")

    p = deploy_sub.add_parser(
        "lowlevel",
        help="the robot's 50 Hz controller: ONNX student (or --tracker twist2), safety hold, "
        "sim or real G1",
        description="Listens on tcp://ADDRESS:PORT (chunks, heartbeats, commands, clock "
        "requests; 127.0.0.1 unless --bind) and publishes the robot state on PORT+1; with "
        "--keys both are CURVE-encrypted and only the listed workstation keys may connect "
        "(binding another address without keys is refused unless --insecure). Each 20 ms: "
        "check the messages (malformed "
        "or out-of-order ones are logged and dropped), read the robot, check safety, run the "
        "student on the latest chunk, send joint targets with the policy's PD gains. Starts "
        "waiting; runs after a resume command with a fresh chunk and heartbeat; a lost "
        "heartbeat (0.2 s), a stale chunk (1 s), a joint-limit excursion or a non-finite "
        "action holds it (logged with the reason) until the next resume. With --tracker "
        "twist2 the controller is TWIST2's released whole-body tracker (--policy: its ONNX "
        "release): each chunk becomes a whole-body reference through the streaming IK, and the "
        "tracker stands the robot by itself while waiting and in every hold.",
    )
    add_config_arguments(p, LowLevelNodeConfig, skip=("safety",),
                         metavars={"port": "PORT", "bind": "ADDRESS", "keys": "DIR",
                                   "start": "MOTION", "duration": "SECONDS", "log": "JSONL",
                                   "network_interface": "IFACE", "pelvis_tracker": "SERIAL",
                                   "robot_calibration": "FILE",
                                   "sim_tracker": "X,Y,Z,R,P,Y", "sim_tracker_floor": "Z"})
    add_config_arguments(p.add_argument_group("safety (when the node holds the robot)"),
                         SafetyConfig,
                         metavars={"heartbeat_timeout_s": "S", "max_chunk_age_s": "S",
                                   "joint_limit_margin": "RAD", "hold_damping_scale": "X",
                                   "hold_blend_s": "S", "max_chunk_lead_s": "S",
                                   "max_target_distance_m": "M",
                                   "max_target_speed_mps": "M_PER_S"})
    add_force(p)
    p.set_defaults(func=_run_lowlevel)

    p = deploy_sub.add_parser(
        "highlevel",
        help="the workstation's 5 Hz policy node (or the oracle replaying a demonstration)",
        description="Synchronises its clock with the robot, then sends heartbeats at 20 Hz "
        "and a chunk every 0.2 s, referenced to the previous chunk's target: from the "
        "trained policy on the two cameras (--checkpoint), or, in oracle mode (--oracle), "
        "from a recorded demonstration's keypoints, so the hierarchy runs without a vision "
        "policy. Sends resume with its first chunk.",
    )
    add_config_arguments(p, HighLevelNodeConfig, skip=("checkpoint", "oracle"),
                         metavars={"robot": "ENDPOINT", "cameras": "LEFT,RIGHT|sim",
                                   "rate": "HZ", "duration": "SECONDS", "log": "JSONL",
                                   "keys": "DIR"})
    source = p.add_mutually_exclusive_group(required=True)
    add_config_arguments(source, HighLevelNodeConfig, only=("checkpoint", "oracle"),
                         metavars={"oracle": "MOTION"})
    add_force(p)
    p.set_defaults(func=_run_highlevel)

    k = deploy_sub.add_parser(
        "keys", help="write the robot's and the workstation's CURVE key pairs",
        description="Writes robot.key(_secret), workstation.key(_secret) and allowed/"
        "workstation.key into DIR (pyzmq's certificate format). The robot needs "
        "robot.key_secret and allowed/; the workstation needs workstation.key_secret and "
        "robot.key. Never overwrites keys: rotate by writing a new folder.")
    k.add_argument("--out", type=Path, required=True, metavar="DIR")
    k.set_defaults(func=_run_keys)


def add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "hierarchy",
        help="the hierarchy (oracle or learned high level) over recorded episodes in "
        "simulation, with the ablations",
        description="Each episode's demonstrator keypoints replayed as 5 Hz chunks (or, with "
        "--highlevel, the trained policy's chunks from the simulated wrist cameras; needs "
        "offscreen OpenGL, e.g. Mesa's EGL) to the "
        "low-level node (safety included) on the plain-MuJoCo G1, in lock step. For each "
        "policy (its metadata says relative or absolute blind keypoints) and each chunk "
        "reference (target: the previous chunk's schedule; executed: the robot's pose): "
        "gripper TCP error, chunk-boundary jump, direction reversals and peak jerk, pelvis "
        "drift, success. --blind-drift makes the oracle's blind keypoints wander as an "
        "open-loop policy's do.",
    )
    add_config_arguments(p, HierarchyEvalConfig,
                         metavars={"episodes": "DIR", "highlevel": "CHECKPOINT",
                                   "max_seconds": "S", "blind_drift": "M_PER_S"})
    p.set_defaults(func=_run_eval)


def _controller(policy_path: Path, tracker: str | None = None,
                interface: str = TRACKER_INTERFACE):
    """The policy file and the controller the node runs: a humi student, or with
    ``tracker`` a released tracker (:mod:`humi.deploy.tracker`) on chunks of ``interface``."""
    if tracker is not None:
        from humi.deploy.tracker.controller import TrackerConfig, TrackerController
        from humi.deploy.tracker.twist2 import Twist2Policy

        policy = Twist2Policy(policy_path)
        if policy.release is None:
            print(f"humi: WARNING: {policy_path} is not a TWIST2 release humi knows (digest "
                  f"{policy.digest}); it has TWIST2's shapes and runs as TWIST2",
                  file=sys.stderr)
        with contextlib.redirect_stdout(sys.stderr):
            controller = TrackerController(policy, TrackerConfig(interface=interface))
        return policy, controller
    from humi.deploy.controller import LowLevelController
    from humi.deploy.onnx_policy import OnnxPolicy

    policy = OnnxPolicy(policy_path)
    return policy, LowLevelController(policy)


def _simulated_g1(policy, controller):
    """The simulated G1 the controller drives: an exported student's own robot model, or for
    a tracker the training scene (HuMI's grippers and GoPros) with its gains and torque
    limits."""
    from humi.deploy.sim import SimulatedG1

    with contextlib.redirect_stdout(sys.stderr):
        if hasattr(controller, "torque_limits"):
            return SimulatedG1.for_tracker(controller)
        return SimulatedG1.from_policy(policy.metadata)


def _run_lowlevel(args: argparse.Namespace) -> int:
    from humi.deploy.links import EventLog
    from humi.deploy.lowlevel_node import LowLevelNode

    config = config_from_args(LowLevelNodeConfig, args,
                              safety=config_from_args(SafetyConfig, args))
    if config.log is not None:
        output_file(config.log, config.policy, force=args.force)
    policy, controller = _controller(config.policy, config.tracker, config.interface)
    backend = (_sim_backend(config, _simulated_g1(policy, controller),
                            controller.default_joint_pos)
               if config.backend == "sim" else _unitree_backend(config, controller.joint_names))
    log = EventLog(config.log)
    link, keys = _robot_link(config, log)
    node = LowLevelNode(controller, backend, link, config.safety, log)
    if config.realtime:
        _switch_to_realtime()
    _announce(config, keys)
    stop = _stop_on_signals()  # never interrupt a tick half-way
    rate = 1.0 / controller.control_dt
    try:
        stats = node.run(config.duration, rate=rate, stop=stop.is_set, spin=not config.no_spin)
    finally:
        link.close()
        log.close()
        backend.close()
    # "running": the periods in which the student ran (the stand hold runs it too).
    summary = {"mode": node.mode, "reason": node.reason, "rejected": node.rejected,
               "policy": str(config.policy), "tracker": config.tracker,
               **stats.posture(), "all": stats.summary(rate),
               "running": stats.summary(rate, ("run", "hold-stand")),
               **(backend.link_stats() if hasattr(backend, "link_stats") else {})}
    if config.json:
        print(json.dumps(summary))
        return 0
    timing = summary["all"]
    print(f"humi deploy lowlevel: {timing.get('periods', 0)} periods, jitter p99 "
          f"{figure(timing.get('jitter_p99_ms'))} ms; mode at the end {node.mode}"
          + (f" ({node.reason})" if node.reason else "") + f"; {node.rejected} message(s) "
          "rejected")
    if summary["pelvis_min_m"] is not None:
        print(f"  pelvis lowest {summary['pelvis_min_m']:.3f} m, last "
              f"{summary['pelvis_last_m']:.3f} m: "
              + ("FELL" if summary["fell"] else "no fall"))
    if "lowstate_age_p99_ms" in summary:
        print(f"  rt/lowstate age at each tick: median {summary['lowstate_age_p50_ms']:.1f} "
              f"ms, p99 {summary['lowstate_age_p99_ms']:.1f} ms, max "
              f"{summary['lowstate_age_max_ms']:.1f} ms; {summary['lowcmd_sent']} rt/lowcmd "
              "sent")
    return 0


def _sim_backend(config: LowLevelNodeConfig, sim, default_joint_pos):
    """``sim`` (:func:`_simulated_g1`) in --start's first pose or the default stance; with
    --sim-tracker, localised through a simulated pelvis tracker."""
    import numpy as np

    from humi.datasets import Motion
    from humi.deploy.backends import SimBackend, SimTracker
    from humi.deploy.localisation import PelvisMount

    if (config.sim_tracker is None) != (config.robot_calibration is None):
        raise ConfigError("--sim-tracker needs --robot-calibration (write one with humi "
                        "calibrate robot --backend sim --sim-tracker ...)"
                        if config.sim_tracker is not None else
                        "--robot-calibration with --backend sim needs --sim-tracker (the "
                        "simulator's own pelvis pose needs no calibration)")
    if config.start is not None:
        m = Motion.load(config.start)
        pose = (m.joint_pos[0], m.body_pos_w[0, 0], m.body_quat_w[0, 0])
    else:
        pose = (default_joint_pos, np.array([0.0, 0.0, 0.8]), np.array([1.0, 0.0, 0.0, 0.0]))
    tracker = localiser = None
    if config.sim_tracker is not None:
        mount = PelvisMount.parse(config.sim_tracker)
        tracker = SimTracker(sim, np.array(mount.pos), np.array(mount.quat),
                             floor_z=config.sim_tracker_floor)
        localiser = _localiser(config.robot_calibration)
    return SimBackend(sim, *pose, tracker=tracker, localiser=localiser)


def _unitree_backend(config: LowLevelNodeConfig, joint_names: list[str]):
    """The G1 over DDS (humi.deploy.unitree), localised by the pelvis tracker; or Unitree's
    MuJoCo simulator (--unitree-sim), localised by its own odometry."""
    import importlib.util

    if importlib.util.find_spec("cyclonedds") is None:
        raise MissingDependencyError("the unitree backend needs DDS (cyclonedds): pip install "
                                     "'humi[robot]'")
    from humi.deploy.unitree.backend import UnitreeBackend

    if config.pelvis_tracker is None and not config.unitree_sim:
        raise ConfigError("--backend unitree needs --pelvis-tracker SERIAL: the controller "
                          "needs the pelvis pose in the world (--unitree-sim: the "
                          "simulator's own)")
    localiser = None
    if config.robot_calibration is not None:
        localiser = _localiser(config.robot_calibration)
    elif config.pelvis_tracker is not None:
        print("humi deploy lowlevel: WARNING: no --robot-calibration: the pelvis pose is the "
              "raw tracker's (off by its mount; run humi calibrate robot)", file=sys.stderr)
    pose = (_pelvis_pose_source(config.pelvis_tracker) if config.pelvis_tracker is not None
            else None)
    return UnitreeBackend(joint_names, config.network_interface, pose, localiser,
                          simulator=config.unitree_sim, domain_id=config.dds_domain)


def _robot_link(config: LowLevelNodeConfig, log):
    """The robot's ZeroMQ link (CURVE with --keys); refused peers go to the log."""
    from humi.deploy.links import RobotLink

    keys = None
    if config.keys is not None:
        from humi.deploy.keys import RobotKeys

        keys = RobotKeys.load(config.keys)
    link = RobotLink(config.port, config.bind, keys, config.insecure,
                     refused=lambda why: log.write({"event": "refused peer", "reason": why}))
    return link, keys


def _switch_to_realtime() -> None:
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    except (PermissionError, OSError) as exc:
        raise ConfigError(f"--realtime: cannot switch to SCHED_FIFO ({exc})") from None


def _announce(config: LowLevelNodeConfig, keys) -> None:
    security = (f"CURVE, {len(keys.allowed)} workstation key(s) accepted" if keys else
                "no authentication")
    print(f"humi deploy lowlevel: listening on tcp://{config.bind}:{config.port} (state on "
          f"{config.port + 1}; {security}), backend {config.backend}", file=sys.stderr)
    if keys is None and config.insecure:
        print(f"humi deploy lowlevel: WARNING: --insecure: anyone who can reach {config.bind} "
              f"ports {config.port}-{config.port + 1} can drive this robot", file=sys.stderr)


def _stop_on_signals():
    """An event set by SIGINT or SIGTERM: the loops finish their step and stop cleanly."""
    import signal
    import threading

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def _localiser(path: Path):
    from humi.deploy.localisation import Localiser, PelvisTrackerCalibration

    return Localiser(PelvisTrackerCalibration.load(path))


def add_robot_calibration_arguments(p: argparse.ArgumentParser) -> list[argparse.Action]:
    """The options of ``humi calibrate robot`` (on ``humi calibrate``'s parser); returns
    them."""
    g = p.add_argument_group(
        "humi calibrate robot",
        "The robot stands still in its default pose, feet flat (Unitree's stand mode, or the "
        "simulation at rest), the tracker on its pelvis: one second of tracker poses, joint "
        "angles and IMU gives the mount's tilt and height and the pelvis height (forward "
        "kinematics), stored for humi deploy lowlevel --robot-calibration. A still pose "
        "cannot tell the mount's heading and horizontal offset from where the robot faces "
        "and stands: those come from --mount, the mount's design.")
    add_config_arguments(g, RobotCalibrationConfig,
                         metavars={"network_interface": "IFACE", "pelvis_tracker": "SERIAL",
                                   "mount": "X,Y,Z,R,P,Y",
                                   "floor_z": "Z", "sim_tracker": "X,Y,Z,R,P,Y",
                                   "sim_tracker_floor": "Z"})
    add_force(g)
    return list(g._group_actions)


def run_calibrate_robot(args: argparse.Namespace) -> int:
    """``humi calibrate robot``."""
    import numpy as np

    from humi.deploy.localisation import (
        PelvisMount,
        calibrate_pelvis_tracker,
        record_standing,
    )

    config = config_from_args(RobotCalibrationConfig, args)
    output_file(config.out, config.policy, force=args.force)
    model, joint_names, standing, meta = _standing_model(config.policy)
    if config.backend == "sim":
        backend, tracker = _standing_sim(config, model, joint_names, standing, meta)
        name, control_dt, pace = "sim", backend.sim.control_dt, False
    else:
        backend, tracker = _standing_unitree(config, joint_names)
        name, control_dt, pace = config.pelvis_tracker, 0.02, True
    try:
        pos, quat, joint_pos, imu = record_standing(backend, tracker, control_dt,
                                                    config.seconds, pace=pace)
    finally:
        backend.close()
    if not (np.isfinite(pos).all() and np.isfinite(quat).all()):
        raise InputError("the pelvis tracker lost tracking during the calibration; try again")
    calibration = calibrate_pelvis_tracker(pos, quat, joint_pos, model, joint_names,
                                           config.floor_z, PelvisMount.parse(config.mount),
                                           imu, tracker=name)
    calibration.save(config.out)
    print(json.dumps({"out": str(config.out), **calibration.__dict__}, indent=2))
    if (calibration.imu_tilt_disagreement_deg or 0.0) > 3.0:
        print(f"humi calibrate robot: WARNING: the IMU's up direction is "
              f"{calibration.imu_tilt_disagreement_deg:.1f} deg from the kinematics' (is a "
              "foot off the floor?)", file=sys.stderr)
    return 0


def _standing_model(policy_path: Path | None):
    """The kinematics, joint order and standing pose: the exported policy's robot model and
    default pose (what the robot's computer has: no mjlab needed), else mjlab's G1 in its
    natural posture. Also the policy's metadata (None without one)."""
    from humi.robot import KinematicModel

    if policy_path is not None:
        import numpy as np

        from humi.lowlevel.policy_metadata import read_onnx_metadata, robot_model

        meta = read_onnx_metadata(policy_path)
        return (robot_model(meta), tuple(meta["joint_names"]),
                np.asarray(meta["default_joint_pos"], float), meta)
    from humi.robot import default_robot

    robot = default_robot()
    return (KinematicModel.from_robot(robot), robot.joint_names,
            robot.natural_qpos[robot.joint_qpos_adr], None)


def _standing_sim(config: RobotCalibrationConfig, model, joint_names, standing,
                  meta: dict | None):
    """The simulated G1 standing still, and its simulated pelvis tracker."""
    import numpy as np

    from humi.deploy.backends import SimBackend, SimTracker
    from humi.deploy.localisation import PelvisMount, standing_pelvis
    from humi.deploy.sim import SimulatedG1
    from humi.geometry import with_heading

    with contextlib.redirect_stdout(sys.stderr):
        sim = (SimulatedG1.from_policy(meta) if meta is not None
               else SimulatedG1(list(joint_names)))
    height, tilt = standing_pelvis(model, joint_names, standing)
    backend = SimBackend(sim, standing, np.array([0.0, 0.0, height]), with_heading(tilt, 0.0))
    mount = PelvisMount.parse(config.sim_tracker)
    tracker = SimTracker(sim, np.array(mount.pos), np.array(mount.quat),
                         floor_z=config.sim_tracker_floor)
    return backend, tracker


def _standing_unitree(config: RobotCalibrationConfig, joint_names):
    """The real G1 (in Unitree's own stand mode) and its pelvis tracker."""
    from humi.deploy.unitree.backend import UnitreeBackend

    if config.pelvis_tracker is None:
        raise ConfigError("humi calibrate robot --backend unitree needs --pelvis-tracker SERIAL")
    tracker = _pelvis_pose_source(config.pelvis_tracker)
    backend = UnitreeBackend(list(joint_names), config.network_interface, tracker,
                             release_motion_mode=False)
    return backend, tracker


def _pelvis_pose_source(serial: str):
    """The pelvis tracker's latest pose (humi's OpenVR source, polled in a thread); NaN
    while it is not tracking, which holds the robot."""
    import threading

    import numpy as np

    from humi.capture.openvr import OpenVRSource
    from humi.robot import KEYPOINT_NAMES

    source = OpenVRSource({serial: "pelvis"})
    k = KEYPOINT_NAMES.index("pelvis")
    latest = {"pos": np.full(3, np.nan), "quat": np.full(4, np.nan)}

    def poll() -> None:
        for frame in source.frames():
            ok = bool(frame.valid[k])
            latest["pos"] = frame.pos[k] if ok else np.full(3, np.nan)
            latest["quat"] = frame.quat[k] if ok else np.full(4, np.nan)

    threading.Thread(target=poll, daemon=True, name="pelvis-tracker").start()
    return lambda: (latest["pos"].copy(), latest["quat"].copy())


def _run_keys(args: argparse.Namespace) -> int:
    from humi.deploy.keys import create_keys

    output_dir(args.out, fresh="new CURVE keys (rotating keys never overwrites the old ones)")
    out = create_keys(args.out)
    print(f"wrote CURVE keys to {out}: copy robot.key_secret and allowed/ to the robot, "
          "workstation.key_secret and robot.key to the workstation")
    return 0


def _run_highlevel(args: argparse.Namespace) -> int:
    from humi.deploy.highlevel_node import HighLevelNode
    from humi.deploy.links import EventLog, WorkstationLink

    config = config_from_args(HighLevelNodeConfig, args)
    node = None
    source = (_oracle_source(config) if config.oracle is not None
              else _policy_source(config, lambda: node.state))
    keys = None
    if config.keys is not None:
        from humi.deploy.keys import WorkstationKeys

        keys = WorkstationKeys.load(config.keys)
    link = WorkstationLink(config.robot, keys)
    if config.log is not None:
        output_file(config.log, config.checkpoint, config.oracle, force=args.force)
    log = EventLog(config.log)
    node = HighLevelNode(source, link, rate=config.rate, log=log)
    stop = _stop_on_signals()
    try:
        sent = node.run(config.duration, stop=stop.is_set)
    finally:
        link.close()
        log.close()
    print(json.dumps({"chunks_sent": sent, "late_chunks": node.late_chunks,
                      "clock_offset_ms": 1e3 * (node.offset or 0.0),
                      "robot_mode": node.robot_mode}))
    return 0


def _oracle_source(config: HighLevelNodeConfig):
    """Chunks replaying a recorded episode's keypoint targets."""
    from humi.datasets import Motion
    from humi.deploy.highlevel_node import OracleSource
    from humi.deploy.oracle import Demonstration, OracleChunker
    from humi.highlevel.actions import ActionConfig
    from humi.robot import INTERFACES

    keypoints = INTERFACES[config.interface]
    demo = Demonstration.from_motion(Motion.load(config.oracle), keypoints, source="targets")
    return OracleSource(OracleChunker(demo, ActionConfig(keypoints=keypoints),
                                      reference=config.reference), loop=config.loop,
                        anchor=config.anchor)


def _policy_source(config: HighLevelNodeConfig, robot_state):
    """Chunks from the trained policy on the two wrist cameras (UVC, or rendered from
    ``robot_state()`` for --cameras sim)."""
    from humi.deploy.cameras import SimCameras, UvcCameras
    from humi.deploy.highlevel_node import PolicySource
    from humi.highlevel.inference import Policy

    policy = Policy.load(config.checkpoint)
    if config.cameras == "sim":
        cameras = SimCameras.mirror(robot_state, policy.image_view)
    else:
        cameras = UvcCameras(config.camera_indices(), view=policy.image_view)
    return PolicySource(policy, cameras, reference=config.reference)


def _run_eval(args: argparse.Namespace) -> int:
    from humi.deploy.hierarchy_eval import evaluate_hierarchy

    config = config_from_args(HierarchyEvalConfig, args)
    with contextlib.redirect_stdout(sys.stderr):
        result = evaluate_hierarchy(config.policy, config.episodes, config.references,
                                    max_seconds=config.max_seconds,
                                    blind_drift=(0.0, 0.0, config.blind_drift),
                                    highlevel=config.highlevel, device=config.device,
                                    tracker=config.tracker, interface=config.interface)
    if config.json:
        print(json.dumps(result, indent=2))
        return 0
    if config.highlevel is None:
        print(f"{result['episodes']} episode(s), oracle, blind drift {config.blind_drift} m/s")
    else:
        print(f"{result['episodes']} episode(s), high level {config.highlevel} on the "
              "simulated wrist cameras")
    print(f"{'blind':>9} {'reference':>9} {'success':>8} {'TCP mm':>8} {'p95':>7} "
          f"{'jump mm':>8} {'reversals':>10} {'jerk':>9} {'drift mm':>9}")
    for r in result["runs"]:
        print(f"{r['blind']:>9} {r['reference']:>9} {100 * r['success_rate']:>7.0f}% "
              f"{figure(r['ee_position_mean_mm']):>8} {figure(r['ee_position_p95_mm']):>7} "
              f"{figure(r['boundary_jump_mean_mm']):>8} "
              f"{r['direction_reversals']:>4}/{r['boundaries_while_moving']:<5} "
              f"{figure(r['boundary_peak_jerk_m_s3'], '.0f'):>9} {figure(r['pelvis_drift_mm']):>9}")
        if config.highlevel is not None:
            print(f"{'':>19} chunks {r['chunks_published']}, student tracks them to "
                  f"{figure(r['command_tracking_mean_mm'])} mm")
    return 0
