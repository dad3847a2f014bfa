"""What the 50 Hz loop drives: a simulated G1 or the real one, behind one interface.

A backend ``read(now)`` returns the :class:`~humi.deploy.controller.RobotState` and
``send(targets, kp, kd)`` commands joint position targets with PD gains for the next control
period. ``sim`` advances the plain-MuJoCo G1 by one control period per ``send`` (the loop
paces it to the wall clock); ``unitree`` (:mod:`humi.deploy.unitree`) publishes
``rt/lowcmd`` and reads ``rt/lowstate`` over DDS (the ``robot`` extra).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from humi.deploy.controller import RobotState
from humi.deploy.localisation import Localiser
from humi.errors import InputError


class Backend(Protocol):
    """What the low-level node and ``humi calibrate robot`` need of a robot."""

    joint_names: list[str]

    def read(self, now: float) -> RobotState:
        """The robot's state at ``now`` (the shared clock), in ``joint_names`` order; one
        the backend cannot vouch for (stale, non-finite, the wrong robot) carries its
        ``fault``, and the node holds the last good posture."""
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
