"""The student: its observation (by hand, in mjlab, in the runtime), DAgger, ONNX, sim2sim."""

import json
import math

import numpy as np
import pytest
import torch

from humi.geometry import quat_from_euler
from humi.lowlevel import student_torch
from humi.lowlevel.student import (
    ObservationHistory,
    StudentObservationConfig,
    keypoint_command,
)
from tests.conftest import run_main


def test_waypoints_and_sizes_follow_the_appendix():
    c = StudentObservationConfig()
    np.testing.assert_allclose(c.waypoint_offsets_s, np.arange(1, 11) * 0.2)
    assert c.keypoints == ("pelvis", "left_gripper", "right_gripper")
    assert StudentObservationConfig(interface="ee").command_dim == 10 * 2 * 15
    assert c.command_dim == 10 * (2 * 15 + 6)
    assert StudentObservationConfig(interface="ee_pelvis_feet").command_dim == 10 * (30 + 18)
    # 25 steps of 29 joints, 3 + 3 + 3 base numbers and 27 actions, then the command.
    assert sum(size for _, size in c.layout(29, 27)) == 25 * (29 + 9 + 27) + 360


def _t(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, np.float64))[None]


def _numpy_command(config, *args) -> np.ndarray:
    return keypoint_command(config, *(a.numpy() for a in args))


def _torch_command(config, *args) -> np.ndarray:
    return student_torch.keypoint_command(config, *args).numpy()


@pytest.mark.parametrize("command", [_numpy_command, _torch_command], ids=["numpy", "torch"])
def test_keypoint_command_equals_a_hand_built_vector(command):
    c = StudentObservationConfig(interface="ee_pelvis", waypoints=2)
    yaw90 = quat_from_euler([0, 0, math.pi / 2], "xyz")
    base_pos = np.array([1.0, 2.0, 0.8])
    # Reference: the pelvis walks +x in the world (its -y: it is turned 90 deg) and turns.
    ref_now = {"pelvis": (base_pos, yaw90), "left_gripper": ([1.5, 2, 1], [1, 0, 0, 0]),
               "right_gripper": ([1.5, 1.6, 1], [1, 0, 0, 0])}
    ref_pos, ref_quat = np.zeros((2, 3, 3)), np.zeros((2, 3, 4))
    for k in range(2):
        ref_pos[k] = [base_pos + np.array([0.1 * (k + 1), 0, 0]), [1.5, 2, 1], [1.5, 1.6, 1.0]]
        ref_quat[k] = [quat_from_euler([0, 0, math.pi / 2 + 0.05 * (k + 1)], "xyz"),
                       [1, 0, 0, 0], quat_from_euler([0.3, 0, 0], "xyz")]
    kp_pos = np.array([base_pos, [1.4, 2, 1], [1.5, 1.6, 1.0]])
    kp_quat = np.array([yaw90, [1, 0, 0, 0], [1, 0, 0, 0]])
    got = command(c, _t(ref_pos), _t(ref_quat), _t([ref_now[k][0] for k in c.keypoints]),
                  _t([ref_now[k][1] for k in c.keypoints]), _t(kp_pos), _t(kp_quat),
                  _t(base_pos), _t(yaw90))[0]
    # The pelvis frame turned 90 deg: world x is its -y, world y its +x.
    to_base = np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # R_b^T
    cols_identity_in_base = to_base[:, :2].reshape(-1)  # first two columns of R_b^T I
    expected = []
    for k in range(2):
        d = 0.1 * (k + 1)
        expected += [0, -d, 0, 0, 0, 0.05 * (k + 1)]  # blind pelvis
        expected += [*(to_base @ [0.5, 0, 0.2]), *cols_identity_in_base,
                     *(to_base @ [0.1, 0, 0]), 0, 0, 0]  # left gripper, 10 cm short
        r_ref = quat_from_euler([0.3, 0, 0], "xyz")
        from humi.geometry import quat_to_matrix
        expected += [*(to_base @ [0.5, -0.4, 0.2]),
                     *(to_base @ quat_to_matrix(r_ref))[:, :2].reshape(-1),
                     0, 0, 0, *(to_base @ [0.3, 0, 0])]  # right gripper, rolled 0.3 rad
    np.testing.assert_allclose(got, expected, atol=1e-9)


