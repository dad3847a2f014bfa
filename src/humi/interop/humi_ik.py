"""The public HuMI pipeline's offline IK (``offline-ik``: ``src/scripts/offline_ik.py``) as humi
motion files: ``humi import humi-ik DIR --out MOTIONS``.

**Their files** (``ikumi/episodes.py: save_ik_episode``): one JSON per recording, the
recording's name, ``{"mjcf_path": str, "episode": [frame, ...], "prompt": str}``; each frame
is the recorder's frame (``timestamp``, Unix s, and the five ``*_pose``) extended with ``q``,
the G1's configuration as mink holds it: the floating base's position (3, m) and orientation
(4, wxyz), then the 29 joints in the MJCF order, which is humi's (and Unitree's). Their IK
ran at the recording's rate (the frame times' differences) after trimming the first frames.

**The joints mean different things.** Their G1 (``g1_29dof_rev_1_0.xml``) is humi's, but
their IK moves the wrist-yaw joints as wrists, turning their ``hand_site`` (the gripper TCP,
:data:`humi.robot.DEFAULT_GRIPPER_TCP_OFFSET` in the wrist-yaw link) with them; humi's G1 drives
the gripper with that motor and holds it at zero in the IK. Copying their angles would move
humi's grippers; dropping them would move the hand points (by up to 13 cm). So the import
re-solves: their configurations resampled onto humi's 50 Hz grid (joints and base position
linearly, base orientation by slerp), the five keypoints where they put them (forward
kinematics of humi's G1 with their angles: pelvis, the TCPs with their wrist yaw, the sole
sites), then humi's batch IK on those targets (the pelvis height as they scaled it), as
``humi retarget`` does. The motion file is then what ``humi process`` writes: every body's
pose and velocity, the keypoint targets and the unreachable flags. The residual (humi's TCP
to the point their IK drove the hand to: 95th percentile and maximum, per gripper) is in the
report and in ``episode_NNNN.json``; a pose is never changed silently.

``episode_NNNN.npz`` per file in time order, beside ``episode_NNNN.json`` with the source file,
its prompt, frame counts and the residuals. Gripper widths are not in their IK files (their
processing measures them from the videos), so the motions carry none. A file that cannot be
read (wrong ``q`` length, non-finite values, a non-unit base quaternion, time going back) is
named with the frame and skipped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.datasets.motion import Motion
from humi.errors import HumiError, InputError
from humi.geometry import quat_normalize, quat_slerp
from humi.keypoints import KeypointTargets
from humi.robot import KEYPOINT_NAMES, G1Robot

FILE_GLOB = "*.json"
RESOLVE_POSTURE_COST = 3e-5
"""The re-solve's pull toward the natural posture, a hundredth of humi's default: their
configuration already is a whole-body solution, so the targets, not the posture, decide
(at the default, 3e-3, the hands settle up to a centimetre off their points)."""
NQ = 36


@dataclass
class IKEpisode:
    path: Path
    time: np.ndarray
    """(T,) Unix seconds."""
    qpos: np.ndarray
    """(T, 36) base position, base wxyz, 29 joints."""
    prompt: str


def read_ik_episode(path: str | Path) -> IKEpisode:
    """One of their IK files, every frame checked."""
    from humi.interop.humi_recordings import episode_json
    from humi.spans import check_span

    path = Path(path)
    data, frames = episode_json(path, "HuMI IK file")
    time, qpos = np.empty(len(frames)), np.empty((len(frames), NQ))
    for i, frame in enumerate(frames):
        try:
            q = np.asarray(frame["q"], dtype=float)
            time[i] = float(frame["timestamp"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{path}: frame {i} has no usable q and timestamp "
                            f"({type(exc).__name__}: {exc})") from None
        if q.shape != (NQ,):
            raise InputError(f"{path}: frame {i}: q has {q.size} numbers, the G1 has {NQ} "
                            "(base 7 + 29 joints)")
        qpos[i] = q
    bad = ~np.isfinite(qpos).all(axis=1) | ~np.isfinite(time)
    if bad.any():
        raise InputError(f"{path}: frame {int(np.argmax(bad))}: not finite")
    norm = np.linalg.norm(qpos[:, 3:7], axis=1)
    off = np.abs(norm - 1.0) > 1e-3
    if off.any():
        i = int(np.argmax(off))
        raise InputError(f"{path}: frame {i}: base quaternion has norm {norm[i]:.4f}, not 1")
    back = np.flatnonzero(np.diff(time) <= 0)
    if len(back):
        raise InputError(f"{path}: frame {int(back[0]) + 1}: time goes back")
    if len(time) < 2:
        raise InputError(f"{path}: one frame is no motion")
    check_span(float(time[0]), float(time[-1]), str(path))
    return IKEpisode(path, time, qpos, str(data.get("prompt") or ""))


def resample(episode: IKEpisode, fps: float) -> np.ndarray:
    """``(T', 36)`` configurations on a grid at ``fps`` from the first frame's time."""
    t = episode.time - episode.time[0]
    grid = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    j = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    f = np.clip((grid - t[j]) / (t[j + 1] - t[j]), 0.0, 1.0)
    q0, q1 = episode.qpos[j], episode.qpos[j + 1]
    out = q0 + f[:, None] * (q1 - q0)
    out[:, 3:7] = quat_normalize(quat_slerp(q0[:, 3:7], q1[:, 3:7], f))
    return out


def import_ik(directory: str | Path, out: str | Path, fps: float = 50.0,
              robot: G1Robot | None = None, progress: bool = False) -> dict:
    """Every IK file of ``directory`` as a motion file in ``out``; returns a report."""
    from humi.robot import default_robot

    robot = robot or default_robot()
    if robot.model.nq != NQ:
        raise InputError(f"humi's G1 has nq {robot.model.nq}, their IK files {NQ}")
    files = sorted(p for p in Path(directory).glob(FILE_GLOB) if p.is_file())
    if not files:
        raise InputError(f"{directory}: no .json files (offline-ik's output folder)")
    episodes, skipped = [], []
    for path in files:
        try:
            episodes.append(read_ik_episode(path))
        except HumiError as exc:
            skipped.append(str(exc))
    if not episodes:
        raise InputError(f"{directory}: no IK file could be imported:\n  " + "\n  ".join(skipped))
    episodes.sort(key=lambda e: e.time[0])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for n, episode in enumerate(episodes, start=1):
        name = f"episode_{n:04d}"
        motion, residuals = resolve(robot, episode, fps, progress=progress)
        motion.save(out / f"{name}.npz")
        info = {"source": episode.path.name, "prompt": episode.prompt,
                "start_unix_s": float(episode.time[0]), "frames_in": len(episode.time),
                "frames": motion.num_frames, "fps": fps, "tcp_residual_m": residuals}
        (out / f"{name}.json").write_text(json.dumps(info, indent=2) + "\n")
        written.append({"motion": f"{name}.npz", **info})
    return {"out": str(out), "motions": written, "skipped": skipped}


def realised_keypoints(robot: G1Robot, qpos: np.ndarray, time: np.ndarray) -> KeypointTargets:
    """humi's five keypoints where the configurations ``qpos`` put them, the grippers' TCPs
    turned by the wrist-yaw angles in ``qpos`` (their IK's wrists)."""
    import mujoco

    data = mujoco.MjData(robot.model)
    n = len(qpos)
    pos, quat = np.empty((n, 5, 3)), np.empty((n, 5, 4))
    for t in range(n):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(robot.model, data)
        for k, frame in enumerate(robot.keypoints):
            if frame.frame_type == "body":
                body = data.body(frame.frame_name)
                pos[t, k], quat[t, k] = body.xpos, body.xquat
            else:
                site = data.site(frame.frame_name)
                pos[t, k] = site.xpos
                mujoco.mju_mat2Quat(quat[t, k], site.xmat)
    return KeypointTargets.create(time, pos, quat, np.ones((n, 5), bool))


def resolve(robot: G1Robot, episode: IKEpisode, fps: float, progress: bool = False
            ) -> tuple[Motion, dict]:
    """Their episode as a humi motion through humi's IK (see the module docstring), and the
    TCP residuals per gripper, metres."""
    from humi.ik.config import IKConfig
    from humi.retarget import RetargetConfig, retarget_targets

    qpos = resample(episode, fps)
    time = episode.time[0] + np.arange(len(qpos)) / fps
    targets = realised_keypoints(robot, qpos, time)
    result = retarget_targets(targets, {"source": str(episode.path)}, str(episode.path),
                              RetargetConfig(fps=fps, pelvis_height_scale=1.0,
                                             ik=IKConfig(posture_cost=RESOLVE_POSTURE_COST)),
                              robot,
                              progress=progress)
    motion = result.motion
    motion.prompt = episode.prompt
    residuals = {}
    for side in ("left_gripper", "right_gripper"):
        k = KEYPOINT_NAMES.index(side)
        error = np.linalg.norm(_achieved(robot, result.ik.qpos, k) - result.ik.targets.pos[:, k],
                               axis=1)
        residuals[side] = {"p95": float(np.percentile(error, 95)), "max": float(error.max())}
    return motion, residuals


def _achieved(robot: G1Robot, qpos: np.ndarray, k: int) -> np.ndarray:
    """(T, 3) keypoint ``k``'s position for each configuration."""
    return realised_keypoints(robot, qpos, np.arange(len(qpos)) / 50.0).pos[:, k]
