"""Low-level motion files: whole-body robot motion in mjlab's format (DESIGN §3).

One ``.npz`` per episode that mjlab's own ``MotionLoader`` reads unchanged:

================  =============  ========================================================
key               shape          meaning
================  =============  ========================================================
fps               (1,)           frame rate (50 Hz by default)
joint_pos         (T, 29)        joint angles, MJCF (= Unitree SDK) order
joint_vel         (T, 29)        joint velocities (central differences)
body_pos_w        (T, 30, 3)     world positions of all bodies of the mjlab G1 entity,
                                 in the model's own depth-first order
body_quat_w       (T, 30, 4)     world orientations, wxyz
body_lin_vel_w    (T, 30, 3)     world linear velocity of each body frame origin
body_ang_vel_w    (T, 30, 3)     world angular velocity of each body
================  =============  ========================================================

humi adds (mjlab ignores them): ``schema``, ``joint_names``, ``body_names``, ``time``,
``keypoint_names`` and the IK targets ``keypoint_pos_w`` (T, 5, 3), ``keypoint_quat_w``
(T, 5, 4), ``keypoint_valid`` (T, 5), and the per-frame ``unreachable`` flag.

Body poses come from MuJoCo forward kinematics of the solved ``qpos``; velocities from the
configuration's finite-difference velocity :math:`\\dot q_t = (q_{t+1} \\ominus q_{t-1}) /
2\\Delta t` (one-sided at the ends) pushed through ``mj_comVel`` and ``mj_objectVelocity``, so
they agree with differentiating the poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from humi.errors import InputError
from humi.io import load_npz, save_npz_atomic
from humi.robot import G1Robot
from humi.schema import check_schema

SCHEMA = "humi.lowlevel_motion/1"
MJLAB_KEYS = (
    "fps",
    "joint_pos",
    "joint_vel",
    "body_pos_w",
    "body_quat_w",
    "body_lin_vel_w",
    "body_ang_vel_w",
)


@dataclass
class Motion:
    """A whole-body robot motion at a fixed rate, with optional keypoint targets."""

    fps: float
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray
    body_lin_vel_w: np.ndarray
    body_ang_vel_w: np.ndarray
    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]
    keypoint_names: tuple[str, ...] = ()
    keypoint_pos_w: np.ndarray | None = None
    keypoint_quat_w: np.ndarray | None = None
    keypoint_valid: np.ndarray | None = None
    unreachable: np.ndarray | None = None
    gripper_width: np.ndarray | None = None
    """(T, 2) left and right gripper widths, m (the command the wrist-yaw drives follow)."""
    prompt: str = ""
    """The episode's language prompt (:mod:`humi.capture.prompts`), empty when none."""

    @property
    def num_frames(self) -> int:
        return int(self.joint_pos.shape[0])

    @property
    def time(self) -> np.ndarray:
        return np.arange(self.num_frames) / self.fps

    def save(self, path: str | Path) -> None:
        """Write the ``.npz`` (mjlab's keys plus humi's, see the module docstring)."""
        arrays: dict[str, np.ndarray] = {
            "schema": np.array(SCHEMA),
            "fps": np.array([self.fps]),
            "time": self.time,
            "joint_pos": self.joint_pos.astype(np.float32),
            "joint_vel": self.joint_vel.astype(np.float32),
            "body_pos_w": self.body_pos_w.astype(np.float32),
            "body_quat_w": self.body_quat_w.astype(np.float32),
            "body_lin_vel_w": self.body_lin_vel_w.astype(np.float32),
            "body_ang_vel_w": self.body_ang_vel_w.astype(np.float32),
            "joint_names": np.array(self.joint_names),
            "body_names": np.array(self.body_names),
        }
        if self.keypoint_pos_w is not None:
            arrays["keypoint_names"] = np.array(self.keypoint_names)
            arrays["keypoint_pos_w"] = self.keypoint_pos_w
            arrays["keypoint_quat_w"] = self.keypoint_quat_w
            arrays["keypoint_valid"] = self.keypoint_valid
        if self.unreachable is not None:
            arrays["unreachable"] = self.unreachable
        if self.gripper_width is not None:
            arrays["gripper_width"] = np.asarray(self.gripper_width, dtype=np.float32)
        if self.prompt:
            arrays["prompt"] = np.array(self.prompt)
        save_npz_atomic(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Motion:
        d = load_npz(path, MJLAB_KEYS, "motion file")

        def names(key: str) -> tuple[str, ...]:
            return tuple(str(n) for n in d[key]) if key in d else ()

        if "schema" in d:  # mjlab's own motion files carry none
            check_schema(str(d["schema"]), SCHEMA, path, "a humi motion file",
                         "write it anew with humi retarget or humi process")
        _check_motion_arrays(path, d)
        return cls(
            fps=float(np.atleast_1d(d["fps"])[0]),
            joint_pos=d["joint_pos"],
            joint_vel=d["joint_vel"],
            body_pos_w=d["body_pos_w"],
            body_quat_w=d["body_quat_w"],
            body_lin_vel_w=d["body_lin_vel_w"],
            body_ang_vel_w=d["body_ang_vel_w"],
            joint_names=names("joint_names"),
            body_names=names("body_names"),
            keypoint_names=names("keypoint_names"),
            keypoint_pos_w=d.get("keypoint_pos_w"),
            keypoint_quat_w=d.get("keypoint_quat_w"),
            keypoint_valid=d.get("keypoint_valid"),
            unreachable=d.get("unreachable"),
            gripper_width=d.get("gripper_width"),
            prompt=str(d["prompt"]) if "prompt" in d else "",
        )


def check_joint_order(motion: Motion, joint_names: tuple[str, ...], where: str | Path) -> None:
    """Raise :class:`HumiError` unless ``motion`` drives exactly ``joint_names`` (the robot's
    or the policy's joints), in that order."""
    width = motion.joint_pos.shape[1] if motion.joint_pos.ndim == 2 else -1
    if width != len(joint_names):
        raise InputError(f"{where}: {width} joints per frame, the robot has {len(joint_names)} "
                        "(a motion for another robot model?)")
    if motion.joint_names and tuple(motion.joint_names) != tuple(joint_names):
        differ = next(i for i, (a, b) in enumerate(zip(motion.joint_names, joint_names,
                                                       strict=True)) if a != b)
        raise InputError(f"{where}: joint {differ} is {motion.joint_names[differ]}, the robot's "
                        f"is {joint_names[differ]} (another joint order)")


def _check_motion_arrays(path: str | Path, d: dict[str, np.ndarray]) -> None:
    """A motion file whose trajectory is not finite, or whose arrays disagree in length, is
    corrupt: say so, naming the file and the first bad frame."""
    fps = np.atleast_1d(d["fps"]).astype(float)
    if not (fps.size and np.isfinite(fps[0]) and fps[0] > 0):
        raise InputError(f"{path}: fps {fps.tolist()} is not a positive rate")
    n = len(d["joint_pos"])
    for key in MJLAB_KEYS[1:]:
        a = np.asarray(d[key])
        if len(a) != n:
            raise InputError(f"{path}: {key} has {len(a)} frames, joint_pos {n}")
        bad = ~np.isfinite(a.reshape(n, -1)).all(axis=1)
        if bad.any():
            raise InputError(f"{path}: {key} is not finite from frame {int(np.argmax(bad))} "
                            f"({int(bad.sum())} frame(s)); the motion file is corrupt")


def qpos_velocity(model: mujoco.MjModel, qpos: np.ndarray, fps: float) -> np.ndarray:
    """(T, nv) generalized velocities by central differences on the configuration manifold."""
    n = len(qpos)
    qvel = np.zeros((n, model.nv))
    if n < 2:
        return qvel
    for t in range(n):
        lo, hi = max(t - 1, 0), min(t + 1, n - 1)
        mujoco.mj_differentiatePos(model, qvel[t], (hi - lo) / fps, qpos[lo], qpos[hi])
    return qvel


def motion_from_qpos(robot: G1Robot, qpos: np.ndarray, fps: float) -> Motion:
    """Body poses and velocities of every body for a ``(T, nq)`` trajectory at ``fps``."""
    model = robot.model
    data = mujoco.MjData(model)
    qvel = qpos_velocity(model, qpos, fps)
    n, nb = len(qpos), model.nbody - 1
    body_pos = np.empty((n, nb, 3))
    body_quat = np.empty((n, nb, 4))
    lin_vel = np.empty((n, nb, 3))
    ang_vel = np.empty((n, nb, 3))
    twist = np.zeros(6)
    for t in range(n):
        data.qpos[:] = qpos[t]
        data.qvel[:] = qvel[t]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        body_pos[t] = data.xpos[1:]
        body_quat[t] = data.xquat[1:]
        for b in range(1, model.nbody):
            # [angular; linear] at the body frame origin (XBODY; BODY would be the centre
            # of mass), world-aligned axes: what mjlab calls body_link_*_vel_w.
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, b, twist, 0)
            ang_vel[t, b - 1] = twist[:3]
            lin_vel[t, b - 1] = twist[3:]
    return Motion(
        fps=float(fps),
        joint_pos=qpos[:, robot.joint_qpos_adr],
        joint_vel=qvel[:, robot.joint_dof_adr],
        body_pos_w=body_pos,
        body_quat_w=body_quat,
        body_lin_vel_w=lin_vel,
        body_ang_vel_w=ang_vel,
        joint_names=robot.joint_names,
        body_names=robot.body_names,
    )


