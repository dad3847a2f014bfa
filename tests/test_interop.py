"""The public HuMI pipeline's recordings and IK files into humi.

The test files follow that recorder's conventions (``htc_scripts/record_pose.py``): one
``recording_%Y.%m.%d_%H.%M.%S.%f.json`` per episode named by its local start time, Unix
timestamps at 120 Hz, ``<role>_pose`` with ``position`` and ``quaternion_wxyz``, a prompt.
Their poses are made by forward kinematics of a G1 moving in humi's model, read where that
pipeline's frames are: the hand site (wrist-yaw link + (0.235, 0, -0.0425)), a waist tracker
0.10 m ahead of the pelvis and a tracker on each shoe 0.10 m ahead of the ankle, both tilted
on their mounts, a floor 3 cm above their world's zero. The import must find humi's keypoints
(the same G1's TCP, sole and pelvis frames) from them.
"""

import json
from datetime import datetime
from pathlib import Path

import mujoco
import numpy as np
import pytest

from humi.geometry import pose_compose, quat_distance, quat_from_euler
from tests.conftest import run_cli

FLOOR = 0.03
ROOT_MOUNT = quat_from_euler([0.0, 25.0, 0.0], "xyz", degrees=True)  # tilted, no yaw
FOOT_MOUNT = quat_from_euler([10.0, -20.0, 0.0], "xyz", degrees=True)
T0 = 1_765_000_000.0  # Unix seconds


def _motion(robot, seconds: float, fps: float = 120.0, phase: float = 0.0) -> np.ndarray:
    """(T, 36) configurations: the natural stance (level, feet on the floor) at t = 0, then
    walking the base forward and turning it, swinging the arms, bending a knee."""
    t = np.arange(0.0, seconds, 1.0 / fps)
    q = np.tile(robot.natural_qpos, (len(t), 1))
    q[:, 0] += 0.3 * t
    q[:, 2] += FLOOR
    yaw = 0.4 * np.sin(0.8 * t + phase) - 0.4 * np.sin(phase)
    q[:, 3:7] = quat_from_euler(np.stack([np.zeros_like(t), np.zeros_like(t), yaw], 1), "xyz")
    names = list(robot.joint_names)
    for joint, amp in (("left_shoulder_pitch_joint", 0.8), ("right_elbow_joint", 0.6),
                       ("left_knee_joint", 0.5), ("right_wrist_roll_joint", 0.7)):
        q[:, robot.joint_qpos_adr[names.index(joint)]] += amp * (1 - np.cos(2.0 * t))
    return q


def _poses(robot, q: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray]:
    """Their five role poses, and humi's keypoints (truth), along ``q``."""
    m, d = robot.model, mujoco.MjData(robot.model)
    roles = {r: ([], []) for r in ("root", "left_hand", "right_hand", "left_foot",
                                   "right_foot")}
    truth_pos, truth_quat = [], []
    for qi in q:
        d.qpos[:] = qi
        mujoco.mj_kinematics(m, d)
        def body(name):
            return d.body(name).xpos.copy(), d.body(name).xquat.copy()
        for side in ("left", "right"):
            p, r = pose_compose(*body(f"{side}_wrist_yaw_link"), [0.235, 0, -0.0425],
                                [1.0, 0, 0, 0])
            roles[f"{side}_hand"][0].append(p)
            roles[f"{side}_hand"][1].append(r)
            p, r = pose_compose(*body(f"{side}_ankle_pitch_link"), [0.10, 0, 0], FOOT_MOUNT)
            roles[f"{side}_foot"][0].append(p)
            roles[f"{side}_foot"][1].append(r)
        p, r = pose_compose(*body("pelvis"), [0, 0, 0], ROOT_MOUNT)
        p = p + _rotate(r, [0.10, 0, 0])
        roles["root"][0].append(p)
        roles["root"][1].append(r)
        kp_pos, kp_quat = [], []
        for k in robot.keypoints:
            if k.frame_type == "body":
                kp_pos.append(d.body(k.frame_name).xpos.copy())
                kp_quat.append(d.body(k.frame_name).xquat.copy())
            else:
                site = d.site(k.frame_name)
                kp_pos.append(site.xpos.copy())
                quat = np.empty(4)
                mujoco.mju_mat2Quat(quat, site.xmat)
                kp_quat.append(quat)
        truth_pos.append(kp_pos)
        truth_quat.append(kp_quat)
    return ({k: (np.array(v[0]), np.array(v[1])) for k, v in roles.items()},
            np.array(truth_pos), np.array(truth_quat))