@pytest.mark.parametrize("interface", ["ee", "ee_pelvis", "ee_pelvis_feet"])
@pytest.mark.parametrize("blind_mode", ["relative", "absolute"])
def test_the_robot_numpy_command_equals_the_training_torch_one(interface, blind_mode):
    """The robot computes the command in NumPy, training in torch: the same numbers for
    random poses (rotations past a half turn included)."""
    config = StudentObservationConfig(interface=interface, blind_mode=blind_mode)
    rng = np.random.default_rng(7)
    n, w, m = 4, config.waypoints, len(config.keypoints)

    def quats(*shape):
        q = rng.normal(size=(*shape, 4))
        return torch.as_tensor(q / np.linalg.norm(q, axis=-1, keepdims=True))

    args = (torch.as_tensor(rng.normal(size=(n, w, m, 3))), quats(n, w, m),
            torch.as_tensor(rng.normal(size=(n, m, 3))), quats(n, m),
            torch.as_tensor(rng.normal(size=(n, m, 3))), quats(n, m),
            torch.as_tensor(rng.normal(size=(n, 3))), quats(n))
    np.testing.assert_allclose(_numpy_command(config, *args), _torch_command(config, *args),
                               atol=1e-9)


def test_history_matches_mjlab_circular_buffer():
    from mjlab.utils.buffers.circular_buffer import CircularBuffer

    sizes = {"a": 2, "b": 3}
    ours = ObservationHistory(sizes, 4)
    theirs = {k: CircularBuffer(max_len=4, batch_size=1, device="cpu") for k in sizes}
    rng = np.random.default_rng(0)
    for _ in range(6):
        values = {k: rng.normal(size=n) for k, n in sizes.items()}
        ours.push(values)
        for k, v in values.items():
            theirs[k].append(torch.tensor(v, dtype=torch.float32)[None])
        expected = torch.cat([theirs[k].buffer.reshape(1, -1) for k in ("a", "b")], -1)
        np.testing.assert_allclose(ours.flat(("a", "b")), expected[0].numpy(), atol=1e-7)


@pytest.fixture(scope="module")
def student_env(walk_motions):
    from mjlab.envs import ManagerBasedRlEnv

    from humi.lowlevel.task import humi_tracking_env_cfg

    cfg = humi_tracking_env_cfg(motions=str(walk_motions), play=True,
                                student=StudentObservationConfig())
    del cfg.events["default_joint_pos"]  # the runtime knows only the nominal default
    cfg.scene.num_envs = 1
    env = ManagerBasedRlEnv(cfg=cfg, device="cpu")
    yield env
    env.close()


def _runtime_inputs(env, t_clock: float):
    """The robot state and a chunk as the deployment runtime would get them, read from the
    mjlab environment: sensors, pelvis pose and the motion's keypoint frames."""
    from mjlab.envs import mdp as envs_mdp

    from humi.datasets import Motion, MotionLibrary
    from humi.deploy.controller import RobotState
    from humi.deploy.oracle import Demonstration
    from humi.highlevel.actions import Chunk

    cmd = env.command_manager.get_term("motion")
    robot = env.scene["robot"]
    origin = env.scene.env_origins[0].numpy()
    state = RobotState(
        time=t_clock, joint_pos=robot.data.joint_pos[0].numpy(),
        joint_vel=robot.data.joint_vel[0].numpy(),
        imu_lin_vel=envs_mdp.builtin_sensor(env, "robot/imu_lin_vel")[0].numpy(),
        imu_ang_vel=envs_mdp.builtin_sensor(env, "robot/imu_ang_vel")[0].numpy(),
        base_pos=robot.data.root_link_pos_w[0].numpy() - origin,
        base_quat=robot.data.root_link_quat_w[0].numpy())
    motion: Motion = MotionLibrary(cmd.cfg.motions).motions[0]
    config = StudentObservationConfig()
    demo = Demonstration.from_motion(motion, config.keypoints)
    phase = float(cmd.phase[0])
    times = phase + config.waypoint_offsets_s
    pos, quat, widths = demo.sample(times)
    now_pos, now_quat, _ = demo.sample([phase])
    chunk = Chunk(time=t_clock + config.waypoint_offsets_s, keypoints=config.keypoints,
                  pos=pos, quat=quat, widths=widths, reference_pos=now_pos[0],
                  reference_quat=now_quat[0], start=t_clock)
    return state, chunk


def _start(env, frame: int) -> None:
    """Reset the one environment and put its robot on the motion at ``frame``."""
    env.reset()
    cmd = env.command_manager.get_term("motion")
    cmd.start_at(torch.tensor([0]), torch.tensor([frame]))
    env.sim.forward()
    cmd.update_relative_body_poses()


