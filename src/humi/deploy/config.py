"""The deployment commands' configuration: every default written once, here; ``humi deploy
lowlevel``, ``humi deploy highlevel``, ``humi eval hierarchy`` and ``humi calibrate robot``
generate their options from these fields (:mod:`humi.cli.config_arguments`). Importing this
module loads nothing beyond the standard library.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from humi.errors import ConfigError, HumiError
from humi.parsers import finite_float, port_number, positive_float
from humi.robot.keypoints import DEFAULT_INTERFACE, InterfaceName

__all__ = ["DEFAULT_PORT", "BackendName", "HierarchyEvalConfig", "HighLevelNodeConfig",
           "LowLevelNodeConfig", "RobotCalibrationConfig", "SafetyConfig", "Sim2SimConfig",
           "mount_text", "robot_endpoint"]

DEFAULT_PORT = 5555
"""The low-level node's command port; it publishes the robot state on the next one."""

BackendName = Literal["sim", "unitree"]
"""``sim``: the plain-MuJoCo G1 of the policy's robot model; ``unitree``: the real G1 over
Unitree's SDK."""

TrackerName = Literal["twist2"]
"""A released whole-body tracker humi runs as its low level (:mod:`humi.deploy.tracker`):
``twist2``, TWIST2's (MIT licence), whose ONNX release is ``--policy``."""

TRACKER_INTERFACE: InterfaceName = "ee_pelvis_feet"
"""The keypoints a tracker's chunks carry by default: all five (a tracker follows joint
positions, so it steps only where the chunk's feet step)."""

Reference = Literal["target", "executed"]
"""What each chunk is referenced to: the previous chunk's schedule, or the robot's pose."""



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


def mount_text(text: str) -> str:
    """``X,Y,Z,ROLL,PITCH,YAW`` (metres, degrees), checked;
    :meth:`humi.deploy.localisation.PelvisMount.parse` reads it."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: six numbers X,Y,Z,ROLL,PITCH,YAW (m, deg)")
    return text


@dataclass
class SafetyConfig:
    heartbeat_timeout_s: float = field(default=0.2, metadata={"parse": positive_float})
    """Hold when no heartbeat came for this long (four missed at 20 Hz: a hold within
    0.22 s of the last one), s."""
    max_chunk_age_s: float = field(default=1.0, metadata={"parse": positive_float})
    """A chunk made longer ago than this is stale (its source has stopped), s."""
    joint_limit_margin: float = field(default=0.02, metadata={"parse": positive_float})
    """Radians past a joint's hard limit that count as an excursion."""
    hold_damping_scale: float = field(default=2.0, metadata={"parse": positive_float})
    """The posture hold's PD damping, in multiples of the policy's."""
    hold_blend_s: float = field(default=1.0, metadata={"parse": positive_float})
    """The posture hold blends from the last target to the default stance over this, s."""
    max_chunk_lead_s: float = field(default=0.5, metadata={"parse": positive_float})
    """A chunk made further ahead of the robot's clock than this is refused, s."""
    max_target_distance_m: float = field(default=2.0, metadata={"parse": positive_float})
    """A chunk whose targets due now lie further than this from the pelvis is refused
    (the G1's arms reach under 1 m from it), m."""
    max_target_speed_mps: float = field(default=2.0, metadata={"parse": positive_float})
    """How much further, per second of a target's lead over the robot's clock, it may lie
    (a brisk walk), m/s."""


