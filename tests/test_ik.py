"""Whole-body IK: accuracy on known-feasible motions, collision avoidance, scaling, dropouts."""

import mujoco
import numpy as np
import pytest

from humi.ik import IKConfig
from humi.ik.solver import WholeBodyIK, forward_keypoints
from humi.keypoints import KeypointTargets
from humi.robot import KEYPOINT_NAMES
from humi.robot.random_motion import random_robot_motion


def fk_targets(robot, seed, seconds=3.0):
    pairs = WholeBodyIK(robot).monitor.geom_pairs
    t, qpos = random_robot_motion(robot, seconds=seconds, fps=50.0, seed=seed, geom_pairs=pairs)
    pos, quat = forward_keypoints(robot, qpos)
    return KeypointTargets.create(t, pos, quat), qpos


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_recovers_fk_targets_within_1mm_1deg(robot, seed):
    targets, _ = fk_targets(robot, seed)
    result = WholeBodyIK(robot).solve_batch(targets)
    rep = result.report
    assert np.nanmax(rep.position_error) < 1e-3
    assert np.nanmax(rep.orientation_error_deg) < 1.0
    assert rep.feasible_fraction == 1.0
    assert rep.joint_limit_violations == 0
    wrist_yaw = result.qpos[:, robot.joint_qpos_adr][:, robot.gripper_joint_index]
    np.testing.assert_allclose(wrist_yaw, 0.0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_streaming_default_budget_within_5mm_3deg(robot, seed):
    targets, _ = fk_targets(robot, seed)
    result = WholeBodyIK(robot).solve_streaming(targets)
    assert np.nanmax(result.report.position_error) < 5e-3
    assert np.nanmax(result.report.orientation_error_deg) < 3.0
    assert np.all(result.iterations == IKConfig().streaming.iterations)


def hand_into_torso_targets(robot):
    """Natural pose; the left gripper target slides through the torso and stays there."""
    pos, quat = forward_keypoints(robot, robot.natural_qpos)
    n = 100
    t = np.arange(n) / 50.0
    pos = np.repeat(pos, n, axis=0)
    quat = np.repeat(quat, n, axis=0)
    data = mujoco.MjData(robot.model)
    data.qpos[:] = robot.natural_qpos
    mujoco.mj_kinematics(robot.model, data)
    # Aim through the torso, past its centre line toward the right side.
    torso = data.geom("torso_collision").xpos + np.array([0.0, -0.06, 0.0])
    k = KEYPOINT_NAMES.index("left_gripper")
    start = pos[0, k].copy()
    s = np.clip(t / 1.2, 0.0, 1.0)[:, None]
    pos[:, k] = (1 - s) * start + s * torso
    return KeypointTargets.create(t, pos, quat)


@pytest.mark.parametrize("mode", ["streaming", "batch"])
def test_hand_pushed_into_torso_stops_outside_and_is_flagged(robot, mode):
    targets = hand_into_torso_targets(robot)
    ik = WholeBodyIK(robot)
    result = ik.solve_streaming(targets) if mode == "streaming" else ik.solve_batch(targets)
    rep = result.report
    margin = ik.config.collision.margin
    assert rep.min_collision_distance.min() >= margin - 1e-3
    k = KEYPOINT_NAMES.index("left_gripper")
    assert rep.unreachable_keypoints[-10:, k].all(), "frames with the hand inside must be flagged"
    assert not rep.unreachable[:5].any()
    assert rep.summary()["worst_frames"][0]["keypoint"] == "left_gripper"


def test_without_collision_limit_the_hand_enters_the_torso(robot):
    targets = hand_into_torso_targets(robot)
    config = IKConfig()
    config.collision.enabled = False
    result = WholeBodyIK(robot, config).solve_batch(targets)
    assert result.report.min_collision_distance.min() < 0.0  # the limit is what stops it


def test_the_solver_solves_the_targets_as_given(robot):
    """The IK scales nothing: targets in the robot's convention are solved as they are, in
    both modes (the one conversion is KeypointTargets.in_robot_convention)."""
    targets, _ = fk_targets(robot, 3, seconds=1.0)
    scaled = targets.in_robot_convention(0.9)
    ik = WholeBodyIK(robot, IKConfig())
    for result in (ik.solve_batch(scaled), ik.solve_streaming(scaled)):
        np.testing.assert_array_equal(result.targets.pos, scaled.pos)
        assert result.targets.pelvis_height_scale == 0.9


def test_dropped_out_keypoint_holds_its_last_target(robot):
    targets, _ = fk_targets(robot, 4, seconds=2.0)
    k = KEYPOINT_NAMES.index("right_gripper")
    valid = targets.valid.copy()
    pos = targets.pos.copy()
    valid[40:65, k] = False  # half a second without the right gripper tracker
    pos[40:65, k] = np.nan
    broken = KeypointTargets.create(targets.time, pos, targets.quat, valid)
    ik = WholeBodyIK(robot)
    qpos = np.array(
        [
            ik.stream(broken.pos[t], broken.quat[t], broken.valid[t])
            for t in range(broken.num_frames)
        ]
    )
    tcp, _ = forward_keypoints(robot, qpos)
    held = tcp[41:65, k]
    assert np.linalg.norm(held - targets.pos[39, k], axis=1).max() < 5e-3
    assert np.all(np.isfinite(qpos))


def test_feasibility_report_summary(robot):
    targets, _ = fk_targets(robot, 5, seconds=1.0)
    summary = WholeBodyIK(robot).solve_batch(targets).report.summary()
    assert summary["frames"] == targets.num_frames
    assert set(summary["residuals"]) == set(KEYPOINT_NAMES)
    for r in summary["residuals"].values():
        assert r["position_max_m"] >= r["position_mean_m"] >= 0
    assert summary["joint_limit_violations"] == 0
    assert summary["min_collision_distance"] > 0
