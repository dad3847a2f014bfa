"""HuMI's UMI-style gripper and its GoPro on the G1's wrists, as simulated bodies.

The paper's gripper (appendix "Gripper Design") replaces the stock rubber hand: a printed
housing with UMI's fingers and camera mount, bolted to the wrist through the original screw
interface, whose master gear mates with the wrist-yaw motor's spline. So the housing and the
GoPro ride on the fixed side of that motor, the wrist-pitch link, and only the gear and
fingers turn with the wrist-yaw joint (the gripper drive, :data:`GRIPPER_GEAR_RAD_PER_M`).

:func:`add_umi_grippers` edits a G1 ``MjSpec`` accordingly: the rubber-hand meshes go; each
wrist-pitch link gets two visual boxes (``{side}_umi_gripper_housing``, ``{side}_gopro``) and
their mass in its inertia (:func:`rigid_union`); the wrist-yaw link keeps its stock inertia
for the gear and fingers, and its hand capsule becomes the fingers' collision geometry, reaching
the TCP (:func:`fit_finger_collision`, which the IK's model uses too). No
body is added, so the robot's body list, and with it every motion file's layout, is the
stock one. The training scene (:func:`humi.lowlevel.task.humi_tracking_env_cfg`) and the
deployment's :class:`humi.deploy.sim.SimulatedG1` both build the robot this way; the
kinematic model of the IK and the preview needs no masses and is unchanged.

The masses are estimates until weighed: put the housing (with fingers, gear and screws) and
the camera (with its battery, Media Mod and cable) on a kitchen scale and set the fields of
:class:`UmiGripperBody`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from humi.geometry import matrix_to_quat, quat_to_matrix

# The gripper TCP (the point between the fingertips) in *_wrist_yaw_link, axes as the link's:
# the HuMI authors' own model of their gripper on the G1 (OpenHLM's
# g1_description/g1_29dof_rev_1_0.xml, the `*_hand_site` of the body whose mesh is
# `*_umi_gripper.STL`): 0.235 m out along the forearm axis (+x) and 4.25 cm below it (-z), the
# fingers hanging under the wrist as UMI's do beneath the camera. One definition for the
# robot model, the IK, the imports and exports of that pipeline's data and the simulated
# gripper's mass (:func:`fit_finger_collision`). A differently built gripper passes its measured
# TCP in G1Config.
DEFAULT_GRIPPER_TCP_OFFSET: tuple[float, float, float] = (0.235, 0.0, -0.0425)
FINGER_COLLISION_START = (0.07, 0.0, 0.0)
"""Where the fingers' collision capsule starts in the wrist-yaw link (the stock hand
capsule's start, at the flange side of the gear)."""
FINGER_COLLISION_RADIUS = 0.03
"""The capsule's radius: the fingers' half-width with the finger pads (UMI's fingers)."""


def fit_finger_collision(spec: mujoco.MjSpec, tcp: tuple[float, float, float] = (
        DEFAULT_GRIPPER_TCP_OFFSET), prefix: str = "") -> mujoco.MjSpec:
    """Each ``{side}_hand_collision`` capsule from :data:`FINGER_COLLISION_START` to the TCP:
    the gripper's fingers reach there, so the IK keeps them, not the rubber hand's 0.15 m,
    out of the body (edited and returned)."""
    for side in SIDES:
        geom = spec.geom(f"{prefix}{side}_hand_collision")
        geom.fromto = [*FINGER_COLLISION_START, *tcp]
        geom.size = [FINGER_COLLISION_RADIUS, 0.0, 0.0]
    return spec


SIDES = ("left", "right")

GRIPPER_MAX_WIDTH_M: float = 0.1
"""The widest finger opening the drive commands, metres (UMI's fingers open about 0.1 m)."""

GRIPPER_GEAR_RAD_PER_M: float = 15.0
r"""The gripper drive's gear: wrist-yaw radians per metre of finger opening, so that
:math:`q = q_{closed} + k\,w` (:class:`humi.robot.GripperTransmission`). 15 rad/m (0.1 m open
at 1.5 rad, inside the joint's ±1.614 rad) is a placeholder until measured. To measure it on
the robot: hold the wrist-yaw joint at two angles :math:`q_1, q_2` (e.g. 0.3 and 1.2 rad),
measure the finger gap :math:`w_1, w_2` at the TCP with calipers (or read it with
``humi gripper-width`` on a clip from the gripper's own GoPro, which sees the finger tags),
and set :math:`k = (q_2 - q_1) / (w_2 - w_1)`. The closed angle is where the fingers touch."""


@dataclass(frozen=True)
class GripperTransmission:
    r"""Gripper width to wrist-yaw angle through the drive's gear:
    :math:`q = q_{closed} + w / w_{max}\,(q_{open} - q_{closed})`, i.e. a slope of
    :data:`GRIPPER_GEAR_RAD_PER_M` by default."""

    max_width: float = GRIPPER_MAX_WIDTH_M
    closed_angle: float = 0.0
    open_angle: float = GRIPPER_GEAR_RAD_PER_M * GRIPPER_MAX_WIDTH_M

    def angle(self, width):
        """Wrist-yaw angle(s) for width(s) in metres (clipped to [0, max_width]); numpy or
        torch."""
        w = width.clamp(0.0, self.max_width) if hasattr(width, "clamp") else np.clip(
            width, 0.0, self.max_width)
        return self.closed_angle + w / self.max_width * (self.open_angle - self.closed_angle)