@dataclass
class LowLevelNodeConfig:
    policy: Path
    """`humi export lowlevel`'s .onnx, or with --tracker the tracker's released .onnx."""
    tracker: TrackerName | None = None
    """Run a released whole-body tracker instead of a humi student: twist2 (it stands by
    itself, before a high level connects too; needs humi[capture] for the IK)."""
    interface: InterfaceName = TRACKER_INTERFACE
    """--tracker: the keypoints the high level's chunks carry (a student's file says)."""
    backend: BackendName = "sim"
    """The robot: the simulated G1 (sim) or the real one (unitree)."""
    port: int = field(default=DEFAULT_PORT, metadata={"parse": port_number})
    """Listen for chunks, heartbeats and commands here; the state goes out on PORT+1."""
    bind: str = "127.0.0.1"
    """Interface address to listen on (127.0.0.1: this machine only; the robot's address on
    its network for a workstation elsewhere)."""
    keys: Path | None = None
    """`humi deploy keys` folder: serve CURVE, accept only DIR/allowed/*.key."""
    insecure: bool = False
    """Allow a non-loopback --bind without keys (anyone who can reach it can drive the
    robot)."""
    start: Path | None = None
    """sim: start in this motion file's first pose (default: the policy's default stance)."""
    duration: float | None = field(default=None, metadata={"parse": positive_float})
    """Stop after this many seconds (default: until Ctrl-C)."""
    log: Path | None = None
    """Write every event and control step here (JSON lines)."""
    network_interface: str = "eth0"
    """unitree: the interface on the robot's network (Unitree's simulator: lo)."""
    unitree_sim: bool = False
    """unitree: drive Unitree's MuJoCo simulator (unitree_mujoco's simulate_python), not the
    robot: DDS domain 1, no motion switcher to release, mode_machine 0, and the pelvis from
    its rt/sportmodestate unless --pelvis-tracker."""
    dds_domain: int | None = None
    """unitree: the DDS domain (default: 0 on the robot, 1 for --unitree-sim)."""
    pelvis_tracker: str | None = None
    """unitree: the Vive tracker on the pelvis (global localisation)."""
    robot_calibration: Path | None = None
    """`humi calibrate robot`'s file: the pelvis tracker's mount and the floor; the pelvis
    pose is then the calibrated tracker's, with roll and pitch from the IMU (unitree; sim
    with --sim-tracker)."""
    sim_tracker: str | None = field(default=None, metadata={"parse": mount_text})
    """sim: read the pelvis from a simulated tracker mounted at this pose in the pelvis frame
    (X,Y,Z,R,P,Y in m and deg), through --robot-calibration, as on the robot."""
    sim_tracker_floor: float = 0.0
    """sim: the floor's height in the simulated tracker's world, m."""
    no_spin: bool = False
    """Sleep between ticks instead of busy-waiting (frees the core; wake-ups then add
    milliseconds of latency and jitter)."""
    realtime: bool = False
    """Run the loop under SCHED_FIFO (needs root or CAP_SYS_NICE)."""
    json: bool = False
    """Print the summary as JSON (loop timing, the mode, the pelvis's lowest and last height
    and whether the robot fell)."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    """When the node holds the robot (its own options)."""


@dataclass
class HighLevelNodeConfig:
    robot: str = field(default=f"tcp://127.0.0.1:{DEFAULT_PORT}",
                       metadata={"parse": robot_endpoint})
    """The low-level node, tcp://HOST:PORT."""
    checkpoint: Path | None = None
    """A `humi train highlevel` checkpoint (or --oracle)."""
    oracle: Path | None = None
    """Replay this recorded episode (humi process's motions/*.npz) instead of a policy."""
    cameras: str = "0,1"
    """UVC device indices of the left and right gripper cameras, or `sim`: the simulated
    robot's wrist cameras (rendered here from its state; needs OpenGL)."""
    interface: InterfaceName = DEFAULT_INTERFACE
    """oracle: the keypoints its chunks carry."""
    reference: Reference = "target"
    """What each chunk is referenced to."""
    rate: float = field(default=5.0, metadata={"parse": positive_float})
    """Chunks per second (the paper: 5)."""
    loop: bool = False
    """oracle: replay the episode again and again (soak tests)."""
    anchor: bool = False
    """oracle: replay the episode from where the robot stands: moved on the floor (x, y and
    heading) so that its first pelvis pose is the robot's at the first chunk (a robot whose
    world is not the demonstration's, e.g. Unitree's simulator)."""
    duration: float | None = field(default=None, metadata={"parse": positive_float})
    """Stop after this many seconds (default: until Ctrl-C)."""
    log: Path | None = None
    """Write every event here (JSON lines)."""
    keys: Path | None = None
    """`humi deploy keys` folder: connect with CURVE (workstation.key_secret, robot.key)."""

    def camera_indices(self) -> list[int]:
        """--cameras as two device indices (not for ``sim``)."""
        try:
            indices = [int(i) for i in self.cameras.split(",")]
        except ValueError:
            indices = []
        if len(indices) != 2:
            raise ConfigError(f"--cameras {self.cameras!r}: two device indices or sim")
        return indices