def _rotate(quat, vec):
    from humi.geometry import quat_rotate

    return quat_rotate(quat, vec)


def _write_recording(directory, start: float, roles: dict, prompt: str, fps: float = 120.0):
    n = len(roles["root"][0])
    frames = [{"timestamp": start + i / fps,
               **{f"{r}_pose": {"position": p[i].tolist(), "quaternion_wxyz": q[i].tolist()}
                  for r, (p, q) in roles.items()}} for i in range(n)]
    name = datetime.fromtimestamp(start).strftime("recording_%Y.%m.%d_%H.%M.%S.%f.json")
    path = directory / name
    path.write_text(json.dumps({"episode": frames, "prompt": prompt}, indent=4))
    return path


@pytest.fixture(scope="module")
def their_recordings(tmp_path_factory, robot):
    """Two good episodes, one with a frame missing a role, one with a non-unit quaternion."""
    directory = tmp_path_factory.mktemp("recordings_htc")
    truth = []
    for k, (start, prompt) in enumerate(((T0, "pick up the ring"), (T0 + 20.0,
                                                                    "put it on the shelf"))):
        q = _motion(robot, 2.0, phase=0.7 * k)
        roles, tpos, tquat = _poses(robot, q)
        _write_recording(directory, start, roles, prompt)
        truth.append((start, tpos, tquat))
    roles, _, _ = _poses(robot, _motion(robot, 0.2))
    broken = _write_recording(directory, T0 + 40.0, roles, "broken")
    data = json.loads(broken.read_text())
    del data["episode"][5]["left_foot_pose"]
    broken.write_text(json.dumps(data))
    bad_quat = _write_recording(directory, T0 + 50.0, roles, "bad quaternion")
    data = json.loads(bad_quat.read_text())
    data["episode"][3]["right_hand_pose"]["quaternion_wxyz"] = [0.5, 0.0, 0.0, 0.0]
    bad_quat.write_text(json.dumps(data))
    return directory, truth, broken, bad_quat


def test_their_recordings_become_one_calibrated_session(their_recordings, robot, tmp_path):
    from humi.capture.session import Session
    from humi.robot import KEYPOINT_NAMES

    directory, truth, broken, bad_quat = their_recordings
    out = tmp_path / "session"
    proc = run_cli("import", "humi-recordings", str(directory), "--out", str(out), "--json")
    report = json.loads(proc.stdout)
    assert [e["prompt"] for e in report["episodes"]] == ["pick up the ring",
                                                         "put it on the shelf"]
    # The bad files are named with their frame, and the good ones still imported.
    assert any(broken.name in s and "frame 5" in s and "left_foot_pose" in s
               for s in report["skipped"])
    assert any(bad_quat.name in s and "frame 3" in s and "norm" in s for s in report["skipped"])
    assert broken.name in proc.stderr
    session = Session.open(out)
    assert [(e.label, e.accepted) for e in session.episodes] == [
        ("pick up the ring", True), ("put it on the shelf", True)]
    calibration = session.calibration
    assert calibration.floor_height == pytest.approx(FLOOR, abs=1e-3)
    # The demonstrator here is the G1 itself (its pelvis at the robot's height); the default
    # preset's IK target is their 0.763 m, as theirs scales it.
    assert calibration.pelvis_height_scale == pytest.approx(
        0.763 / robot.standing_pelvis_height, abs=2e-3)
    assert [e.start for e in session.episodes] == [start for start, _, _ in truth]
    for start, tpos, tquat in truth:
        for k, role in enumerate(KEYPOINT_NAMES):
            stream = session.streams[role]
            inside = (stream.time >= start - 1e-9) & (stream.time <= start + 2.0)
            assert inside.sum() == len(tpos) and stream.time[inside][0] == start  # Unix clock
            pos, quat = calibration.apply(role, stream.pos[inside], stream.quat[inside])
            truth_pos = tpos[:, k] - [0.0, 0.0, FLOOR]
            assert np.abs(pos - truth_pos).max() < 1e-3, (role, np.abs(pos - truth_pos).max())
            assert np.degrees(quat_distance(quat, tquat[:, k])).max() < 0.1, role


