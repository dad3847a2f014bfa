"""``humi deploy lowlevel``, ``humi deploy highlevel`` and ``humi eval hierarchy``."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from humi.cliutil import finite_float, output_file, port_number, positive_float
from humi.errors import HumiError
from humi.stats import figure

DEFAULT_PORT = 5555


def robot_endpoint(text: str) -> str:
    """``--robot tcp://HOST:PORT``, checked at parse time (the state comes on PORT + 1)."""
    from humi.deploy.links import parse_endpoint

    try:
        _, port = parse_endpoint(text)
    except HumiError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not 1 <= port <= 65534:
        raise argparse.ArgumentTypeError(f"{text}: port {port} not in 1..65534")
    return text


def add_commands(sub: argparse._SubParsersAction) -> None:
    deploy = sub.add_parser("deploy", help="run the 5 Hz / 50 Hz hierarchy (highlevel, "
                            "lowlevel)")
    deploy_sub = deploy.add_subparsers(dest="deploy_command", metavar="NODE")

    p = deploy_sub.add_parser(
        "lowlevel",
        help="the robot's 50 Hz controller: ONNX student, safety hold, sim or real G1",
        description="Listens on tcp://ADDRESS:PORT (chunks, heartbeats, commands, clock "
        "requests; 127.0.0.1 unless --bind) and publishes the robot state on PORT+1; with "
        "--keys both are CURVE-encrypted and only the listed workstation keys may connect "
        "(binding another address without keys is refused unless --insecure). Each 20 ms: "
        "check the messages (malformed "
        "or out-of-order ones are logged and dropped), read the robot, check safety, run the "
        "student on the latest chunk, send joint targets with the policy's PD gains. Starts "
        "waiting; runs after a resume command with a fresh chunk and heartbeat; a lost "
        "heartbeat (0.2 s), a stale chunk (1 s), a joint-limit excursion or a non-finite "
        "action holds it (logged with the reason) until the next resume.",
    )
    p.add_argument("--policy", type=Path, required=True, help="`humi export lowlevel`'s .onnx")
    p.add_argument("--backend", choices=("sim", "unitree"), default="sim")
    p.add_argument("--port", type=port_number, default=DEFAULT_PORT)
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                   help="interface address to listen on (default 127.0.0.1: this machine only;"
                   " the robot's address on its network for a workstation elsewhere)")
    p.add_argument("--keys", type=Path, default=None, metavar="DIR",
                   help="`humi deploy keys` folder: serve CURVE, accept only DIR/allowed/*.key")
    p.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback --bind without keys (anyone who can reach it can "
                   "drive the robot)")
    p.add_argument("--start", type=Path, default=None, metavar="MOTION",
                   help="sim: start in this motion file's first pose (default: the policy's "
                   "default stance)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="SECONDS",
                   help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--log", type=Path, default=None, metavar="JSONL",
                   help="write every event and control step here")
    p.add_argument("--network-interface", default="eth0",
                   help="unitree: the interface on the robot's network")
    p.add_argument("--pelvis-tracker", default=None, metavar="SERIAL",
                   help="unitree: the Vive tracker on the pelvis (global localisation)")
    p.add_argument("--robot-calibration", type=Path, default=None, metavar="FILE",
                   help="`humi calibrate robot`'s file: the pelvis tracker's mount and the "
                   "floor; the pelvis pose is then the calibrated tracker's, with roll and "
                   "pitch from the IMU (unitree; sim with --sim-tracker)")
    p.add_argument("--sim-tracker", type=mount_pose, default=None, metavar="X,Y,Z,R,P,Y",
                   help="sim: read the pelvis from a simulated tracker mounted at this pose in "
                   "the pelvis frame (m, deg), through --robot-calibration, as on the robot")
    p.add_argument("--sim-tracker-floor", type=finite_float, default=0.0, metavar="Z",
                   help="sim: the floor's height in the simulated tracker's world (default 0)")
    p.add_argument("--heartbeat-timeout", type=positive_float, default=0.2, metavar="S")
    p.add_argument("--joint-limit-margin", type=positive_float, default=0.02, metavar="RAD",
                   help="how far past a joint limit counts as an excursion")
    p.add_argument("--no-spin", action="store_true",
                   help="sleep between ticks instead of busy-waiting (frees the core; "
                   "wake-ups then add milliseconds of latency and jitter)")
    p.add_argument("--realtime", action="store_true",
                   help="run the loop under SCHED_FIFO (needs root or CAP_SYS_NICE)")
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
    p.add_argument("--robot", type=robot_endpoint, default=f"tcp://127.0.0.1:{DEFAULT_PORT}",
                   help="the low-level node, tcp://HOST:PORT")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", type=Path, help="a `humi train highlevel` checkpoint")
    source.add_argument("--oracle", type=Path, metavar="MOTION",
                        help="replay this recorded episode (humi process's motions/*.npz)")
    p.add_argument("--cameras", default="0,1", metavar="LEFT,RIGHT|sim",
                   help="UVC device indices of the left and right gripper cameras, or `sim`: "
                   "the simulated robot's wrist cameras (rendered here from its state; needs "
                   "OpenGL)")
    p.add_argument("--interface", choices=("ee", "ee_pelvis", "ee_pelvis_feet"),
                   default="ee_pelvis", help="oracle: the keypoints its chunks carry")
    p.add_argument("--reference", choices=("target", "executed"), default="target")
    p.add_argument("--rate", type=positive_float, default=5.0, metavar="HZ",
                   help="chunks per second (the paper: 5)")
    p.add_argument("--loop", action="store_true",
                   help="oracle: replay the episode again and again (soak tests)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="SECONDS")
    p.add_argument("--log", type=Path, default=None, metavar="JSONL")
    p.add_argument("--keys", type=Path, default=None, metavar="DIR",
                   help="`humi deploy keys` folder: connect with CURVE (workstation.key_secret,"
                   " robot.key)")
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
    p.add_argument("--policy", type=Path, action="append", required=True,
                   help="an exported student (repeat to compare, e.g. relative vs absolute "
                   "blind keypoints)")
    p.add_argument("--episodes", type=Path, required=True, metavar="DIR",
                   help="humi process's dataset (or its motions/), or one motion file")
    p.add_argument("--highlevel", type=Path, default=None, metavar="CHECKPOINT",
                   help="a `humi train highlevel` checkpoint: its chunks, from the simulated "
                   "wrist cameras, instead of the oracle's")
    p.add_argument("--device", default="auto", help="--highlevel's device: auto, cpu, cuda")
    p.add_argument("--reference", choices=("target", "executed", "both"), default="both")
    p.add_argument("--seconds", "--max-seconds", dest="max_seconds", type=positive_float,
                   default=None, metavar="S", help="at most this long per episode")
    p.add_argument("--blind-drift", type=finite_float, default=-0.02, metavar="M_PER_S",
                   help="vertical drift of the oracle's blind keypoints (default -0.02 m/s)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_run_eval)


def _controller(policy_path: Path):
    from humi.deploy.controller import LowLevelController
    from humi.deploy.onnx_policy import OnnxPolicy

    policy = OnnxPolicy(policy_path)
    return policy, LowLevelController(policy)


def _run_lowlevel(args: argparse.Namespace) -> int:
    import numpy as np

    from humi.deploy.backends import SimBackend, UnitreeBackend
    from humi.deploy.links import EventLog, RobotLink
    from humi.deploy.lowlevel_node import LowLevelNode, SafetyConfig

    if args.log is not None:
        output_file(args.log, args.policy)
    policy, controller = _controller(args.policy)
    meta = policy.metadata
    if args.backend == "sim":
        from humi.datasets import Motion
        from humi.deploy.sim import SimulatedG1

        with contextlib.redirect_stdout(sys.stderr):
            sim = SimulatedG1.from_policy(meta)
        if args.start is not None:
            m = Motion.load(args.start)
            pose = (m.joint_pos[0], m.body_pos_w[0, 0], m.body_quat_w[0, 0])
        else:
            pose = (controller.default_joint_pos, np.array([0.0, 0.0, 0.8]),
                    np.array([1.0, 0.0, 0.0, 0.0]))
        tracker = localiser = None
        if args.sim_tracker is not None:
            from humi.deploy.backends import SimTracker

            if args.robot_calibration is None:
                raise HumiError("--sim-tracker needs --robot-calibration (write one with "
                                "humi calibrate robot --backend sim --sim-tracker ...)")
            tracker = SimTracker(sim, *args.sim_tracker, floor_z=args.sim_tracker_floor)
            localiser = _localiser(args.robot_calibration)
        elif args.robot_calibration is not None:
            raise HumiError("--robot-calibration with --backend sim needs --sim-tracker "
                            "(the simulator's own pelvis pose needs no calibration)")
        backend = SimBackend(sim, *pose, tracker=tracker, localiser=localiser)
    else:
        import importlib.util

        if args.pelvis_tracker is None:
            raise HumiError("--backend unitree needs --pelvis-tracker SERIAL: the student "
                            "needs the pelvis pose in the world")
        if importlib.util.find_spec("unitree_sdk2py") is None:
            raise HumiError("the unitree backend needs Unitree's SDK: pip install "
                            "'humi[robot]'")
        localiser = None
        if args.robot_calibration is not None:
            localiser = _localiser(args.robot_calibration)
        else:
            print("humi deploy lowlevel: WARNING: no --robot-calibration: the pelvis pose is "
                  "the raw tracker's (off by its mount; run humi calibrate robot)",
                  file=sys.stderr)
        backend = UnitreeBackend(meta["joint_names"], args.network_interface,
                                 _pelvis_pose_source(args.pelvis_tracker), localiser)
    log = EventLog(args.log)
    keys = None
    if args.keys is not None:
        from humi.deploy.keys import RobotKeys

        keys = RobotKeys.load(args.keys)
    link = RobotLink(args.port, args.bind, keys, args.insecure,
                     refused=lambda why: log.write({"event": "refused peer", "reason": why}))
    node = LowLevelNode(controller, backend, link,
                        SafetyConfig(heartbeat_timeout_s=args.heartbeat_timeout,
                                     joint_limit_margin=args.joint_limit_margin), log)
    if args.realtime:
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        except (PermissionError, OSError) as exc:
            raise HumiError(f"--realtime: cannot switch to SCHED_FIFO ({exc})") from None
    security = (f"CURVE, {len(keys.allowed)} workstation key(s) accepted" if keys else
                "no authentication")
    print(f"humi deploy lowlevel: listening on tcp://{args.bind}:{args.port} (state on "
          f"{args.port + 1}; {security}), backend {args.backend}", file=sys.stderr)
    if keys is None and args.insecure:
        print(f"humi deploy lowlevel: WARNING: --insecure: anyone who can reach {args.bind} "
              f"ports {args.port}-{args.port + 1} can drive this robot", file=sys.stderr)
    stop = _stop_on_signals()  # never interrupt a tick half-way
    try:
        stats = node.run(args.duration, rate=1.0 / controller.control_dt,
                         stop=stop.is_set, spin=not args.no_spin)
    finally:
        link.close()
        log.close()
        backend.close()
    rate = 1.0 / controller.control_dt
    # "running": the periods in which the student ran (the stand hold runs it too).
    print(json.dumps({"mode": node.mode, "reason": node.reason, "rejected": node.rejected,
                      "all": stats.summary(rate),
                      "running": stats.summary(rate, ("run", "hold-stand"))}))
    return 0


def _stop_on_signals():
    """An event set by SIGINT or SIGTERM: the loops finish their step and stop cleanly."""
    import signal
    import threading

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def mount_pose(text: str):
    """``X,Y,Z,ROLL,PITCH,YAW`` (metres, degrees) as a position and a wxyz quaternion."""
    import numpy as np

    from humi.geometry import quat_from_euler

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not np.isfinite(values).all():
        raise argparse.ArgumentTypeError(f"{text!r}: six numbers X,Y,Z,ROLL,PITCH,YAW (m, deg)")
    return (np.array(values[:3]),
            quat_from_euler(values[3:], "xyz", degrees=True))


def _localiser(path: Path):
    from humi.deploy.localisation import Localiser, PelvisTrackerCalibration

    return Localiser(PelvisTrackerCalibration.load(path))


def add_robot_calibration_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``humi calibrate robot`` (on ``humi calibrate``'s parser)."""
    g = p.add_argument_group(
        "humi calibrate robot",
        "The robot stands still in its default pose, feet flat (Unitree's stand mode, or the "
        "simulation at rest), the tracker on its pelvis: one second of tracker poses, joint "
        "angles and IMU gives the mount's tilt and height and the pelvis height (forward "
        "kinematics), stored for humi deploy lowlevel --robot-calibration. A still pose "
        "cannot tell the mount's heading and horizontal offset from where the robot faces "
        "and stands: those come from --mount, the mount's design.")
    g.add_argument("--backend", choices=("sim", "unitree"), default="sim")
    g.add_argument("--policy", type=Path, default=None,
                   help="the exported policy: its robot model for the kinematics (what the "
                   "robot's computer has; without it, mjlab's G1) and, for sim, its default "
                   "pose to stand in (default: the natural posture)")
    g.add_argument("--pelvis-tracker", default=None, metavar="SERIAL",
                   help="unitree: the Vive tracker on the pelvis")
    g.add_argument("--network-interface", default="eth0",
                   help="unitree: the interface on the robot's network")
    g.add_argument("--mount", type=mount_pose, default="-0.10,0,0.05,0,0,0",
                   metavar="X,Y,Z,R,P,Y",
                   help="the tracker's pose in the pelvis frame as designed (m, deg; default "
                   "-0.10,0,0.05,0,0,0: on the back; write --mount=-0.1,...); its x, y and "
                   "heading are used")
    g.add_argument("--floor-z", type=finite_float, default=0.0, metavar="Z",
                   help="the floor's height in the tracker world (default 0: SteamVR's floor)")
    g.add_argument("--seconds", type=positive_float, default=1.0, help="still window, s")
    g.add_argument("--sim-tracker", type=mount_pose, default="-0.10,0,0.05,0,0,0",
                   metavar="X,Y,Z,R,P,Y",
                   help="sim: the simulated tracker's true mount (offset it to test)")
    g.add_argument("--sim-tracker-floor", type=finite_float, default=0.0, metavar="Z",
                   help="sim: the floor's height in the simulated tracker's world")
    g.add_argument("--out", type=Path, default=Path("robot_calibration.json"),
                   help="where to write it (default robot_calibration.json)")


def run_calibrate_robot(args: argparse.Namespace) -> int:
    """``humi calibrate robot``."""
    import numpy as np

    from humi.deploy.localisation import (
        PelvisMount,
        calibrate_pelvis_tracker,
        record_standing,
        standing_pelvis,
    )
    from humi.geometry import with_heading
    from humi.robot import KinematicModel, default_robot

    output_file(args.out)
    mount = PelvisMount(tuple(float(v) for v in args.mount[0]),
                        tuple(float(v) for v in args.mount[1]))
    if args.policy is not None:  # the robot model the policy carries: no mjlab needed
        policy, controller = _controller(args.policy)
        model, joint_names = controller.model, tuple(policy.metadata["joint_names"])
        standing = controller.default_joint_pos
    else:
        robot = default_robot()
        model, joint_names = KinematicModel.from_robot(robot), robot.joint_names
        standing = robot.natural_qpos[robot.joint_qpos_adr]
    if args.backend == "sim":
        from humi.deploy.backends import SimBackend, SimTracker
        from humi.deploy.sim import SimulatedG1

        with contextlib.redirect_stdout(sys.stderr):
            sim = (SimulatedG1.from_policy(policy.metadata) if args.policy is not None
                   else SimulatedG1(list(joint_names)))
        height, tilt = standing_pelvis(model, joint_names, standing)
        backend = SimBackend(sim, standing, np.array([0.0, 0.0, height]),
                             with_heading(tilt, 0.0))
        tracker = SimTracker(sim, *args.sim_tracker, floor_z=args.sim_tracker_floor)
        name, control_dt, pace = "sim", sim.control_dt, False
    else:
        from humi.deploy.backends import UnitreeBackend

        if args.pelvis_tracker is None:
            raise HumiError("humi calibrate robot --backend unitree needs --pelvis-tracker "
                            "SERIAL")
        tracker = _pelvis_pose_source(args.pelvis_tracker)
        backend = UnitreeBackend(list(joint_names), args.network_interface, tracker,
                                 release_motion_mode=False)
        name, control_dt, pace = args.pelvis_tracker, 0.02, True
    try:
        pos, quat, joint_pos, imu = record_standing(backend, tracker, control_dt, args.seconds,
                                                    pace=pace)
    finally:
        backend.close()
    if not (np.isfinite(pos).all() and np.isfinite(quat).all()):
        raise HumiError("the pelvis tracker lost tracking during the calibration; try again")
    calibration = calibrate_pelvis_tracker(pos, quat, joint_pos, model, joint_names,
                                           args.floor_z, mount, imu, tracker=name)
    calibration.save(args.out)
    print(json.dumps({"out": str(args.out), **calibration.__dict__}, indent=2))
    if (calibration.imu_tilt_disagreement_deg or 0.0) > 3.0:
        print(f"humi calibrate robot: WARNING: the IMU's up direction is "
              f"{calibration.imu_tilt_disagreement_deg:.1f} deg from the kinematics' (is a "
              "foot off the floor?)", file=sys.stderr)
    return 0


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

    out = create_keys(args.out)
    print(f"wrote CURVE keys to {out}: copy robot.key_secret and allowed/ to the robot, "
          "workstation.key_secret and robot.key to the workstation")
    return 0


def _run_highlevel(args: argparse.Namespace) -> int:
    from humi.deploy.highlevel_node import HighLevelNode, OracleSource
    from humi.deploy.links import EventLog, WorkstationLink

    if args.oracle is not None:
        from humi.datasets import Motion
        from humi.deploy.oracle import Demonstration, OracleChunker
        from humi.highlevel.actions import ActionConfig
        from humi.robot import INTERFACES

        keypoints = INTERFACES[args.interface]
        demo = Demonstration.from_motion(Motion.load(args.oracle), keypoints,
                                         source="targets")
        source = OracleSource(OracleChunker(demo, ActionConfig(keypoints=keypoints),
                                            reference=args.reference), loop=args.loop)
    else:
        from humi.deploy.cameras import SimCameras, UvcCameras
        from humi.deploy.highlevel_node import PolicySource
        from humi.highlevel.inference import Policy

        policy = Policy.load(args.checkpoint)
        if args.cameras == "sim":
            cameras = SimCameras.mirror(lambda: node.state, policy.image_view)
        else:
            try:
                indices = [int(i) for i in args.cameras.split(",")]
            except ValueError:
                raise HumiError(f"--cameras {args.cameras!r}: two device indices or sim"
                                ) from None
            cameras = UvcCameras(indices, view=policy.image_view)
        source = PolicySource(policy, cameras, reference=args.reference)
    keys = None
    if args.keys is not None:
        from humi.deploy.keys import WorkstationKeys

        keys = WorkstationKeys.load(args.keys)
    link = WorkstationLink(args.robot, keys)
    if args.log is not None:
        output_file(args.log, args.checkpoint, args.oracle)
    log = EventLog(args.log)
    node = HighLevelNode(source, link, rate=args.rate, log=log)
    stop = _stop_on_signals()
    try:
        sent = node.run(args.duration, stop=stop.is_set)
    finally:
        link.close()
        log.close()
    print(json.dumps({"chunks_sent": sent, "late_chunks": node.late_chunks,
                      "clock_offset_ms": 1e3 * (node.offset or 0.0),
                      "robot_mode": node.robot_mode}))
    return 0


def _run_eval(args: argparse.Namespace) -> int:
    from humi.deploy.evaluate import evaluate_hierarchy

    references = ("target", "executed") if args.reference == "both" else (args.reference,)
    with contextlib.redirect_stdout(sys.stderr):
        result = evaluate_hierarchy(args.policy, args.episodes, references,
                                    max_seconds=args.max_seconds,
                                    blind_drift=(0.0, 0.0, args.blind_drift),
                                    highlevel=args.highlevel, device=args.device)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    if args.highlevel is None:
        print(f"{result['episodes']} episode(s), oracle, blind drift {args.blind_drift} m/s")
    else:
        print(f"{result['episodes']} episode(s), high level {args.highlevel} on the "
              "simulated wrist cameras")
    print(f"{'blind':>9} {'reference':>9} {'success':>8} {'TCP mm':>8} {'p95':>7} "
          f"{'jump mm':>8} {'reversals':>10} {'jerk':>9} {'drift mm':>9}")
    for r in result["runs"]:
        print(f"{r['blind']:>9} {r['reference']:>9} {100 * r['success_rate']:>7.0f}% "
              f"{figure(r['ee_position_mean_mm']):>8} {figure(r['ee_position_p95_mm']):>7} "
              f"{figure(r['boundary_jump_mean_mm']):>8} "
              f"{r['direction_reversals']:>4}/{r['boundaries_while_moving']:<5} "
              f"{figure(r['boundary_peak_jerk_m_s3'], '.0f'):>9} {figure(r['pelvis_drift_mm']):>9}")
        if args.highlevel is not None:
            print(f"{'':>19} chunks {r['chunks_published']}, student tracks them to "
                  f"{figure(r['command_tracking_mean_mm'])} mm")
    return 0
