"""Unitree's G1 velocity policy (trained by Unitree in mjlab, ``unitree_rl_mjlab``), run as
their deploy code runs it: a check of a simulated G1 against a policy someone else trained.

Their ``deploy.yaml`` names everything: the joint order (``joint_ids_map``, identity for the
G1 29-DoF), ``step_dt`` 0.02 s, per-joint ``stiffness`` and ``damping``, the default pose,
and the terms of the observation in order, each scaled, without history:

.. math:: o = [\\omega_b,\\ g_b,\\ c,\\ q - q_0,\\ \\dot q,\\ a_{t-1}] \\in \\mathbb{R}^{96},

with :math:`\\omega_b` the pelvis gyro, :math:`g_b` gravity in the pelvis frame, :math:`c`
the command (forward, lateral, yaw rate, clipped to the configured ranges, as their
``velocity_commands`` clips the joystick's), :math:`q_0` the default pose and :math:`a_{t-1}`
the last raw action. The joint targets are :math:`q^* = \\text{offset} + \\text{scale}\\,a`
(``JointPositionAction``; no clip in this file).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.deploy.controller import RobotState
from humi.errors import InputError, MissingDependencyError
from humi.geometry import quat_conjugate, quat_rotate

TERMS = ("base_ang_vel", "projected_gravity", "velocity_commands", "joint_pos_rel",
         "joint_vel_rel", "last_action")
"""The observation terms this runner builds, as their observations.h computes them."""


@dataclass
class VelocityPolicyFile:
    """A ``deploy.yaml`` and its ``exported/policy.onnx``, read."""

    onnx: Path
    step_dt: float
    stiffness: np.ndarray
    damping: np.ndarray
    default_joint_pos: np.ndarray
    action_scale: np.ndarray
    action_offset: np.ndarray
    terms: list[tuple[str, np.ndarray]]
    ranges: np.ndarray
    """(3, 2): forward, lateral, yaw-rate command bounds."""

    @classmethod
    def load(cls, folder: Path) -> VelocityPolicyFile:
        """``folder``: a policy version folder (``params/deploy.yaml``, ``exported/``)."""
        try:
            import yaml
        except ImportError:
            raise MissingDependencyError("reading Unitree's deploy.yaml needs pyyaml") from None
        folder = Path(folder)
        cfg_path, onnx = folder / "params" / "deploy.yaml", folder / "exported" / "policy.onnx"
        for p in (cfg_path, onnx):
            if not p.is_file():
                raise InputError(f"{p}: missing (a Unitree policy folder has params/deploy.yaml"
                                 " and exported/policy.onnx)")
        cfg = yaml.safe_load(cfg_path.read_text())
        if cfg["joint_ids_map"] != list(range(29)):
            raise InputError(f"{cfg_path}: joint_ids_map is not the G1 29-DoF's identity")
        terms = []
        for name, term in cfg["observations"].items():
            if name not in TERMS:
                raise InputError(f"{cfg_path}: observation term {name!r} is not one humi "
                                 f"builds ({', '.join(TERMS)})")
            if term.get("history_length", 1) != 1 or term.get("clip") is not None:
                raise InputError(f"{cfg_path}: {name} has a history or a clip")
            terms.append((name, np.asarray(term["scale"], float)))
        action = cfg["actions"]["JointPositionAction"]
        if action.get("clip") is not None:
            raise InputError(f"{cfg_path}: a clipped JointPositionAction")
        r = cfg["commands"]["base_velocity"]["ranges"]
        return cls(onnx=onnx, step_dt=float(cfg["step_dt"]),
                   stiffness=np.asarray(cfg["stiffness"], float),
                   damping=np.asarray(cfg["damping"], float),
                   default_joint_pos=np.asarray(cfg["default_joint_pos"], float),
                   action_scale=np.asarray(action["scale"], float),
                   action_offset=np.asarray(action["offset"], float), terms=terms,
                   ranges=np.array([r["lin_vel_x"], r["lin_vel_y"], r["ang_vel_z"]], float))


class VelocityPolicy:
    """Their policy, one step per ``step_dt``: state and command in, joint targets out."""

    def __init__(self, spec: VelocityPolicyFile) -> None:
        from humi.deploy.onnx_policy import cpu_session

        self.spec = spec
        self.session = cpu_session(spec.onnx)
        self.input = self.session.get_inputs()[0].name
        self.last_action = np.zeros(29)

    def observation(self, state: RobotState, command: np.ndarray) -> np.ndarray:
        s = self.spec
        gravity = quat_rotate(quat_conjugate(state.base_quat), [0.0, 0.0, -1.0])
        values = {"base_ang_vel": state.imu_ang_vel, "projected_gravity": gravity,
                  "velocity_commands": np.clip(command, s.ranges[:, 0], s.ranges[:, 1]),
                  "joint_pos_rel": state.joint_pos - s.default_joint_pos,
                  "joint_vel_rel": state.joint_vel, "last_action": self.last_action}
        return np.concatenate([values[name] * scale for name, scale in s.terms])

    def step(self, state: RobotState, command: np.ndarray) -> np.ndarray:
        obs = self.observation(state, np.asarray(command, float))[None].astype(np.float32)
        action = self.session.run(None, {self.input: obs})[0][0].astype(float)
        if not np.all(np.isfinite(action)):
            raise InputError("Unitree's velocity policy returned a non-finite action")
        self.last_action = action
        return self.spec.action_offset + self.spec.action_scale * action
