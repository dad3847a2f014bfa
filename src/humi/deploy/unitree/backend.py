"""The G1 over DDS: ``rt/lowstate`` in, ``rt/lowcmd`` out, on humi's own message types.

Joint ``i`` of humi's G1 (MJCF order) is motor ``i`` of the ``unitree_hg`` messages
(Unitree's ``g1_joint_index_dds.md``, 29-DoF table, ``mode_pr`` 0). Each command enables
motors 0-28 (``mode`` 1) with ``q`` the target, ``dq`` and ``tau`` 0, ``kp`` and ``kd`` the
controller's gains, and carries ``mode_machine`` 5 (the G1 29-DoF) and its CRC
(:mod:`humi.deploy.unitree.crc`); motors 29-34 stay off.

What the state may not be, each a :attr:`RobotState.fault`, on which the node holds the last
good posture on PD (damped, blending to the stance; never a jump) and says why in one line:

- older than :attr:`UnitreeBackend.stale_s` (0.1 s: five control periods): the link is down;
- non-finite anywhere humi reads it;
- another ``mode_machine`` than the robot's (a G1 that is not the 29-DoF is refused before any
  command, at the first state);
- on the robot, a CRC that does not match.

The node decides at 50 Hz; the motors' PD runs on the robot's drivers, from the newest
command. Unitree's own code publishes at 500 Hz, and Unitree's MuJoCo simulator recomputes
each motor's PD torque only when a command arrives (its bridge: ``tau + kp (q - q_meas) +
kd (dq - dq_meas)`` on arrival, held until the next). So the backend re-publishes the newest
command at :attr:`UnitreeBackend.resend_hz` (500 Hz, Unitree's rate; at 200 Hz the G1 falls in
their simulator) from a thread of its own, the bytes serialised once per command
(:class:`~humi.deploy.unitree.channel.Repeater`); the targets change only at the node's
ticks.

The pelvis pose in the world comes from the pelvis tracker (``pose_source``, through its
calibration); against Unitree's MuJoCo simulator (``simulator=True``) from the simulator's
``rt/sportmodestate`` (the pelvis IMU site's position and velocity) with the IMU's
orientation. The simulator also has no motion switcher and reports ``mode_machine`` 0.
"""

from __future__ import annotations

import re
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from humi.deploy.controller import RobotState
from humi.deploy.localisation import Localiser, PelvisTrackerCalibration
from humi.deploy.unitree import channel
from humi.deploy.unitree.crc import low_cmd_crc, low_state_crc
from humi.deploy.unitree.messages import (
    G1_MOTORS,
    MODE_MACHINE_G1_29DOF,
    MODE_MACHINE_UNITREE_MUJOCO,
    MODE_PR,
    MOTOR_ENABLE,
    LowCmd,
    LowState,
    SportModeState,
)
from humi.deploy.unitree.motion_switcher import MotionSwitcher
from humi.errors import InputError

PoseSource = Callable[[], tuple[np.ndarray, np.ndarray]]
"""Returns the pelvis position (3,) and wxyz orientation (4,) in the world (the pelvis
tracker, in the floor tracker's z = 0 frame)."""

ROBOT_DOMAIN = 0
"""The G1's DDS domain."""
SIMULATOR_DOMAIN = 1
"""Unitree's MuJoCo simulator's (its ``config.py``)."""