@dataclass(frozen=True)
class UmiGripperBody:
    """Mass and layout of one gripper, in its wrist-pitch link's frame (metres, kg)."""

    housing_mass: float = 0.35
    """The printed housing with fingers, gear train and tracker-free top cover: an estimate
    (UMI's printed gripper, without the trigger and spring)."""
    housing_pos: tuple[float, float, float] = (0.16, 0.0, -0.02)
    """Centre of the housing: midway between the wrist-yaw flange (0.046 m out in this
    frame) and the TCP (:data:`humi.robot.DEFAULT_GRIPPER_TCP_OFFSET` in the wrist-yaw link:
    0.281 m out, 4.25 cm below the axis here)."""
    housing_half_size: tuple[float, float, float] = (0.06, 0.045, 0.03)
    camera_mass: float = 0.23
    """A GoPro HERO10 Black with battery (153 g, GoPro's figure) in its Media Mod with the
    HDMI cable's first stretch (about 80 g, an estimate)."""
    camera_pos: tuple[float, float, float] = (0.08, 0.0, 0.07)
    """The GoPro's optical centre: behind and above the fingers, looking along the gripper
    (+x), as UMI mounts it. The simulated wrist cameras sit here."""
    camera_half_size: tuple[float, float, float] = (0.017, 0.036, 0.025)
    """HERO10 Black: 33.6 mm deep (along the view), 71.8 mm wide, 50.8 mm tall."""


def add_umi_grippers(spec: mujoco.MjSpec, body: UmiGripperBody | None = None,
                     prefix: str = "") -> mujoco.MjSpec:
    """Swap the G1's rubber hands for HuMI's grippers in ``spec`` (edited and returned);
    ``prefix`` is the robot's name prefix in a scene (``robot/``)."""
    body = body or UmiGripperBody()
    for geom in list(spec.geoms):
        if geom.meshname.endswith("_rubber_hand"):
            spec.delete(geom)
    for mesh in list(spec.meshes):
        if mesh.name.endswith("_rubber_hand"):
            spec.delete(mesh)
    for side in SIDES:
        link = spec.body(f"{prefix}{side}_wrist_pitch_link")
        parts = [(link.mass, np.array(link.ipos), _inertia_matrix(link.inertia, link.iquat))]
        for name, pos, half, mass, rgba in (
                ("umi_gripper_housing", body.housing_pos, body.housing_half_size,
                 body.housing_mass, (0.15, 0.15, 0.15, 1.0)),
                ("gopro", body.camera_pos, body.camera_half_size, body.camera_mass,
                 (0.05, 0.05, 0.05, 1.0))):
            link.add_geom(name=f"{prefix}{side}_{name}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          pos=list(pos), size=list(half), contype=0, conaffinity=0,
                          density=0, group=2, rgba=list(rgba))
            parts.append((mass, np.array(pos, float), box_inertia(mass, half)))
        mass, com, inertia = rigid_union(parts)
        moments, axes = np.linalg.eigh(inertia)
        if np.linalg.det(axes) < 0:
            axes[:, 0] = -axes[:, 0]
        link.mass, link.ipos = mass, com
        link.inertia, link.iquat = moments, matrix_to_quat(axes)
    return fit_finger_collision(spec, prefix=prefix)


def box_inertia(mass: float, half_size: tuple[float, float, float]) -> np.ndarray:
    r"""A solid box's inertia about its centre: :math:`I = \tfrac{m}{3}\,\mathrm{diag}(b^2 +
    c^2, a^2 + c^2, a^2 + b^2)` for half sides :math:`a, b, c`."""
    a2, b2, c2 = np.square(half_size)
    return mass / 3.0 * np.diag([b2 + c2, a2 + c2, a2 + b2])


def rigid_union(parts: list[tuple[float, np.ndarray, np.ndarray]]
                ) -> tuple[float, np.ndarray, np.ndarray]:
    r"""Mass, centre of mass and inertia (about that centre) of rigidly joined parts, each
    ``(m_i, c_i, I_i)`` with :math:`I_i` about :math:`c_i`, all in one frame:
    :math:`m = \sum m_i`, :math:`c = \sum m_i c_i / m`, and by the parallel-axis theorem
    :math:`I = \sum I_i + m_i (\lVert d_i \rVert^2 E - d_i d_i^\top)`, :math:`d_i = c_i - c`."""
    mass = float(sum(m for m, _, _ in parts))
    com = sum(m * np.asarray(c, float) for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        d = np.asarray(c, float) - com
        inertia += i + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def _inertia_matrix(moments, iquat) -> np.ndarray:
    """A body's inertia matrix in its own frame from MuJoCo's principal moments and axes."""
    r = quat_to_matrix(np.asarray(iquat, float))
    return r @ np.diag(np.asarray(moments, float)) @ r.T


def umi_gripper_bodies(prefix: str = "") -> tuple[str, ...]:
    """The bodies that carry the grippers (for the end-effector mass randomisation): the
    wrist-pitch links with the housings and cameras, the wrist-yaw links with the gear and
    fingers."""
    return tuple(f"{prefix}{side}_{part}" for side in SIDES
                 for part in ("wrist_pitch_link", "wrist_yaw_link"))
