r"""TWIST2's released whole-body tracker: its observation, its reference and its policy file.

TWIST2 (amazon-far/TWIST2, MIT licence) releases a general whole-body motion tracker for the
G1 as an ONNX file without metadata. humi runs it as a low level; everything here is what
their deployment code (``deploy_real/server_low_level_g1_sim.py`` and ``_real.py``,
``server_motion_lib.py``) does, written down once (:class:`Twist2Spec`) and tested against
their code run from ``../shared/peers/twist2`` (``tests/test_twist2_peer.py``).

**The reference** ("mimic observation", 35 numbers) of a root pose :math:`(p, q)`, its world
linear velocity :math:`v` and angular velocity :math:`\omega`, and the 29 joint positions
:math:`q_j` (MJCF = Unitree SDK order):

.. math:: m = \big[(R_q^\top v)_{x,y},\; p_z,\; \phi,\; \theta,\; (R_q^\top \omega)_z,\; q_j\big]

with roll :math:`\phi` and pitch :math:`\theta` of :math:`q` (ZYX Euler angles, their
``quatToEuler``).

**The observation** (1432 numbers) at each policy step: the proprioception

.. math:: o = \big[0.25\,\omega_{imu},\; \phi,\; \theta,\; q_j - q_0,\; 0.05\,\dot q_j
          \,(\text{ankles zeroed}),\; a_{t-1}\big]

(92; :math:`a_{t-1}` the previous *raw* action, before the clip), one step
:math:`s_t = [m_t, o_t]` (127), then :math:`[s_t, s_{t-10}, \dots, s_{t-1}, m_t]`: this step,
the 10 steps before it (zeros before the first), and the reference again in the "future"
slot.

**The action**: :math:`q^* = q_0 + 0.5\,\mathrm{clip}(a, -10, 10)`, with their PD gains and
torque limits.
"""

from __future__ import annotations

import hashlib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from humi.errors import ConfigError, InputError
from humi.geometry import quat_conjugate, quat_rotate, so3_log

_LEGS = (-0.2, 0.0, 0.0, 0.4, -0.2, 0.0)
_ARM_L, _ARM_R = (0.0, 0.4, 0.0, 1.2, 0.0, 0.0, 0.0), (0.0, -0.4, 0.0, 1.2, 0.0, 0.0, 0.0)


def _per_joint(legs: tuple, waist: tuple, arm: tuple) -> tuple[float, ...]:
    return (*legs, *legs, *waist, *arm, *arm)


@dataclass(frozen=True)
class Twist2Spec:
    """What TWIST2's deployment code fixes (``server_low_level_g1_sim.py``; the real robot's
    ``robot_control/configs/g1.yaml`` where the two differ, as noted)."""

    default_joint_pos: tuple[float, ...] = (*_LEGS, *_LEGS, 0.0, 0.0, 0.0, *_ARM_L, *_ARM_R)
    """:math:`q_0` (rad, MJCF order): the offset of the joint positions and actions."""
    stiffness: tuple[float, ...] = _per_joint((100, 100, 100, 150, 40, 40), (150, 150, 150),
                                              (40, 40, 40, 40, 4.0, 4.0, 4.0))
    """PD stiffness (N m/rad) of their sim2sim (the real robot's config: 20 on the wrists)."""
    damping: tuple[float, ...] = _per_joint((2, 2, 2, 4, 2, 2), (4, 4, 4),
                                            (5, 5, 5, 5, 0.2, 0.2, 0.2))
    """PD damping (N m s/rad) of their sim2sim (the real robot's config: 1 on the wrists)."""
    torque_limits: tuple[float, ...] = _per_joint((100, 100, 100, 150, 40, 40),
                                                  (150, 150, 150), (40, 40, 40, 40, 4, 4, 4))
    """|tau| (N m) their sim2sim clips the PD torque to (the motors' own limits also hold)."""
    action_scale: float = 0.5
    action_clip: float = 10.0
    ang_vel_scale: float = 0.25
    dof_vel_scale: float = 0.05
    zeroed_velocity_joints: tuple[int, ...] = (4, 5, 10, 11)
    """The four ankle joints, whose velocity the observation zeroes."""
    history: int = 10
    reference_size: int = 35
    proprio_size: int = 92
    num_actions: int = 29
    control_dt: float = 0.02
    """50 Hz: their real robot's ``control_dt`` and humi's node rate (their sim2sim script
    passes 100 Hz; the tracker stands at both, measured in docs/deploy.md)."""
    reference_lead_steps: int = 1
    """Their motion server sends the motion one control step ahead (``--steps 1``)."""

    @property
    def observation_size(self) -> int:
        """1432: (35 + 92) x 11 + 35."""
        return (self.reference_size + self.proprio_size) * (self.history + 1) \
            + self.reference_size

    def targets(self, action: np.ndarray) -> np.ndarray:
        """PD targets from a raw action."""
        clipped = np.clip(action, -self.action_clip, self.action_clip)
        return np.asarray(self.default_joint_pos) + self.action_scale * clipped