def test_student_observation_in_mjlab_equals_the_runtime_one(student_env, tmp_path):
    """The same state and reference give the same vector in training (mjlab, torch) and on
    the robot (humi.deploy.controller: NumPy, the policy file's own robot model), on any
    shared clock."""
    from humi.deploy.controller import LowLevelController

    env = student_env
    _start(env, 60)
    obs = env.observation_manager.compute(update_history=True)
    state, chunk = _runtime_inputs(env, t_clock=1234.5)

    class _Meta:  # the controller needs only the metadata to build observations
        metadata = _metadata(env)

    controller = LowLevelController(_Meta())
    ours = controller.observation(state, chunk)
    theirs = obs["student"][0].numpy()
    config = controller.config
    np.testing.assert_allclose(ours[-config.command_dim:], theirs[-config.command_dim:],
                               atol=2e-5)
    # The newest history entry of each state term (after reset mjlab backfills, as we do).
    offset = 0
    for name, size in controller.layout[:-1]:
        step = size // config.history
        np.testing.assert_allclose(ours[offset + size - step: offset + size],
                                   theirs[offset + size - step: offset + size], atol=2e-5,
                                   err_msg=name)
        offset += size


def _metadata(env) -> dict:
    """What an exported policy carries, the mesh-free robot model included."""
    from humi.lowlevel.distill import deployment_metadata
    from humi.lowlevel.export import robot_model_entry

    dim = int(env.observation_manager.group_obs_dim["student"][0])
    meta = deployment_metadata(env, StudentObservationConfig(), {"hidden_dims": [8]}, dim)
    return {**meta, "robot_model": robot_model_entry()}


def test_student_never_reads_privileged_state(student_env):
    """Reference joints, velocities and the non-keypoint links change the teacher's
    observation, never the student's."""
    env = student_env
    _start(env, 40)
    cmd = env.command_manager.get_term("motion")
    env.observation_manager.compute(update_history=True)

    def observe() -> dict[str, torch.Tensor]:  # without advancing the histories
        return {g: env.observation_manager.compute_group(g).clone() for g in
                ("actor", "student")}

    before = observe()
    saved = {k: v.clone() for k, v in cmd._frames.items()}
    keypoint_bodies = {cmd.cfg.body_names.index(b) for b in
                       ("pelvis", "left_wrist_pitch_link", "right_wrist_pitch_link")}
    others = [i for i in range(len(cmd.cfg.body_names)) if i not in keypoint_bodies]
    cmd._frames["joint_pos"] += 0.3
    cmd._frames["joint_vel"] += 1.0
    cmd._frames["body_lin_vel_w"] += 1.0
    cmd._frames["body_ang_vel_w"] += 1.0
    cmd._frames["body_pos_w"][:, others] += 0.2
    cmd._refresh()
    cmd.update_relative_body_poses()
    after = observe()
    cmd._frames.update(saved)
    cmd._refresh()
    assert not torch.allclose(before["actor"], after["actor"])
    torch.testing.assert_close(before["student"], after["student"])


def test_distil_export_and_sim2sim_end_to_end(lowlevel_chain, tmp_path):
    import onnx

    from humi.lowlevel.export import check_export

    run = lowlevel_chain["student_run"]
    assert any(run.glob("events.out.tfevents.*"))
    assert "onnxruntime vs torch" in lowlevel_chain["export_stdout"]
    assert check_export(lowlevel_chain["student"], lowlevel_chain["policy"], samples=32) <= 1e-5
    props = {p.key: p.value for p in onnx.load(str(lowlevel_chain["policy"])).metadata_props}
    meta = json.loads(props["humi"])
    assert props["joint_names"].split(",") == meta["joint_names"] and len(meta["joint_names"]) == 29
    assert len(props["joint_stiffness"].split(",")) == 29
    assert len(meta["action_joint_names"]) == 27 and not any(
        "wrist_yaw" in n for n in meta["action_joint_names"])
    assert meta["observation"]["interface"] == "ee_pelvis"
    assert meta["observation"]["dim"] == 25 * (29 + 9 + 27) + 360
    code, printed, err = run_main("eval", "sim2sim", "--policy", lowlevel_chain["policy"],
                                  "--motions", lowlevel_chain["motions"], "--max-seconds", "1.0",
                                  "--json")
    assert code == 0, err
    result = json.loads(printed)
    assert result["motions"] == 1 and result["interface"] == "ee_pelvis"
    for key in ("ee_position_mean_mm", "ee_position_p95_mm", "success_rate"):
        assert np.isfinite(result[key])
    motion = result["per_motion"][0]
    assert motion["success"] == (motion["fell_at_s"] is None)


