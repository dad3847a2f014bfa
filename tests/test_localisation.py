"""Robot-side localisation: the pelvis tracker calibrated on the simulated G1 with a
deliberately offset "tracker", then the deployed pelvis pose through the calibration."""

import json

import numpy as np
import pytest

from humi.geometry import quat_distance, quat_from_euler, quat_multiply
from humi.robot import KinematicModel
from tests.conftest import free_port_pair, run_main, run_ok

TRUE_MOUNT_POS = np.array([-0.12, 0.01, 0.07])
TRUE_MOUNT_QUAT = quat_from_euler([8.0, -5.0, 3.0], "xyz", degrees=True)
TRACKER_FLOOR = 0.4
"""The floor's height in the tracker's world: not zero, so forgetting it shows."""


@pytest.fixture(scope="module")
def standing():
    """The simulated G1 at rest in its natural posture, feet flat at 0.3, -0.2 facing 0.7 rad,
    with a tracker mounted off the nominal mount (8 deg roll, -5 deg pitch, 7 cm up)."""
    from humi.deploy.backends import SimBackend, SimTracker
    from humi.deploy.localisation import standing_pelvis
    from humi.deploy.sim import SimulatedG1
    from humi.geometry import with_heading
    from humi.robot import default_robot

    robot = default_robot()
    sim = SimulatedG1(list(robot.joint_names))
    joints = robot.natural_qpos[robot.joint_qpos_adr]
    height, tilt = standing_pelvis(KinematicModel.from_robot(robot), robot.joint_names, joints)
    backend = SimBackend(sim, joints, np.array([0.3, -0.2, height]), with_heading(tilt, 0.7))
    tracker = SimTracker(sim, TRUE_MOUNT_POS, TRUE_MOUNT_QUAT, floor_z=TRACKER_FLOOR)
    return robot, sim, backend, tracker


@pytest.fixture(scope="module")
def calibrated(standing):
    """The calibration from one still second of the standing robot (before any test moves
    the simulation)."""
    from humi.deploy.localisation import PelvisMount, calibrate_pelvis_tracker, record_standing

    robot, sim, backend, tracker = standing
    pos, quat, joints, imu = record_standing(backend, tracker, sim.control_dt, 1.0)
    # The mount as designed: right in x, y and heading; its tilt and height are unknown.
    nominal = PelvisMount(pos=(-0.12, 0.01, 0.0),
                          quat=tuple(quat_from_euler([0, 0, 3.0], "xyz", degrees=True)))
    return calibrate_pelvis_tracker(pos, quat, joints, KinematicModel.from_robot(robot),
                                    robot.joint_names, TRACKER_FLOOR, nominal, imu,
                                    tracker="sim")


def test_the_calibration_recovers_the_mount_and_the_floor(standing, calibrated):
    _, sim, _, _ = standing
    cal = calibrated
    np.testing.assert_allclose(cal.tracker_pos, TRUE_MOUNT_POS, atol=1e-3)
    assert np.degrees(quat_distance(cal.tracker_quat, TRUE_MOUNT_QUAT)) < 0.05
    assert cal.floor_z == TRACKER_FLOOR
    # The kinematic standing height is the simulated pelvis's height above its floor.
    assert cal.standing_height == pytest.approx(sim.data.xpos[sim.pelvis][2], abs=1e-3)
    assert cal.imu_tilt_disagreement_deg < 0.1


def test_a_moving_tracker_is_refused(standing):
    from humi.deploy.localisation import calibrate_pelvis_tracker
    from humi.errors import HumiError

    robot = standing[0]
    pos = np.zeros((10, 3))
    pos[:, 0] = np.linspace(0, 0.1, 10)
    with pytest.raises(HumiError, match="must stand still"):
        calibrate_pelvis_tracker(pos, np.tile([1.0, 0, 0, 0], (10, 1)),
                                 np.zeros((10, 29)), KinematicModel.from_robot(robot),
                                 robot.joint_names)