TWIST2 = Twist2Spec()

STANDING_REFERENCE = np.array([0.0, 0.0, 0.8, 0.0, 0.0, 0.0, *TWIST2.default_joint_pos])
"""Their standing reference (``DEFAULT_MIMIC_OBS_G1``): still, pelvis at 0.8 m, the default
pose."""

RELEASED = {"2d1fb3a31e4e967f": "twist2_1017_20k"}
"""The released files humi knows, by the first 16 hex digits of their SHA-256."""


def roll_pitch(quat: np.ndarray) -> np.ndarray:
    """Roll and pitch (rad) of a wxyz quaternion: ZYX Euler angles as TWIST2 computes them
    (the pitch's sine clipped to [-1, 1])."""
    w, x, y, z = np.asarray(quat, float)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return np.array([roll, pitch])


def mimic_observation(root_pos: np.ndarray, root_quat: np.ndarray, lin_vel_w: np.ndarray,
                      ang_vel_w: np.ndarray, joint_pos: np.ndarray) -> np.ndarray:
    """The 35-number reference of one instant (see the module docstring)."""
    inverse = quat_conjugate(root_quat)
    v = quat_rotate(inverse, lin_vel_w)
    w = quat_rotate(inverse, ang_vel_w)
    return np.concatenate([v[:2], [root_pos[2]], roll_pitch(root_quat), [w[2]],
                           np.asarray(joint_pos, float)])


@dataclass(frozen=True)
class MotionFrames:
    """A motion as TWIST2's motion library holds it: frames at ``fps`` of the root pose and
    the joints, with the root velocities by finite differences of the frames (central inside,
    one-sided at the ends: ``torch.gradient`` and their ``_compute_so3_derivative``)."""

    fps: float
    root_pos: np.ndarray
    """(N, 3) m, world."""
    root_quat: np.ndarray
    """(N, 4) wxyz."""
    joint_pos: np.ndarray
    """(N, 29) rad."""
    lin_vel: np.ndarray = field(init=False)
    ang_vel: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if len(self.root_pos) < 2:
            raise InputError("a motion for the tracker needs at least two frames")
        dt = 1.0 / self.fps
        object.__setattr__(self, "lin_vel", np.gradient(self.root_pos, dt, axis=0))
        object.__setattr__(self, "ang_vel", _so3_derivative(self.root_quat, dt))

    @classmethod
    def from_motion(cls, motion) -> MotionFrames:
        """A humi motion file's frames (:class:`humi.datasets.Motion`: its first body is the
        pelvis, the root)."""
        return cls(float(motion.fps), np.asarray(motion.body_pos_w[:, 0], float),
                   np.asarray(motion.body_quat_w[:, 0], float),
                   np.asarray(motion.joint_pos, float))

    @property
    def length(self) -> float:
        return (len(self.root_pos) - 1) / self.fps

    def reference(self, t: float) -> np.ndarray:
        """The reference at motion time ``t`` as their ``calc_motion_frame`` makes it: past
        the end the motion loops (shifted by its horizontal displacement); positions and
        joints linear between frames, the rotation slerped, the velocities those of the
        earlier frame."""
        n, length = len(self.root_pos), self.length
        loops = np.floor(t / length)
        t = t - loops * length
        phase = np.clip(t / length, 0.0, 1.0)
        i0 = int(phase * (n - 1))
        i1 = min(i0 + 1, n - 1)
        blend = phase * (n - 1) - i0
        shift = self.root_pos[-1] - self.root_pos[0]
        shift[2] = 0.0
        pos = (1 - blend) * self.root_pos[i0] + blend * self.root_pos[i1] + loops * shift
        quat = _their_slerp(self.root_quat[i0], self.root_quat[i1], blend)
        joints = (1 - blend) * self.joint_pos[i0] + blend * self.joint_pos[i1]
        return mimic_observation(pos, quat, self.lin_vel[i0], self.ang_vel[i0], joints)


def _their_slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    r"""Spherical interpolation as TWIST2's motion library does it (``torch_utils.slerp``):
    the shorter way round, except that rotations within 2 mrad of each other
    (:math:`\sin(\theta/2) < 0.001`) give the plain mean of the two, whatever ``t``."""
    cos_half = float(np.dot(q0, q1))
    if cos_half < 0:
        q1, cos_half = -q1, -cos_half
    if cos_half >= 1.0:
        return np.array(q0, float)
    half = np.arccos(cos_half)
    sin_half = np.sqrt(1.0 - cos_half * cos_half)
    if abs(sin_half) < 0.001:
        return 0.5 * q0 + 0.5 * q1
    return (np.sin((1 - t) * half) * q0 + np.sin(t * half) * q1) / sin_half


