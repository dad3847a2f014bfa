"""The training scene as one CPU MuJoCo model, and its mesh-free MJCF for the robot.

The scene is what the task simulates: mjlab's scene builder on the task's own scene (one G1
with HuMI's grippers, flat terrain) and solver options (200 Hz, implicit-fast, Newton), with
the two wrist cameras added. :func:`compile_scene` gives it to the workstation's simulator
(meshes included, for rendering); :func:`mesh_free_scene_xml` writes the same scene without
its visual meshes, options included, for ``humi export lowlevel`` to carry inside the policy
file. The mesh geoms are visual only (no contacts, zero density), so the mesh-free model has
the same bodies, inertias, joints, actuators, collision geometry and sensors: it simulates
the same motion, and the robot's computer needs neither mjlab nor its asset files
(:class:`humi.robot.KinematicModel` reads it there).

Importing this module does not import mjlab; building the scene does.
"""

from __future__ import annotations

import contextlib
import sys

import mujoco

from humi.camera import PinholeView
from humi.robot import UmiGripperBody

PREFIX = "robot/"
"""The robot's names in the scene (mjlab attaches the entity under its name)."""
WRIST_CAMERAS = ("left_wrist_camera", "right_wrist_camera")
WRIST_CAMERA_POS = UmiGripperBody().camera_pos
"""The GoPro on the gripper, in the wrist-pitch link (:class:`humi.robot.UmiGripperBody`)."""
WRIST_CAMERA_FOVY = PinholeView().fov_deg
"""Vertical field of view, deg: the dataset's pinhole view (humi.camera.PinholeView),
so the simulated cameras show what the processed frames show."""

OPTION_FIELDS = ("timestep", "integrator", "cone", "jacobian", "solver", "iterations",
                 "tolerance", "ls_iterations", "ls_tolerance", "ccd_iterations", "impratio",
                 "gravity", "disableflags", "enableflags")
"""The solver options mjlab applies to the compiled model, written back into the spec."""


def _scene() -> tuple[mujoco.MjSpec, mujoco.MjModel, int]:
    """The task's scene with the wrist cameras: its ``MjSpec`` (the options written back as
    mjlab sets them on the model), the model compiled from it with mjlab's options applied,
    and the control decimation."""
    from mjlab.scene import Scene

    from humi.lowlevel.task import humi_tracking_env_cfg

    cfg = humi_tracking_env_cfg(play=True)
    cfg.scene.num_envs = 1
    cfg.scene.sensors = ()  # contact sensors are for rewards, not for control
    with contextlib.redirect_stdout(sys.stderr):
        spec = Scene(cfg.scene, "cpu").spec
        for side, name in zip(("left", "right"), WRIST_CAMERAS, strict=True):
            # MuJoCo cameras look along their -z with +y up: x_cam = -y, y_cam = +z of the link.
            spec.body(f"{PREFIX}{side}_wrist_pitch_link").add_camera(
                name=name, pos=list(WRIST_CAMERA_POS), xyaxes=[0, -1, 0, 0, 0, 1],
                fovy=WRIST_CAMERA_FOVY)
        model = spec.compile()
    cfg.sim.mujoco.apply(model)
    for name in OPTION_FIELDS:
        setattr(spec.option, name, getattr(model.opt, name))
    return spec, model, cfg.decimation


def compile_scene() -> tuple[mujoco.MjModel, int]:
    """The scene with its meshes as a CPU ``MjModel`` (compiled once), and the decimation."""
    _, model, decimation = _scene()
    return model, decimation


def mesh_free_scene_xml() -> tuple[str, int]:
    """The scene's MJCF without mesh geoms or mesh assets (options and cameras kept), and
    the decimation."""
    spec, _, decimation = _scene()
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    with contextlib.redirect_stdout(sys.stderr):
        spec.compile()
        xml = spec.to_xml()
    # MuJoCo writes the attached entity's unnamed default as an empty <default/>, which its
    # own parser then refuses ("empty class name"); it holds nothing.
    xml = "\n".join(line for line in xml.splitlines() if line.strip() != "<default/>")
    return xml, decimation