def test_the_deployed_pelvis_is_the_calibrated_one(standing, calibrated, walk_motions,
                                                   tmp_path):
    """Through the sim backend, as on the robot: pose from the calibrated tracker (heading,
    position) and the IMU (roll, pitch), base velocity from the calibrated tracker."""
    from humi.datasets import Motion
    from humi.deploy.backends import SimBackend
    from humi.deploy.controller import RobotState
    from humi.deploy.localisation import Localiser, PelvisTrackerCalibration

    _, sim, _, tracker = standing
    calibrated.save(tmp_path / "robot.json")
    cal = PelvisTrackerCalibration.load(tmp_path / "robot.json")
    motion = Motion.load(walk_motions / "walk.npz")
    backend = SimBackend(sim, motion.joint_pos[0], motion.body_pos_w[0, 0],
                         motion.body_quat_w[0, 0], tracker=tracker, localiser=Localiser(cal))
    errors, angles, raw_errors, speed_errors, v_est, v_true = [], [], [], [], [], []
    for i in range(0, min(200, motion.num_frames)):
        t = i / motion.fps
        sim.set_pose(RobotState(t, motion.joint_pos[i], motion.joint_vel[i], np.zeros(3),
                                np.zeros(3), motion.body_pos_w[i, 0], motion.body_quat_w[i, 0]))
        state = backend.read(t)
        errors.append(np.linalg.norm(state.base_pos - motion.body_pos_w[i, 0]))
        angles.append(np.degrees(quat_distance(state.base_quat, motion.body_quat_w[i, 0])))
        raw_errors.append(np.linalg.norm(tracker()[0] - motion.body_pos_w[i, 0]))
        if i >= 25:  # after the velocity filter's start
            v_est.append(backend.localiser.velocity_w.copy())
            v_true.append(motion.body_lin_vel_w[i, 0])
            speed_errors.append(np.linalg.norm(v_est[-1] - v_true[-1]))
    assert max(errors) < 2e-3 and max(angles) < 0.1
    assert min(raw_errors) > 0.3  # the raw tracker: off by its mount and the floor
    # The filtered velocity lags the walk's bobbing a little (0.11 m/s here) but not its pace.
    assert np.mean(speed_errors) < 0.15, np.mean(speed_errors)
    np.testing.assert_allclose(np.mean(v_est, axis=0), np.mean(v_true, axis=0), atol=0.03)


def test_roll_and_pitch_come_from_the_imu_heading_from_the_tracker(standing, calibrated):
    """An IMU's yaw is on its own arbitrary reference: it never reaches the pose."""
    from humi.deploy.localisation import Localiser
    from humi.geometry import heading

    _, sim, _, tracker = standing
    truth = sim.data.xquat[sim.pelvis].copy()
    imu = quat_multiply(quat_from_euler([0, 0, 1.0], "xyz"), truth)  # yaw off by 1 rad
    _, quat, _ = Localiser(calibrated)(0.0, *tracker(), imu_quat=imu)
    assert np.degrees(quat_distance(quat, truth)) < 0.05
    assert heading(quat) == pytest.approx(heading(truth), abs=1e-3)


def test_calibrate_robot_and_deploy_through_the_cli(tmp_path, lowlevel_chain):
    out = tmp_path / "robot.json"
    mount = "--sim-tracker=-0.12,0.01,0.07,8,-5,3"
    printed = json.loads(run_ok("calibrate", "robot", "--backend", "sim", mount,
                                "--sim-tracker-floor", "0.4", "--floor-z", "0.4",
                                "--mount=-0.12,0.01,0,0,0,3", "--out", out))
    np.testing.assert_allclose(printed["tracker_pos"], TRUE_MOUNT_POS, atol=1e-3)
    assert json.loads(out.read_text())["schema"] == "humi.robot_calibration/1"
    deploy = ["deploy", "lowlevel", "--policy", str(lowlevel_chain["policy"]), "--backend",
              "sim", "--port", str(free_port_pair())]
    # The node runs on the calibrated simulated tracker (waiting: no high level here).
    ran = run_ok(*deploy, mount, "--sim-tracker-floor", "0.4", "--robot-calibration", out,
                 "--duration", "0.5", "--json")
    assert json.loads(ran.strip().splitlines()[-1])["mode"] == "waiting"
    # A robot calibration is refused where it cannot apply, and a garbage file is named.
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    for extra, words in ((["--robot-calibration", str(out)], "needs --sim-tracker"),
                         ([mount], "needs --robot-calibration"),
                         ([mount, "--robot-calibration", str(bad)], "not a robot calibration")):
        code, _, err = run_main(*deploy, *extra)
        assert code == 2 and words in err, err