def test_a_preset_scales_the_pelvis_to_its_own_standing_height(their_recordings, tmp_path):
    """Their IK targets each preset's own standing pelvis height (0.763 m default, 0.6 m
    pick-low): the import's scale takes the demonstrator's standing pelvis there."""
    from humi.capture.session import Session

    directory = their_recordings[0]
    for preset, height in (("default", 0.763), ("pick-low", 0.6)):
        out = tmp_path / preset
        run_cli("import", "humi-recordings", str(directory), "--out", str(out), "--preset",
                preset)
        calibration = Session.open(out).calibration
        assert calibration.pelvis_height_scale * calibration.standing_pelvis_height == \
            pytest.approx(height, abs=1e-9), preset


def test_a_task_preset_changes_the_tracker_offsets(their_recordings, robot):
    from humi.interop.humi_recordings import PRESETS, keypoints, read_recording
    from humi.robot import KEYPOINT_NAMES

    directory = their_recordings[0]
    rec = read_recording(sorted(directory.glob("recording_*.json"))[0])
    pos_default, _ = keypoints(rec, PRESETS["default"], robot)
    pos_pick, _ = keypoints(rec, PRESETS["pick"], robot)
    pelvis, foot = KEYPOINT_NAMES.index("pelvis"), KEYPOINT_NAMES.index("left_foot")
    # pick: the waist tracker 0.22 m behind the pelvis instead of 0.10 m ahead; feet 0.18 m.
    assert np.linalg.norm(pos_pick[0, pelvis] - pos_default[0, pelvis]) == pytest.approx(
        0.32, abs=1e-6)
    assert np.linalg.norm(pos_pick[0, foot] - pos_default[0, foot]) == pytest.approx(
        0.08, abs=1e-6)


def test_unreadable_inputs_are_refused_with_nothing_written(tmp_path):
    from humi.cli import main

    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["import", "humi-recordings", str(empty), "--out", str(tmp_path / "s")]) == 2
    assert not (tmp_path / "s").exists()


def _write_ik(directory, start: float, q: np.ndarray, prompt: str, fps: float = 120.0):
    frames = [{"timestamp": start + i / fps, "q": qi.tolist()} for i, qi in enumerate(q)]
    name = datetime.fromtimestamp(start).strftime("recording_%Y.%m.%d_%H.%M.%S.%f.json")
    (directory / name).write_text(json.dumps({"mjcf_path": "g1_29dof_rev_1_0.xml",
                                              "episode": frames, "prompt": prompt}))
    return directory / name


def test_their_ik_files_become_motion_files(robot, tmp_path):
    """Their configurations, a wrist-yaw angle included (a wrist in their IK, the gripper drive
    in humi's), re-solved by humi's IK: the motion holds the grippers at the drive's zero, its
    TCPs where their hand points were (the residual reported), the keypoint fields of humi
    process's motions, the base where theirs went."""
    from humi.datasets import Motion, MotionLibrary
    from humi.interop.humi_ik import read_ik_episode, realised_keypoints, resample
    from humi.robot import KEYPOINT_NAMES

    directory = tmp_path / "ik"
    directory.mkdir()
    q = _motion(robot, 1.5)
    wrist = robot.joint_qpos_adr[list(robot.joint_names).index("left_wrist_yaw_joint")]
    q[:, wrist] = 0.3 * np.sin(np.arange(len(q)) / 120.0 * 3.0)  # their wrist turns
    path = _write_ik(directory, T0, q, "pick up the ring")
    bad = _write_ik(directory, T0 + 10, q[:, :35], "short q")
    out = tmp_path / "motions"
    report = json.loads(run_cli("import", "humi-ik", str(directory), "--out", str(out),
                                "--json").stdout)
    assert len(report["motions"]) == 1 and bad.name in report["skipped"][0]
    assert "35 numbers" in report["skipped"][0]
    motion = Motion.load(out / "episode_0001.npz")
    assert motion.fps == 50.0 and len(MotionLibrary(out)) == 1
    info = json.loads((out / "episode_0001.json").read_text())
    assert info["prompt"] == "pick up the ring" == motion.prompt
    # Their hand points: humi's TCP site with their angles (the same site: their hand_site).
    qpos = resample(read_ik_episode(path), 50.0)
    theirs = realised_keypoints(robot, qpos, motion.time)
    assert list(motion.keypoint_names) == list(KEYPOINT_NAMES)
    assert motion.keypoint_valid.all()
    np.testing.assert_allclose(motion.keypoint_pos_w, theirs.pos, atol=1e-9)
    for side in ("left_gripper", "right_gripper"):
        k = KEYPOINT_NAMES.index(side)
        achieved = realised_keypoints(robot, _qpos_of(robot, motion), motion.time).pos[:, k]
        error = np.linalg.norm(achieved - theirs.pos[:, k], axis=1)
        assert np.percentile(error, 95) < 0.005, side
        assert info["tcp_residual_m"][side]["p95"] == pytest.approx(np.percentile(error, 95),
                                                                    abs=1e-4)
    names = list(motion.joint_names)
    for side in ("left", "right"):
        assert np.abs(motion.joint_pos[:, names.index(f"{side}_wrist_yaw_joint")]).max() < 1e-9
    np.testing.assert_allclose(motion.body_pos_w[:, 0], qpos[:, :3], atol=0.01)


