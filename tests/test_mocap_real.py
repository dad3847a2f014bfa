"""Every real CMU clip in ../shared/data/mocap parses and retargets to a valid G1 motion."""

import mujoco
import numpy as np
import pytest

from humi.capture import BVHSource
from humi.retarget import retarget
from tests.conftest import MOCAP, require_shared

CLIPS = {
    "cmu_13_29_squats_bendover_jumpingjacks.bvh": "A",
    "cmu_12_01_walk.bvh": "A",
    "cmu_131_01_start_walk_stop_3dsmax.bvh": "B",
    "cmu_06_15_dribble_shoot_ccrig.bvh": "C",
    "cmu_02_10_wash_self_ccrig.bvh": "C",
}


@pytest.fixture(scope="module", params=sorted(CLIPS))
def retargeted(request, robot):
    path = require_shared(MOCAP / request.param)
    return request.param, retarget(path, robot=robot)


def test_family_and_calibration(mocap_dir):
    for name, family in CLIPS.items():
        source = BVHSource(mocap_dir / name)
        assert source.mapping.family == family, name
        c = source.calibration
        assert 0.8 < c.standing_pelvis_height < 1.15, (name, c)
        assert 0.02 < c.ankle_height < 0.15, (name, c)
        targets = source.targets()
        # Planted feet rest on the floor (z = 0) after calibration.
        soles = targets.pos[:, 3:, 2]
        assert abs(np.percentile(soles.min(axis=1), 10)) < 0.03, name
        assert np.all(np.isfinite(targets.pos)) and np.all(np.isfinite(targets.quat))


def _rescaled_bvh(src, dst, factor):
    """The clip with every length (OFFSETs, End Sites, the root's position channels) times
    ``factor``: what an exporter writing another unit produces (3dsMax in metres, ...)."""
    out, motion = [], False
    for line in src.read_text().splitlines():
        words = line.split()
        if words and words[0] == "OFFSET":
            line = line[:line.index("OFFSET")] + "OFFSET " + " ".join(
                f"{float(w) * factor:.6f}" for w in words[1:])
        elif words and words[0] == "MOTION":
            motion = True
        elif motion and words and words[0] not in ("Frames:", "Frame"):
            words[:3] = [f"{float(w) * factor:.6f}" for w in words[:3]]
            line = " ".join(words)
        out.append(line)
    dst.write_text("\n".join(out) + "\n")
    return dst


@pytest.mark.parametrize("unit, metres", [("metres", 1.0), ("inches", 0.0254),
                                          ("centimetres", 0.01)])
def test_the_bvh_unit_is_found_from_the_skeleton(mocap_dir, tmp_path, unit, metres):
    """CMU 131 as a 3dsMax export in metres (the issue's 'standing pelvis 0.052 m'), or in
    inches or centimetres: the same demonstrator comes out, and --bvh-scale overrides."""
    from humi.capture.mocap import CMU_UNIT, MocapConfig

    original = mocap_dir / "cmu_131_01_start_walk_stop_3dsmax.bvh"
    clip = _rescaled_bvh(original, tmp_path / f"131_01_{unit}.bvh", CMU_UNIT / metres)
    reference = BVHSource(original).calibration
    found = BVHSource(clip)
    assert found.metres_per_unit == pytest.approx(metres)
    assert found.calibration.standing_pelvis_height == pytest.approx(
        reference.standing_pelvis_height, abs=1e-3)
    same = BVHSource(original).targets().pos
    np.testing.assert_allclose(found.targets().pos[:, 0], same[:, 0], atol=1e-3)  # pelvis
    # The grippers' and feet's frames are aligned at one standing frame, which rounding in
    # the rescaled file may move by a frame: a few millimetres.
    np.testing.assert_allclose(found.targets().pos, same, atol=0.015)
    forced = BVHSource(clip, MocapConfig(metres_per_unit=2 * metres))
    assert forced.calibration.standing_pelvis_height == pytest.approx(
        2 * reference.standing_pelvis_height, abs=2e-3)


