"""What the 50 Hz loop drives: a simulated G1 or the real one, behind one interface.

A backend ``read(now)`` returns the :class:`~humi.deploy.controller.RobotState` and
``send(targets, kp, kd)`` commands joint position targets with PD gains for the next control
period. ``sim`` advances the plain-MuJoCo G1 by one control period per ``send`` (the loop
paces it to the wall clock); ``unitree`` publishes ``rt/lowcmd`` and reads ``rt/lowstate``
through Unitree's SDK (PyPI ``unitree-sdk2``, the ``unitree`` extra).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from humi.deploy.controller import RobotState
from humi.deploy.localisation import Localiser, PelvisTrackerCalibration
from humi.errors import InputError, MissingDependencyError


class Backend(Protocol):
    """What the low-level node and ``humi calibrate robot`` need of a robot."""

    joint_names: list[str]

    def read(self, now: float) -> RobotState:
        """The robot's state at ``now`` (the shared clock), in ``joint_names`` order."""
        ...

    def send(self, targets: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        """Joint position targets with PD gains, for the next control period."""
        ...

    def imu_quat(self) -> np.ndarray:
        """The pelvis IMU's orientation estimate, wxyz (the robot calibration's up)."""
        ...

    def idle(self) -> bool:
        """Before the first resume: True if the backend waits by itself (nothing is sent),
        False to have the node hold the robot's posture on PD."""
        ...

    def close(self) -> None: ...


class SimTracker:
    """A Vive tracker on the simulated pelvis: the pelvis pose through a mount (the tracker's
    pose in the pelvis frame), in a tracker world whose floor is at ``floor_z``; offset on
    purpose, to test the calibration (``humi calibrate robot --backend sim``)."""

    def __init__(self, sim, mount_pos: np.ndarray, mount_quat: np.ndarray,
                 floor_z: float = 0.0) -> None:
        self.sim = sim
        self.mount_pos, self.mount_quat = np.asarray(mount_pos, float), np.asarray(mount_quat,
                                                                                   float)
        self.floor_z = float(floor_z)

    def __call__(self) -> tuple[np.ndarray, np.ndarray]:
        from humi.geometry import quat_multiply, quat_rotate

        d = self.sim.data
        pos, quat = d.xpos[self.sim.pelvis], d.xquat[self.sim.pelvis]
        return (pos + quat_rotate(quat, self.mount_pos) + [0.0, 0.0, self.floor_z],
                quat_multiply(quat, self.mount_quat))


class SimBackend:
    """The plain-MuJoCo G1 (:class:`humi.deploy.sim.SimulatedG1`), gains as commanded. With a
    ``tracker`` and its ``localiser`` the pelvis pose and base velocity are the calibrated
    tracker's and the IMU's, as on the real robot; without, the simulator's own."""

    def __init__(self, sim, joint_pos: np.ndarray, base_pos: np.ndarray,
                 base_quat: np.ndarray, tracker: SimTracker | None = None,
                 localiser: Localiser | None = None) -> None:
        self.sim = sim
        self.joint_names = sim.joint_names
        sim.reset(joint_pos, base_pos, base_quat)
        self._gains: tuple[np.ndarray, np.ndarray] | None = None
        self.tracker, self.localiser = tracker, localiser
        if (tracker is None) != (localiser is None):
            raise InputError("a simulated pelvis tracker needs its calibration, and back")

    def read(self, now: float) -> RobotState:
        state = self.sim.state(time=now)
        if self.localiser is not None:
            # The simulator's pelvis orientation stands in for the IMU's estimate.
            pos, quat, vel = self.localiser(now, *self.tracker(), imu_quat=state.base_quat)
            state.base_pos, state.base_quat, state.imu_lin_vel = pos, quat, vel
        return state

    def imu_quat(self) -> np.ndarray:
        """The simulator's pelvis orientation stands in for the IMU's estimate."""
        return self.sim.data.xquat[self.sim.pelvis].copy()

    def idle(self) -> bool:
        """Before the first resume the simulated robot hangs still (no physics step), as a
        real one waits on its gantry."""
        return True

    def send(self, targets: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        if self._gains is None or not (np.array_equal(self._gains[0], kp)
                                       and np.array_equal(self._gains[1], kd)):
            self.sim.set_gains(kp, kd)
            self._gains = (np.array(kp), np.array(kd))
        self.sim.step(targets)

    def close(self) -> None:
        pass


def _motion_switcher():
    """Unitree's motion-switcher RPC client: the SDK's own where it has one (the GitHub
    releases), else the same calls on the SDK's RPC base (PyPI's 1.0.1 lacks the module).
    Service ``motion_switcher``, API 1.0.0.1: 1001 check mode, 1003 release mode, as in
    Unitree's SDK; not run against a robot here."""
    try:
        from unitree_sdk2py.comm.motion_switcher.motion_switcher_client import (
            MotionSwitcherClient,
        )
    except ImportError:
        import json

        from unitree_sdk2py.rpc.client import Client

        class MotionSwitcherClient(Client):
            def __init__(self) -> None:
                super().__init__("motion_switcher", False)

            def Init(self) -> None:  # noqa: N802 (the SDK's naming)
                self._SetApiVerson("1.0.0.1")
                self._RegistApi(1001, 0)
                self._RegistApi(1003, 0)

            def CheckMode(self):  # noqa: N802
                code, data = self._Call(1001, json.dumps({}))
                return code, (json.loads(data) if code == 0 and data else None)

            def ReleaseMode(self):  # noqa: N802
                code, _ = self._Call(1003, json.dumps({}))
                return code, None

    client = MotionSwitcherClient()
    client.SetTimeout(5.0)
    client.Init()
    return client


PoseSource = Callable[[], tuple[np.ndarray, np.ndarray]]
"""Returns the pelvis position (3,) and wxyz orientation (4,) in the world (the pelvis
tracker, in the floor tracker's z = 0 frame)."""


class UnitreeBackend:
    """The real G1 over DDS: Unitree's motion mode released first, then ``rt/lowcmd``
    (PR mode, every motor enabled, CRC) and ``rt/lowstate`` (motors and the pelvis IMU).

    The student also needs the pelvis pose in the world, which the robot does not know: the
    pelvis tracker provides it (``pose_source``) through its calibration (``localiser``:
    heading and position from the tracker, roll and pitch from the IMU, the base linear
    velocity as the calibrated pelvis point's smoothed finite difference in the pelvis
    frame). Not run in this project (no robot, no SDK in the test environment).
    """

    def __init__(self, joint_names: list[str], network_interface: str,
                 pose_source: PoseSource, localiser: Localiser | None = None,
                 release_motion_mode: bool = True) -> None:
        """``localiser``: the pelvis tracker's calibration applied with the IMU
        (:mod:`humi.deploy.localisation`); without one the raw tracker pose is used.
        ``release_motion_mode=False`` only reads the robot (``humi calibrate robot``, while
        Unitree's own controller keeps it standing); ``send`` is then refused."""
        try:
            from unitree_sdk2py.core.channel import (
                ChannelFactoryInitialize,
                ChannelPublisher,
                ChannelSubscriber,
            )
            from unitree_sdk2py.idl.default import unitree_hg_msg_dds__LowCmd_
            from unitree_sdk2py.idl.unitree_hg.msg.dds_ import LowCmd_, LowState_
            from unitree_sdk2py.utils.crc import CRC
        except ImportError as exc:
            raise MissingDependencyError(f"the unitree backend needs Unitree's SDK: pip install "
                            f"'humi[robot]' ({exc})") from None
        self.joint_names = list(joint_names)
        self.pose_source = pose_source
        self.localiser = localiser or Localiser(PelvisTrackerCalibration(
            [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], 0.0, tracker="uncalibrated"))
        self._fuse_imu = localiser is not None
        ChannelFactoryInitialize(0, network_interface)
        self.commanding = release_motion_mode
        for _ in range(20 if release_motion_mode else 0):
            # Release Unitree's locomotion so low-level commands take effect.
            switcher = getattr(self, "_switcher", None) or _motion_switcher()
            self._switcher = switcher
            _, result = switcher.CheckMode()
            if not result or not result.get("name"):
                break
            switcher.ReleaseMode()
            time.sleep(0.5)
        else:
            if release_motion_mode:
                raise InputError("Unitree's motion mode did not release; stop it from the app")
        self._crc = CRC()
        self._cmd = unitree_hg_msg_dds__LowCmd_()
        self._lock = threading.Lock()
        self._low_state = None
        self._publisher = ChannelPublisher("rt/lowcmd", LowCmd_)
        self._publisher.Init()
        self._subscriber = ChannelSubscriber("rt/lowstate", LowState_)
        self._subscriber.Init(self._on_state, 10)
        deadline = time.monotonic() + 3.0
        while self._low_state is None:
            if time.monotonic() > deadline:
                raise InputError("no rt/lowstate from the robot in 3 s (network interface?)")
            time.sleep(0.01)

    def _on_state(self, message) -> None:
        with self._lock:
            self._low_state = message

    def idle(self) -> bool:
        """The real robot is held on PD while it waits (the node sends its posture)."""
        return False

    def imu_quat(self) -> np.ndarray:
        """The IMU's orientation estimate (wxyz, as rt/lowstate reports it)."""
        with self._lock:
            return np.array(self._low_state.imu_state.quaternion, float)

    def read(self, now: float) -> RobotState:
        with self._lock:
            low = self._low_state
        n = len(self.joint_names)
        q = np.array([low.motor_state[i].q for i in range(n)])
        dq = np.array([low.motor_state[i].dq for i in range(n)])
        gyro = np.array(low.imu_state.gyroscope, float)
        imu = np.array(low.imu_state.quaternion, float) if self._fuse_imu else None
        pos, quat, vel = self.localiser(now, *self.pose_source(), imu_quat=imu)
        return RobotState(time=now, joint_pos=q, joint_vel=dq, imu_lin_vel=vel,
                          imu_ang_vel=gyro, base_pos=pos, base_quat=quat)

    def send(self, targets: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        if not self.commanding:
            raise InputError("this unitree backend only reads the robot (motion mode kept)")
        cmd = self._cmd
        with self._lock:
            cmd.mode_machine = self._low_state.mode_machine
        cmd.mode_pr = 0  # pitch/roll ankle mode, the order of the MJCF joints
        for i in range(len(self.joint_names)):
            m = cmd.motor_cmd[i]
            m.mode, m.q, m.dq, m.tau = 1, float(targets[i]), 0.0, 0.0
            m.kp, m.kd = float(kp[i]), float(kd[i])
        cmd.crc = self._crc.Crc(cmd)
        self._publisher.Write(cmd)

    def close(self) -> None:
        pass