def test_the_policy_files_robot_model_simulates_as_the_training_scene(lowlevel_chain):
    """The mesh-free scene the exported policy carries (no mjlab on the robot) and the
    training scene mjlab builds give the same closed-loop motion."""
    from humi.datasets import Motion
    from humi.deploy.controller import LowLevelController
    from humi.deploy.hierarchy_eval import run_episode
    from humi.deploy.onnx_policy import OnnxPolicy
    from humi.deploy.sim import SimulatedG1

    policy = OnnxPolicy(lowlevel_chain["policy"])
    meta = policy.metadata
    assert meta["robot_model"]["prefix"] == "robot/" and "<mesh" not in meta[
        "robot_model"]["mjcf"]
    motion = Motion.load(sorted(lowlevel_chain["motions"].glob("*.npz"))[0])
    runs = []
    for sim in (SimulatedG1(meta["joint_names"], meta["joint_stiffness"],
                            meta["joint_damping"]), SimulatedG1.from_policy(meta)):
        assert sim.decimation == meta["robot_model"]["decimation"]
        r = run_episode(LowLevelController(policy), sim, motion, "target", 1.0,
                        keypoints_from="reference")
        runs.append((r["ee_errors_m"], sim.data.qpos.copy(), r["fell_at_s"]))
    (errors_a, qpos_a, fell_a), (errors_b, qpos_b, fell_b) = runs
    assert len(errors_a) >= 50 and fell_a == fell_b
    np.testing.assert_allclose(errors_a, errors_b, atol=1e-5)  # per step, gripper TCPs
    np.testing.assert_allclose(qpos_a, qpos_b, atol=1e-4)


def test_sim_starts_exactly_on_the_demonstration(lowlevel_chain):
    from humi.datasets import MotionLibrary
    from humi.deploy.controller import LowLevelController
    from humi.deploy.onnx_policy import OnnxPolicy
    from humi.deploy.oracle import Demonstration
    from humi.deploy.sim import SimulatedG1

    policy = OnnxPolicy(lowlevel_chain["policy"])
    controller = LowLevelController(policy)
    meta = policy.metadata
    sim = SimulatedG1(meta["joint_names"], meta["joint_stiffness"], meta["joint_damping"])
    motion = MotionLibrary(lowlevel_chain["motions"]).motions[0]
    demo = Demonstration.from_motion(motion, controller.config.keypoints)
    sim.reset(motion.joint_pos[0], motion.body_pos_w[0, 0], motion.body_quat_w[0, 0])
    pos, _ = controller.keypoint_poses(sim.state())
    np.testing.assert_allclose(pos, demo.pos[0], atol=1e-6)
    # The simulator's PD gains are the policy's.
    a = sim.actuator[3]
    assert sim.model.actuator_gainprm[a, 0] == pytest.approx(meta["joint_stiffness"][3])
    assert -sim.model.actuator_biasprm[a, 2] == pytest.approx(meta["joint_damping"][3])


def test_bad_policy_files_are_clear_errors(lowlevel_chain, tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "eval", "sim2sim", "--policy",
                           str(bad), "--motions", str(lowlevel_chain["motions"])],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "not an ONNX model" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "export", "lowlevel",
                           "--checkpoint", str(lowlevel_chain["teacher"]), "--out",
                           str(tmp_path / "x.onnx")], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2 and "not a humi student checkpoint" in proc.stderr


def test_absolute_blind_ablation_tracks_the_pelvis_in_the_world():
    rel = StudentObservationConfig(waypoints=1)
    ab = StudentObservationConfig(waypoints=1, blind_mode="absolute")
    assert ab.command_dim == 3 * 15 and rel.command_dim == 6 + 2 * 15
    with pytest.raises(Exception, match="blind_mode"):
        StudentObservationConfig(blind_mode="world")
    rng = np.random.default_rng(3)
    q = rng.normal(size=(1, 1, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    args = [_t(rng.normal(size=(1, 3, 3)))[0], torch.as_tensor(q)[0],
            _t(rng.normal(size=(3, 3))), _t(np.tile([1.0, 0, 0, 0], (3, 1))),
            _t(rng.normal(size=(3, 3))), _t(np.tile([1.0, 0, 0, 0], (3, 1))),
            _t([0.0, 0, 0.8]), _t([1.0, 0, 0, 0])]
    args[0], args[1] = args[0][None], args[1][None]
    absolute = _numpy_command(ab, *args)[0]
    relative = _numpy_command(rel, *args)[0]
    # The grippers are encoded alike; the pelvis gets the sighted (world) encoding.
    np.testing.assert_allclose(absolute[15:], relative[6:], atol=1e-12)
    assert absolute.shape == (45,) and relative.shape == (36,)