@dataclass
class HierarchyEvalConfig:
    policy: tuple[Path, ...] = field(metadata={"append": True})
    """An exported student (repeat to compare, e.g. relative vs absolute blind keypoints), or
    with --tracker the tracker's released .onnx."""
    episodes: Path
    """humi process's dataset (or its motions/), or one motion file."""
    tracker: TrackerName | None = None
    """Run a released whole-body tracker (twist2) as the low level instead of a student; the
    ablations then run it with relative and absolute blind keypoints."""
    interface: InterfaceName = TRACKER_INTERFACE
    """--tracker: the keypoints the chunks carry."""
    highlevel: Path | None = None
    """A `humi train highlevel` checkpoint: its chunks, from the simulated wrist cameras,
    instead of the oracle's."""
    device: str = "auto"
    """--highlevel's device: auto, cpu, cuda."""
    reference: Literal["target", "executed", "both"] = "both"
    """The chunk references to run."""
    max_seconds: float | None = field(default=None, metadata={"parse": positive_float})
    """At most this long per episode, s."""
    blind_drift: float = field(default=-0.02, metadata={"parse": finite_float})
    """Vertical drift of the oracle's blind keypoints, m/s."""
    json: bool = False
    """Print the result as JSON."""

    @property
    def references(self) -> tuple[Reference, ...]:
        return ("target", "executed") if self.reference == "both" else (self.reference,)


@dataclass
class Sim2SimConfig:
    policy: Path
    """`humi export lowlevel`'s .onnx, or with --tracker the tracker's released .onnx."""
    motions: Path
    """A directory of motion files, or one file."""
    tracker: Literal["twist2"] | None = None
    """Run a released whole-body tracker (twist2: TWIST2's) instead of a humi student, on
    chunks of all five keypoints (needs humi[capture] for the IK)."""
    max_seconds: float | None = field(default=None, metadata={"parse": positive_float})
    """Stop each motion after this long, s."""
    reference: Literal["target", "executed"] = "target"
    """Chunks relative to the previous chunk's target (the paper) or to the executed pose."""
    chunk_hz: float = field(default=5.0, metadata={"parse": positive_float})
    """The oracle high level's chunk rate (the paper: 5 Hz)."""
    video: Path | None = None
    """Also write an MP4 (needs an OpenGL backend, e.g. MUJOCO_GL=egl)."""
    json: bool = False
    """Print the result as JSON."""


@dataclass
class RobotCalibrationConfig:
    backend: BackendName = "sim"
    """Calibrate on the simulated G1 or the real one."""
    policy: Path | None = None
    """The exported policy: its robot model for the kinematics (what the robot's computer
    has; without it, mjlab's G1) and, for sim, its default pose to stand in (default: the
    natural posture)."""
    pelvis_tracker: str | None = None
    """unitree: the Vive tracker on the pelvis."""
    network_interface: str = "eth0"
    """unitree: the interface on the robot's network."""
    mount: str | None = field(default=None, metadata={"parse": mount_text})
    """The tracker's pose in the pelvis frame as designed (X,Y,Z,R,P,Y in m and deg; write
    --mount=-0.1,...); its x, y and heading are used (default: PelvisMount's, on the back,
    -0.10,0,0.05,0,0,0)."""
    floor_z: float = 0.0
    """The floor's height in the tracker world (0: SteamVR's floor), m."""
    seconds: float = field(default=1.0, metadata={"parse": positive_float})
    """The still window, s."""
    sim_tracker: str | None = field(default=None, metadata={"parse": mount_text})
    """sim: the simulated tracker's true mount, X,Y,Z,R,P,Y (offset it to test; default: the
    designed mount)."""
    sim_tracker_floor: float = 0.0
    """sim: the floor's height in the simulated tracker's world, m."""
    out: Path = Path("robot_calibration.json")
    """Where to write it."""

