"""A MuJoCo model of the G1 addressed by joint and body names: what the robot's computer
computes forward kinematics (and, in simulation, physics) with.

Two sources, one interface:

* :meth:`KinematicModel.from_robot`: humi's :class:`~humi.robot.G1Robot` (mjlab's G1 file
  with the gripper TCP sites; names as they are);
* :meth:`KinematicModel.from_xml`: the mesh-free training scene that an exported policy
  carries (:func:`humi.lowlevel.scene.mesh_free_scene_xml`; the robot's names behind the
  scene's ``robot/`` prefix). Nothing of mjlab is read.

The floating base is the model's free joint: :math:`q = [\\,p_b,\\; q_b,\\; \\ldots\\,]` at
that joint's ``qpos`` address, the hinges at theirs.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from humi.errors import InputError


@dataclass
class KinematicModel:
    """An ``MjModel`` with the robot's names behind ``prefix``."""

    model: mujoco.MjModel
    prefix: str = ""

    @classmethod
    def from_xml(cls, xml: str, prefix: str = "") -> KinematicModel:
        """Compile an MJCF string (asset-free: the exported scene has no meshes)."""
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise InputError(f"the robot model does not compile: {exc}") from None
        return cls(model, prefix)

    @classmethod
    def from_robot(cls, robot=None) -> KinematicModel:
        """humi's G1 (:func:`humi.robot.default_robot` when None)."""
        if robot is None:
            from humi.robot.g1 import default_robot

            robot = default_robot()
        return cls(robot.model, "")

    def body_id(self, name: str) -> int:
        try:
            return int(self.model.body(self.prefix + name).id)
        except KeyError:
            raise InputError(f"the robot model has no body {name!r}") from None

    def joint_qpos_adr(self, names) -> np.ndarray:
        """``qpos`` addresses of hinge joints by name."""
        try:
            return np.array([self.model.joint(self.prefix + n).qposadr[0] for n in names])
        except KeyError as exc:
            raise InputError(f"the robot model has no joint {exc}") from None

    @functools.cached_property
    def base_qpos_adr(self) -> int:
        """The free joint's first ``qpos`` address."""
        m = self.model
        free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if len(free) != 1:
            raise InputError(f"the robot model has {len(free)} free joints; expected one")
        return int(m.jnt_qposadr[free[0]])

    def qpos(self, joint_adr: np.ndarray, joint_pos: np.ndarray, base_pos: np.ndarray,
             base_quat: np.ndarray) -> np.ndarray:
        """Full ``qpos``: the joints at ``joint_adr`` and the floating base (wxyz)."""
        q = np.zeros(self.model.nq)
        b = self.base_qpos_adr
        q[b:b + 3], q[b + 3:b + 7] = base_pos, base_quat
        q[joint_adr] = joint_pos
        return q
