"""Low-level motion files: mjlab layout, kinematic consistency, round trip."""

import numpy as np
import pytest

from humi.datasets import MJLAB_KEYS, Motion, motion_from_qpos
from humi.errors import HumiError
from humi.geometry import angular_velocity
from humi.robot.random_motion import random_robot_motion


@pytest.fixture(scope="module")
def motion(robot):
    _, qpos = random_robot_motion(robot, seconds=2.0, fps=50.0, seed=7)
    return qpos, motion_from_qpos(robot, qpos, 50.0)


def test_layout(motion, robot):
    qpos, m = motion
    n = len(qpos)
    assert m.joint_pos.shape == (n, 29) and m.joint_vel.shape == (n, 29)
    for key in ("body_pos_w", "body_lin_vel_w", "body_ang_vel_w"):
        assert getattr(m, key).shape == (n, 30, 3)
    assert m.body_quat_w.shape == (n, 30, 4)
    np.testing.assert_allclose(m.body_pos_w[:, 0], qpos[:, :3], atol=1e-12)  # pelvis = base
    assert m.body_names == robot.body_names


def test_velocities_match_finite_differences_on_smooth_motion(motion):
    _, m = motion
    dt = 1.0 / m.fps
    inner = slice(2, -2)
    lin = np.gradient(m.body_pos_w, dt, axis=0)
    ang = angular_velocity(m.body_quat_w, dt, "world")
    np.testing.assert_allclose(m.body_lin_vel_w[inner], lin[inner], atol=2e-3)
    np.testing.assert_allclose(m.body_ang_vel_w[inner], ang[inner], atol=2e-3)
    np.testing.assert_allclose(
        m.joint_vel[inner], np.gradient(m.joint_pos, dt, axis=0)[inner], atol=1e-9
    )


def test_round_trip(tmp_path, motion):
    _, m = motion
    path = tmp_path / "sub" / "m.npz"
    m.save(path)
    assert not list(path.parent.glob("*.partial*"))
    with np.load(path) as data:
        assert set(MJLAB_KEYS) <= set(data.files)
        assert data["fps"].shape == (1,)
    back = Motion.load(path)
    assert back.fps == m.fps and back.joint_names == m.joint_names
    np.testing.assert_allclose(back.body_pos_w, m.body_pos_w, atol=1e-6)


def test_load_rejects_other_files(tmp_path):
    path = tmp_path / "x.npz"
    np.savez(path, joint_pos=np.zeros((3, 29)))
    with pytest.raises(HumiError, match="not a motion file"):
        Motion.load(path)