def _so3_derivative(quat: np.ndarray, dt: float) -> np.ndarray:
    """World angular velocity of a rotation sequence: the rotation vector of
    :math:`q_{i+1} q_{i-1}^{-1}` over :math:`2\\,dt` inside, one-sided at the ends."""
    from humi.geometry import quat_multiply

    if len(quat) < 3:
        omega = so3_log(quat_multiply(quat[1:], quat_conjugate(quat[:-1]))) / dt
        return np.concatenate([omega, omega[-1:]])
    inner = so3_log(quat_multiply(quat[2:], quat_conjugate(quat[:-2]))) / (2 * dt)
    first = so3_log(quat_multiply(quat[1], quat_conjugate(quat[0]))) / dt
    last = so3_log(quat_multiply(quat[-1], quat_conjugate(quat[-2]))) / dt
    return np.concatenate([first[None], inner, last[None]])


class Twist2Observation:
    """The policy's input, step by step: proprioception, the 10-step history and the future
    slot (see the module docstring)."""

    def __init__(self, spec: Twist2Spec = TWIST2) -> None:
        self.spec = spec
        self._default = np.asarray(spec.default_joint_pos, float)
        self.reset()

    def reset(self) -> None:
        """Zeros in the history and the previous action, as their controller starts."""
        size = self.spec.reference_size + self.spec.proprio_size
        self.history: deque[np.ndarray] = deque(
            [np.zeros(size) for _ in range(self.spec.history)], maxlen=self.spec.history)
        self.last_action = np.zeros(self.spec.num_actions)

    def proprioception(self, joint_pos: np.ndarray, joint_vel: np.ndarray,
                       ang_vel: np.ndarray, quat: np.ndarray) -> np.ndarray:
        s = self.spec
        vel = np.array(joint_vel, float)
        vel[list(s.zeroed_velocity_joints)] = 0.0
        return np.concatenate([np.asarray(ang_vel, float) * s.ang_vel_scale, roll_pitch(quat),
                               np.asarray(joint_pos, float) - self._default,
                               vel * s.dof_vel_scale, self.last_action])

    def step(self, reference: np.ndarray, joint_pos: np.ndarray, joint_vel: np.ndarray,
             ang_vel: np.ndarray, quat: np.ndarray) -> np.ndarray:
        """This step's 1432 numbers; pushes the step into the history. ``ang_vel``: the
        pelvis gyro in the pelvis frame; ``quat``: the pelvis orientation, wxyz."""
        reference = np.asarray(reference, float)
        if reference.shape != (self.spec.reference_size,):
            raise InputError(f"a TWIST2 reference has {self.spec.reference_size} numbers, "
                             f"not {reference.shape}")
        current = np.concatenate([reference,
                                  self.proprioception(joint_pos, joint_vel, ang_vel, quat)])
        past = np.concatenate(list(self.history))
        self.history.append(current)
        return np.concatenate([current, past, reference])

    def record_action(self, action: np.ndarray) -> None:
        self.last_action = np.asarray(action, float).copy()


def file_digest(path: Path) -> str:
    """The first 16 hex digits of a file's SHA-256 (how :data:`RELEASED` names files)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


class Twist2Policy:
    """TWIST2's ONNX file on onnxruntime, one thread: ``action = policy(observation)``.

    The file carries no metadata, so it is checked by its shapes (1432 in, 29 out) and named
    by its digest (:attr:`release`: a known release's name, or None for another file of the
    same shapes, which is run and reported as such). Anything else is refused with one
    line, before a motor command exists."""

    def __init__(self, path: str | Path, spec: Twist2Spec = TWIST2, threads: int = 1) -> None:
        from humi.deploy.onnx_policy import cpu_session

        self.path, self.spec = Path(path), spec
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such policy file (TWIST2's release is "
                             "assets/ckpts/twist2_1017_20k.onnx in their repository)")
        self.session = cpu_session(self.path, threads)
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        shape_in = inputs[0].shape[-1] if len(inputs) == 1 else None
        shape_out = outputs[0].shape[-1] if outputs else None
        if shape_in != spec.observation_size or shape_out != spec.num_actions:
            raise ConfigError(
                f"{self.path}: not a TWIST2 tracker: it maps {[i.shape for i in inputs]} to "
                f"{[o.shape for o in outputs]}, TWIST2's maps {spec.observation_size} numbers "
                f"to {spec.num_actions} (is it a humi student? run it without --tracker)")
        self.input_name = inputs[0].name
        self.digest = file_digest(self.path)
        self.release = RELEASED.get(self.digest)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, np.float32).reshape(1, self.spec.observation_size)
        if not np.all(np.isfinite(obs)):
            raise InputError("non-finite tracker observation; refusing to run the policy on it")
        return self.session.run(None, {self.input_name: obs})[0][0].astype(float)