class MotionLibrary:
    """Every low-level motion file of a directory (the low-level controller's training set).

    All motions must share the rate, the joint order and the body order (the mjlab G1's):
    mixing orders would train silently wrong, so it is refused. Several directories (``humi
    train lowlevel --motions A B``) read as one library, in the order given.
    """

    def __init__(self, directory: str | Path | list[str | Path]) -> None:
        directories = [directory] if isinstance(directory, str | Path) else list(directory)
        if len({Path(d).resolve() for d in directories}) != len(directories):
            raise InputError(f"a motion folder is given twice in {[str(d) for d in directories]}")
        files: list[Path] = []
        for d in map(Path, directories):
            found = sorted(d.glob("*.npz")) if d.is_dir() else []
            if not found:
                raise InputError(f"{d}: no motion files (*.npz)")
            files += found
        self.files = files
        self.motions = [Motion.load(f) for f in files]
        first = self.motions[0]
        for f, m in zip(files, self.motions, strict=True):
            if m.fps != first.fps:
                raise InputError(f"{f}: {m.fps} Hz, the library is at {first.fps} Hz")
            if m.joint_names and m.joint_names != first.joint_names:
                raise InputError(f"{f}: joint order differs from {files[0].name}'s")
            if m.body_names and m.body_names != first.body_names:
                raise InputError(f"{f}: body order differs from {files[0].name}'s")
        self.fps = first.fps

    def __len__(self) -> int:
        return len(self.motions)

    def link_into(self, folder: str | Path) -> Path:
        """One folder of links to every file, in the library's order (``NNNNN_<folder>_<name>``:
        names from different folders never collide), for what takes one motion folder."""
        folder = Path(folder)
        if folder.resolve() in {f.parent.resolve() for f in self.files}:
            raise InputError(f"{folder}: it is one of the motion folders read; the links to "
                             "them go in a folder of their own (choose another --out)")
        real = [f for f in folder.glob("*.npz") if not f.is_symlink()] if folder.is_dir() else []
        if real:
            raise InputError(f"{folder}: holds motion files of its own ({real[0].name}, ...); "
                             "the links go in a folder of their own (choose another --out)")
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("*.npz"):
            old.unlink()  # links only: an earlier run's
        for i, f in enumerate(self.files):
            (folder / f"{i:05d}_{f.parent.parent.name}_{f.stem}.npz").symlink_to(f.resolve())
        return folder

    @property
    def names(self) -> list[str]:
        return [f.stem for f in self.files]

    @property
    def durations(self) -> np.ndarray:
        return np.array([(m.num_frames - 1) / m.fps for m in self.motions])

    def sample(self, rng: np.random.Generator, weights: np.ndarray | None = None
               ) -> tuple[int, float]:
        """A motion (weighted by duration unless ``weights``) and a start time within it."""
        w = self.durations if weights is None else np.asarray(weights, dtype=float)
        w = w / w.sum()
        k = int(rng.choice(len(self.motions), p=w))
        return k, float(rng.uniform(0.0, self.durations[k]))