def _qpos_of(robot, motion) -> np.ndarray:
    """(T, 36) configurations of a motion file: base pose from its pelvis body, joints."""
    qpos = np.zeros((motion.num_frames, robot.model.nq))
    qpos[:, :3], qpos[:, 3:7] = motion.body_pos_w[:, 0], motion.body_quat_w[:, 0]
    qpos[:, robot.joint_qpos_adr] = motion.joint_pos
    return qpos


def test_implausible_recordings_are_skipped_saying_why(robot, tmp_path):
    """Each file the import cannot trust is named with its reason, before anything is
    allocated for it, and the others import: left and right hands swapped (humi calibrate's
    check), one frame, a span of 1e9 s (a clock error: humi.spans's rule, as humi process's),
    a 2 GiB file (sparse: never read); their IK files the same."""
    directory = tmp_path / "recordings_htc"
    directory.mkdir()
    roles, _, _ = _poses(robot, _motion(robot, 1.0))
    _write_recording(directory, T0, roles, "good")
    swapped = dict(roles, left_hand=roles["right_hand"], right_hand=roles["left_hand"])
    crossed = _write_recording(directory, T0 + 20.0, swapped, "hands swapped")
    one = _write_recording(directory, T0 + 40.0, {r: (p[:1], q[:1]) for r, (p, q)
                                                  in roles.items()}, "one frame")
    late = _write_recording(directory, T0 + 60.0, roles, "1e9 s")
    data = json.loads(late.read_text())
    data["episode"][-1]["timestamp"] += 1e9
    late.write_text(json.dumps(data))
    huge = directory / datetime.fromtimestamp(T0 + 80.0).strftime(
        "recording_%Y.%m.%d_%H.%M.%S.%f.json")
    with open(huge, "wb") as f:
        f.truncate(2 << 30)
    report = json.loads(run_cli("import", "humi-recordings", str(directory), "--out",
                                str(tmp_path / "session"), "--json").stdout)
    assert [e["prompt"] for e in report["episodes"]] == ["good"]
    reasons = {Path(line.split(":")[0]).name: line for line in report["skipped"]}
    assert "hands swapped" not in reasons and len(reasons) == 4
    assert "the left gripper is right of the right gripper" in reasons[crossed.name]
    assert "one frame" in reasons[one.name]
    assert "implausible span" in reasons[late.name] and "3600" in reasons[late.name]
    assert "2048 MiB" in reasons[huge.name] and "not read" in reasons[huge.name]
    ik = tmp_path / "ik"
    ik.mkdir()
    q = _motion(robot, 1.0)
    _write_ik(ik, T0, q, "good")
    far = _write_ik(ik, T0 + 10.0, q, "far")
    data = json.loads(far.read_text())
    data["episode"][-1]["timestamp"] += 1e9
    far.write_text(json.dumps(data))
    report = json.loads(run_cli("import", "humi-ik", str(ik), "--out", str(tmp_path / "m"),
                                "--json").stdout)
    assert len(report["motions"]) == 1
    assert far.name in report["skipped"][0] and "implausible span" in report["skipped"][0]


def test_export_lerobot_openhlm_layout_refuses_keypoints():
    """Issue 36: --layout openhlm fixes the state and actions, so --keypoints is refused
    rather than ignored; without it the humi layout keeps its default interface."""
    from humi.errors import ConfigError
    from humi.interop.config import LeRobotExportConfig

    with pytest.raises(ConfigError, match="--keypoints ee with --layout openhlm"):
        LeRobotExportConfig(layout="openhlm", keypoints="ee")
    assert LeRobotExportConfig().interface == "ee_pelvis"
    assert LeRobotExportConfig(keypoints="ee").interface == "ee"