def test_family_a_skips_its_synthetic_t_pose(mocap_dir):
    source = BVHSource(mocap_dir / "cmu_12_01_walk.bvh")
    assert source.targets().num_frames == source.clip.num_frames - 1


def test_joints_inside_limits(retargeted, robot):
    name, result = retargeted
    lim = robot.joint_limits
    jp = result.motion.joint_pos
    assert np.all(jp >= lim[:, 0] - 1e-5) and np.all(jp <= lim[:, 1] + 1e-5), name
    assert result.report["joint_limit_violations"] == 0
    assert result.report["min_collision_distance"] > 0.0, name


def test_body_poses_are_forward_kinematics_of_joint_pos(retargeted, robot):
    _, result = retargeted
    m = result.motion
    data = mujoco.MjData(robot.model)
    for t in range(0, m.num_frames, 7):
        data.qpos[:] = robot.joint_pos_to_qpos(
            m.joint_pos[t], m.body_pos_w[t, 0], m.body_quat_w[t, 0]
        )
        mujoco.mj_kinematics(robot.model, data)
        np.testing.assert_allclose(data.xpos[1:], m.body_pos_w[t], atol=2e-5)
        dots = np.abs(np.sum(data.xquat[1:] * m.body_quat_w[t], axis=1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-5)


def test_velocities_agree_with_finite_differences(retargeted):
    """Joint velocities are central differences; body velocities follow from them.

    Body velocities are the rigid-body velocities of the differenced configuration, so they
    match differencing the body positions up to O(dt^2) terms. Real clips have bursts at
    the IK's speed bounds (unreachable targets, mocap glitches) where those terms are large,
    so the bound holds for typical frames (median, 90th percentile) in every clip.
    """
    name, result = retargeted
    m = result.motion
    dt = 1.0 / m.fps
    inner = slice(1, -1)
    jv = np.gradient(m.joint_pos.astype(float), dt, axis=0)
    np.testing.assert_allclose(m.joint_vel[inner], jv[inner], atol=1e-3)
    lv = np.gradient(m.body_pos_w.astype(float), dt, axis=0)
    err = np.linalg.norm(m.body_lin_vel_w[inner] - lv[inner], axis=-1)
    assert np.median(err) < 0.01, name
    assert np.percentile(err, 90) < 0.2, name
    if name == "cmu_12_01_walk.bvh":
        assert np.percentile(err, 95) < 0.05 * np.linalg.norm(lv, axis=-1).max()
    # The IK's frame-to-frame bound caps joint speeds at 15 rad/s (a central difference of two
    # bounded steps stays within the bound).
    assert np.abs(m.joint_vel).max() <= 15.0 + 1e-3


def test_report_fields(retargeted):
    name, result = retargeted
    r = result.report
    for key in (
        "frames",
        "fps",
        "ik_frames_per_second",
        "residuals",
        "feasible_fraction",
        "min_collision_distance",
        "joint_limit_violations",
    ):
        assert key in r, key
    assert r["fps"] == 50.0 and r["frames"] == result.motion.num_frames
    assert 0.0 <= r["feasible_fraction"] <= 1.0
    if name == "cmu_12_01_walk.bvh":
        assert r["feasible_fraction"] > 0.95  # an ordinary walk is within the G1's reach


def test_loads_in_mjlab_motion_loader(tmp_path, robot, mocap_dir):
    torch = pytest.importorskip("torch")
    from mjlab.tasks.tracking.mdp.commands import MotionLoader

    result = retarget(mocap_dir / "cmu_12_01_walk.bvh", robot=robot)
    path = tmp_path / "walk.npz"
    result.motion.save(path)
    loader = MotionLoader(str(path), torch.arange(len(robot.body_names)))
    assert loader.time_step_total == result.motion.num_frames
    assert tuple(loader.body_pos_w.shape) == (result.motion.num_frames, 30, 3)
    np.testing.assert_allclose(loader.joint_pos.numpy(), result.motion.joint_pos, atol=1e-6)