class UnitreeBackend:
    """The G1 (or Unitree's MuJoCo simulator of it) behind humi's backend interface."""

    stale_s = 0.1
    """A state older than this is a fault (s)."""
    resend_hz = 500.0
    """The newest command goes out this often to the robot (module doc)."""


    def __init__(self, joint_names: list[str], network_interface: str,
                 pose_source: PoseSource | None = None, localiser: Localiser | None = None,
                 release_motion_mode: bool = True, simulator: bool = False,
                 domain_id: int | None = None, state_timeout_s: float = 3.0,
                 switcher_timeout_s: float = 3.0) -> None:
        """``release_motion_mode=False`` only reads the robot (``humi calibrate robot``,
        while Unitree's own controller keeps it standing); ``send`` is then refused."""
        if len(joint_names) != G1_MOTORS:
            raise InputError(f"the unitree backend drives the G1's {G1_MOTORS} motors, not "
                             f"{len(joint_names)} joints")
        if pose_source is None and not simulator:
            raise InputError("the G1 does not know where its pelvis is: the unitree backend "
                             "needs the pelvis tracker (--pelvis-tracker)")
        self.joint_names = list(joint_names)
        self.simulator = simulator
        self.mode_machine = (MODE_MACHINE_UNITREE_MUJOCO if simulator
                             else MODE_MACHINE_G1_29DOF)
        self.pose_source = pose_source
        self.localiser = localiser or Localiser(PelvisTrackerCalibration(
            [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], 0.0, tracker="uncalibrated"))
        self._fuse_imu = localiser is not None
        domain = domain_id if domain_id is not None else (SIMULATOR_DOMAIN if simulator
                                                          else ROBOT_DOMAIN)
        dp = channel.participant(domain, network_interface)
        self._state = channel.LatestReader(dp, "rt/lowstate", LowState)
        self._odometry = (channel.LatestReader(dp, "rt/sportmodestate", SportModeState)
                          if simulator and pose_source is None else None)
        if not self._state.wait(state_timeout_s):
            raise InputError(f"no rt/lowstate in {state_timeout_s:g} s on {network_interface} "
                             f"(DDS domain {domain}): is the "
                             + ("simulator running?" if simulator else
                                "robot on and this its network interface?"))
        first, _ = self._state.latest()
        if first.mode_machine != self.mode_machine:
            raise InputError(self._machine_fault(first.mode_machine))
        self.commanding = release_motion_mode
        if release_motion_mode and not simulator:
            MotionSwitcher(dp, switcher_timeout_s).release()
        self._writer = (channel.Repeater(dp, "rt/lowcmd", LowCmd) if release_motion_mode
                        else None)
        self._said: set[str] = set()
        self.state_ages: list[float] = []
        """The age of the newest rt/lowstate at each read, s."""
        self.sent = 0
        self.published = 0
        self._latest: LowCmd | None = None
        self._stop = threading.Event()
        self._resender = None
        if self._writer is not None:
            self._resender = threading.Thread(target=self._resend, name="humi-lowcmd",
                                              daemon=True)
            self._resender.start()

    def _resend(self) -> None:
        period = 1.0 / self.resend_hz
        next_at = time.monotonic()
        while not self._stop.is_set():
            if self._latest is not None:
                self._writer.write_again()
                self.published += 1
            next_at += period
            self._stop.wait(max(0.0, next_at - time.monotonic()))

    def _machine_fault(self, value: int) -> str:
        return (f"rt/lowstate reports mode_machine {value}, not "
                + (f"Unitree's simulator's {self.mode_machine}" if self.simulator else
                   f"the G1 29-DoF's {self.mode_machine}: humi drives only the 29-DoF G1"))

    def _say(self, line: str) -> None:
        """Each fault's first occurrence, one line on stderr."""
        kind = re.sub(r"[\d.]+", "#", line)  # the same fault with other figures
        if kind not in self._said:
            self._said.add(kind)
            print(f"humi deploy lowlevel: {line}", file=sys.stderr)

    def idle(self) -> bool:
        """The robot is held on PD while it waits (the node sends its posture)."""
        return False

    def imu_quat(self) -> np.ndarray:
        """The IMU's orientation estimate (wxyz, as rt/lowstate reports it)."""
        sample, _ = self._state.latest()
        return np.array(sample.imu_state.quaternion, float)

    def _fault(self, low: LowState, age: float, values: list[np.ndarray]) -> str | None:
        if age > self.stale_s:
            return f"no rt/lowstate for {age:.2f} s (the link is down?): holding the posture"
        if low.mode_machine != self.mode_machine:
            return self._machine_fault(low.mode_machine)
        if not all(np.all(np.isfinite(v)) for v in values):
            return "rt/lowstate carries a non-finite value: holding the last good posture"
        if not self.simulator and low_state_crc(low) != low.crc:
            return "rt/lowstate's CRC does not match: holding the last good posture"
        return None

    def read(self, now: float) -> RobotState:
        low, arrived = self._state.latest()
        age = time.monotonic() - arrived
        if age > self.stale_s:
            # Samples that arrived while this process held the interpreter (a slow first
            # policy step) wait in DDS for the listener: let it run before calling it stale.
            self._state.wait_newer(arrived, 0.005)
            low, arrived = self._state.latest()
            age = time.monotonic() - arrived
        self.state_ages.append(age)
        n = G1_MOTORS
        q = np.array([low.motor_state[i].q for i in range(n)], float)
        dq = np.array([low.motor_state[i].dq for i in range(n)], float)
        gyro = np.array(low.imu_state.gyroscope, float)
        imu = np.array(low.imu_state.quaternion, float)
        fault = self._fault(low, age, [q, dq, gyro, imu])
        if self._odometry is not None:
            odo, _ = self._odometry.latest()
            from humi.geometry import quat_conjugate, quat_rotate

            pos = (np.array(odo.position, float) if odo is not None
                   else np.full(3, np.nan))
            vel_w = np.array(odo.velocity, float) if odo is not None else np.full(3, np.nan)
            quat, vel = imu, quat_rotate(quat_conjugate(imu), vel_w)
        else:
            pos, quat, vel = self.localiser(now, *self.pose_source(),
                                            imu_quat=imu if self._fuse_imu else None)
        return RobotState(time=now, joint_pos=q, joint_vel=dq, imu_lin_vel=vel,
                          imu_ang_vel=gyro, base_pos=pos, base_quat=quat, fault=fault)

    def send(self, targets: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        if self._writer is None:
            raise InputError("this unitree backend only reads the robot (motion mode kept)")
        targets, kp, kd = (np.asarray(a, float) for a in (targets, kp, kd))
        if not (np.all(np.isfinite(targets)) and np.all(np.isfinite(kp))
                and np.all(np.isfinite(kd))):
            self._say("refused to send a non-finite command (nothing sent)")
            return
        cmd = LowCmd(mode_pr=MODE_PR, mode_machine=self.mode_machine)
        for i in range(G1_MOTORS):
            m = cmd.motor_cmd[i]
            m.mode, m.q, m.dq, m.tau = MOTOR_ENABLE, float(targets[i]), 0.0, 0.0
            m.kp, m.kd = float(kp[i]), float(kd[i])
        cmd.crc = low_cmd_crc(cmd)
        self._writer.write(cmd)  # now, and then re-published by the thread
        self._latest = cmd
        self.sent += 1

    def link_stats(self) -> dict:
        """The age of the newest rt/lowstate at each read: median, p99 and max, ms."""
        if not self.state_ages:
            return {}
        ages = np.asarray(self.state_ages) * 1e3
        return {"lowstate_age_p50_ms": float(np.percentile(ages, 50)),
                "lowstate_age_p99_ms": float(np.percentile(ages, 99)),
                "lowstate_age_max_ms": float(ages.max()), "lowcmd_sent": self.sent,
                "lowcmd_published": self.sent + self.published}

    def close(self) -> None:
        """Stop re-publishing (the robot's drivers keep the last command)."""
        self._stop.set()
        if self._resender is not None:
            self._resender.join(timeout=1.0)
