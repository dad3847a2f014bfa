r"""A G1 whose actuators are motors, driven as TWIST2's sim2sim drives its model.

TWIST2 checks its tracker in its own MuJoCo model (``assets/g1/g1_sim2sim_29dof.xml``: motor
actuators, no grippers) at 1 kHz, computing the PD in torque at every physics step,

.. math:: \tau = \mathrm{clip}\big(k_p (q^* - q) - k_d \dot q,\; \pm\tau_{max}\big),

with the targets held for a control period. :class:`TorqueG1` is that, read as humi reads a
robot (:class:`humi.deploy.controller.RobotState`), so the same controller and motions run in
both simulators (``bench/tracker.py``: falls, joint and TCP error side by side with humi's
:class:`humi.deploy.sim.SimulatedG1`, whose position actuators and 200 Hz physics carry
mjlab's armature and HuMI's grippers and GoPros).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from humi.deploy.controller import RobotState
from humi.errors import InputError
from humi.geometry import quat_conjugate, quat_rotate


class TorqueG1:
    """A 29-joint G1 MJCF with motor actuators in joint order, stepped at ``physics_dt``."""

    def __init__(self, xml: str | Path, joint_names: list[str], torque_limits: np.ndarray,
                 physics_dt: float = 0.001, control_dt: float = 0.02) -> None:
        try:
            self.model = mujoco.MjModel.from_xml_path(str(xml))
        except ValueError as exc:
            raise InputError(f"{xml}: MuJoCo cannot load it ({exc})") from None
        m = self.model
        m.opt.timestep = physics_dt
        self.data = mujoco.MjData(m)
        try:
            joints = [m.joint(n) for n in joint_names]
        except KeyError as exc:
            raise InputError(f"{xml}: no joint {exc}") from None
        self.joint_names = list(joint_names)
        self.qpos_adr = np.array([j.qposadr[0] for j in joints])
        self.dof_adr = np.array([j.dofadr[0] for j in joints])
        by_joint = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)}
        if any(j.id not in by_joint for j in joints):
            raise InputError(f"{xml}: not every joint has an actuator")
        self.actuator = np.array([by_joint[j.id] for j in joints])
        self.torque_limits = np.asarray(torque_limits, float)
        self.physics_dt, self.control_dt = physics_dt, control_dt
        self.decimation = max(1, round(control_dt / physics_dt))
        self.pelvis = m.body("pelvis").id
        self._kp = self._kd = np.zeros(len(joints))

    def set_gains(self, stiffness: np.ndarray, damping: np.ndarray) -> None:
        self._kp, self._kd = np.asarray(stiffness, float), np.asarray(damping, float)

    def reset(self, joint_pos: np.ndarray, base_pos: np.ndarray, base_quat: np.ndarray
              ) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:3], d.qpos[3:7] = base_pos, base_quat
        d.qpos[self.qpos_adr] = joint_pos
        mujoco.mj_forward(self.model, d)

    def step(self, joint_targets: np.ndarray) -> None:
        """Hold ``joint_targets`` for one control period, the PD in torque each physics step."""
        d = self.data
        for _ in range(self.decimation):
            q, dq = d.qpos[self.qpos_adr], d.qvel[self.dof_adr]
            tau = self._kp * (joint_targets - q) - self._kd * dq
            d.ctrl[self.actuator] = np.clip(tau, -self.torque_limits, self.torque_limits)
            mujoco.mj_step(self.model, d)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def state(self, time: float | None = None) -> RobotState:
        """The free joint's pose and body-frame angular velocity stand in for the pelvis
        tracker and the gyro (their code reads the same)."""
        d = self.data
        return RobotState(
            time=self.time if time is None else time,
            joint_pos=d.qpos[self.qpos_adr].copy(), joint_vel=d.qvel[self.dof_adr].copy(),
            imu_lin_vel=quat_rotate(quat_conjugate(d.qpos[3:7]), d.qvel[:3]),
            imu_ang_vel=d.qvel[3:6].copy(),
            base_pos=d.qpos[:3].copy(), base_quat=d.qpos[3:7].copy())
