"""A simulated G1 in plain MuJoCo on the CPU (not MuJoCo Warp): the sim-to-sim check and
the deployment runtime's ``sim`` backend.

The model is the one training simulates (:mod:`humi.lowlevel.scene`): on the workstation
compiled by mjlab's scene builder, meshes included; from an exported policy
(:meth:`SimulatedG1.from_policy`) the mesh-free copy the file carries, which needs no mjlab.
It is stepped with ``mujoco.mj_step``. The joints are driven by MuJoCo position actuators whose
gains are set from the policy's metadata (stiffness, damping), as the real robot's built-in
PD is: :math:`\\tau = k_p (q^* - q) - k_d \\dot q`, clipped to the actuators' force range.
One control step holds the targets for ``decimation`` physics steps (4: 50 Hz control).
"""

from __future__ import annotations

import atexit
import sys

import mujoco
import numpy as np

from humi.deploy.controller import RobotState
from humi.errors import InputError, MissingDependencyError
from humi.lowlevel.scene import PREFIX, WRIST_CAMERA_FOVY, WRIST_CAMERAS

__all__ = ["PREFIX", "WRIST_CAMERAS", "SimulatedG1"]


class SimulatedG1:
    """One G1, stepped at the physics rate, read as the real robot is (:class:`RobotState`)."""

    def __init__(self, joint_names: list[str], stiffness: np.ndarray | None = None,
                 damping: np.ndarray | None = None,
                 scene: tuple[mujoco.MjModel, int] | None = None) -> None:
        """``scene``: the model and its control decimation; the training scene compiled by
        mjlab (:func:`humi.lowlevel.scene.compile_scene`) when None."""
        if scene is None:
            from humi.lowlevel.scene import compile_scene

            scene = compile_scene()
        self.model, self.decimation = scene
        m = self.model
        self.data = mujoco.MjData(m)
        self.joint_names = list(joint_names)
        try:
            joints = [m.joint(PREFIX + n) for n in self.joint_names]
        except KeyError as exc:
            raise InputError(f"the simulated G1 has no joint {exc}") from None
        self.qpos_adr = np.array([j.qposadr[0] for j in joints])
        self.dof_adr = np.array([j.dofadr[0] for j in joints])
        by_joint = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)}
        self.actuator = np.array([by_joint[j.id] for j in joints])
        if stiffness is not None:
            self.set_gains(np.asarray(stiffness, float), np.asarray(damping, float))
        self.pelvis = m.body(PREFIX + "pelvis").id
        self._imu_lin = m.sensor(PREFIX + "imu_lin_vel")
        self._imu_ang = m.sensor(PREFIX + "imu_ang_vel")
        self.physics_dt = float(m.opt.timestep)
        self.control_dt = self.physics_dt * self.decimation
        self._renderer = None

    @classmethod
    def from_policy(cls, meta: dict) -> SimulatedG1:
        """The G1 of an exported policy's metadata: its robot model when the file carries one
        (no mjlab needed), the training scene otherwise; its joints and gains."""
        carried = meta.get("robot_model")
        scene = None
        if carried is not None:
            from humi.lowlevel.policy_metadata import robot_model

            scene = (robot_model(meta).model, int(carried["decimation"]))
        return cls(meta["joint_names"], meta["joint_stiffness"], meta["joint_damping"], scene)

    @classmethod
    def for_tracker(cls, controller) -> SimulatedG1:
        """The training scene (HuMI's grippers and GoPros, compiled by mjlab) for a released
        tracker (:class:`humi.deploy.tracker.controller.TrackerController`): its joints, its
        gains and its torque limits."""
        sim = cls(controller.joint_names, controller.stiffness, controller.damping)
        sim.limit_torques(controller.torque_limits)
        return sim

    def set_gains(self, stiffness: np.ndarray, damping: np.ndarray) -> None:
        """Position actuators with :math:`k_p`, :math:`k_d` per joint."""
        m = self.model
        for i, a in enumerate(self.actuator):
            m.actuator_gainprm[a, 0] = stiffness[i]
            m.actuator_biasprm[a, 1] = -stiffness[i]
            m.actuator_biasprm[a, 2] = -damping[i]

    def limit_torques(self, limits: np.ndarray) -> None:
        """Clip each joint's actuator force to ``limits`` (N m) where that is below the
        motor's own limit (a controller's torque clip, as TWIST2's sim2sim applies it)."""
        m = self.model
        for i, a in enumerate(self.actuator):
            limit = min(float(m.actuator_forcerange[a, 1]), float(limits[i]))
            m.actuator_forcerange[a] = (-limit, limit)
            m.actuator_forcelimited[a] = 1

    def reset(self, joint_pos: np.ndarray, base_pos: np.ndarray, base_quat: np.ndarray,
              joint_vel: np.ndarray | None = None) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:3] = base_pos
        d.qpos[3:7] = base_quat
        d.qpos[self.qpos_adr] = joint_pos
        if joint_vel is not None:
            d.qvel[self.dof_adr] = joint_vel
        d.ctrl[self.actuator] = joint_pos
        mujoco.mj_forward(self.model, d)

    def step(self, joint_targets: np.ndarray) -> None:
        """Hold ``joint_targets`` for one control step."""
        self.data.ctrl[self.actuator] = joint_targets
        for _ in range(self.decimation):
            mujoco.mj_step(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def state(self, time: float | None = None) -> RobotState:
        d = self.data
        return RobotState(
            time=self.time if time is None else time,
            joint_pos=d.qpos[self.qpos_adr].copy(), joint_vel=d.qvel[self.dof_adr].copy(),
            imu_lin_vel=d.sensordata[self._imu_lin.adr[0]:self._imu_lin.adr[0] + 3].copy(),
            imu_ang_vel=d.sensordata[self._imu_ang.adr[0]:self._imu_ang.adr[0] + 3].copy(),
            base_pos=d.xpos[self.pelvis].copy(), base_quat=d.xquat[self.pelvis].copy())

    def set_pose(self, state: RobotState) -> None:
        """Put the model in a reported state (kinematics only): a mirror of another robot."""
        d = self.data
        d.qpos[:3], d.qpos[3:7] = state.base_pos, state.base_quat
        d.qpos[self.qpos_adr] = state.joint_pos
        mujoco.mj_kinematics(self.model, d)

    def wrist_images(self, size: int = 224, fov_deg: float = WRIST_CAMERA_FOVY
                     ) -> list[np.ndarray]:
        """The two wrist cameras' RGB frames, ``size`` square across ``fov_deg``; needs an
        OpenGL backend."""
        renderer = getattr(self, "_camera_renderer", None)
        if renderer is None or renderer.height != size:
            if renderer is not None:
                renderer.close()
            try:
                self._camera_renderer = mujoco.Renderer(self.model, size, size)
            except Exception as exc:  # no EGL/OSMesa/GLFW
                self._camera_renderer = None
                raise MissingDependencyError(f"the simulated wrist cameras need an OpenGL "
                                             "backend (set "
                                f"MUJOCO_GL=egl or osmesa): {exc}") from None
            atexit.register(self.close)  # before the GL library's own exit handler
        out = []
        for name in WRIST_CAMERAS:
            self.model.camera(name).fovy[0] = fov_deg
            self._camera_renderer.update_scene(self.data, camera=name)
            # No shadow maps or reflections: on a CPU (Mesa) they cost 6x the frame, and the
            # policy's view does not depend on them.
            self._camera_renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self._camera_renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            out.append(self._camera_renderer.render().copy())
        return out

    def close(self) -> None:
        """Release the renderers (also done at exit, while the GL library still runs)."""
        for name in ("_camera_renderer", "_renderer"):
            renderer = getattr(self, name, None)
            if renderer:
                renderer.close()
            setattr(self, name, None if renderer is not False else False)

    def render(self, width: int = 640, height: int = 480) -> np.ndarray | None:
        """An RGB frame following the pelvis, or None where no GL backend works."""
        if self._renderer is False:
            return None
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, height, width)
            except Exception as exc:  # no EGL/OSMesa/GLFW: MuJoCo raises various errors
                print(f"humi: no GL backend for video ({exc}); rendering skipped",
                      file=sys.stderr)
                self._renderer = False
                return None
            atexit.register(self.close)
            self._camera = mujoco.MjvCamera()
            self._camera.distance, self._camera.elevation, self._camera.azimuth = 3.0, -15, 135
        self._camera.lookat[:] = self.data.xpos[self.pelvis]
        self._renderer.update_scene(self.data, self._camera)
        return self._renderer.render()
