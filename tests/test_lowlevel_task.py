"""Humi-Tracking-G1 in mjlab: registration, configuration, a CPU smoke run."""

import json
import math
import subprocess
import sys

import pytest

from humi.lowlevel.randomization import DomainRandomization
from humi.robot import GRIPPER_JOINT_NAMES, GripperTransmission
from tests.conftest import run_main


def test_gripper_transmission():
    from humi.robot import GRIPPER_GEAR_RAD_PER_M

    t = GripperTransmission(max_width=0.1, closed_angle=0.0, open_angle=1.5)
    assert t.angle(0.05) == 0.75 and t.angle(0.2) == 1.5 and t.angle(-0.01) == 0.0
    # The default's slope is the one named gear constant.
    assert GripperTransmission().angle(0.01) == pytest.approx(0.01 * GRIPPER_GEAR_RAD_PER_M)


def test_rigid_union_matches_mujoco():
    """The inertia humi adds to the wrist equals what MuJoCo derives from the same boxes."""
    import mujoco
    import numpy as np

    from humi.robot.umi_gripper import box_inertia, rigid_union

    xml = """<mujoco><worldbody><body name="b"><freejoint/>
      <geom type="box" size="0.06 0.045 0.03" pos="0.12 0 0" mass="0.35"/>
      <geom type="box" size="0.017 0.036 0.025" pos="0.08 0 0.07" mass="0.23"/>
      </body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    mass, com, inertia = rigid_union([
        (0.35, np.array([0.12, 0, 0]), box_inertia(0.35, (0.06, 0.045, 0.03))),
        (0.23, np.array([0.08, 0, 0.07]), box_inertia(0.23, (0.017, 0.036, 0.025)))])
    body = model.body("b")
    assert mass == pytest.approx(float(body.mass[0]))
    np.testing.assert_allclose(com, body.ipos, atol=1e-12)
    np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(inertia)), np.sort(body.inertia),
                               rtol=1e-9)


def test_grippers_and_gopros_ride_on_the_wrists_in_training_and_deployment():
    """Both simulations carry HuMI's grippers with their mass on the wrist-pitch links (the
    fixed side of the yaw drive), no rubber hands, the stock body list (motion files keep
    their layout), and the end-effector mass randomisation draws over them."""
    import mujoco
    import numpy as np

    from humi.deploy.sim import WRIST_CAMERAS, SimulatedG1
    from humi.lowlevel.task import humi_g1_spec, humi_tracking_env_cfg
    from humi.robot import UmiGripperBody, default_robot, mjlab_g1_xml_path, umi_gripper_bodies

    body = UmiGripperBody()
    added = body.housing_mass + body.camera_mass
    training = humi_g1_spec().compile()
    sim = SimulatedG1(list(default_robot().joint_names))
    stock = mujoco.MjSpec.from_file(str(mjlab_g1_xml_path())).compile()
    names = [stock.body(i).name for i in range(stock.nbody)]
    for model, prefix in ((training, ""), (sim.model, "robot/")):
        assert not any("rubber" in model.mesh(i).name for i in range(model.nmesh))
        ours = [model.body(i).name.removeprefix(prefix) for i in range(model.nbody)]
        assert [n for n in ours if n in names] == names and len(ours) - len(names) <= 1
        for side in ("left", "right"):
            link = f"{side}_wrist_pitch_link"
            assert float(model.body(prefix + link).mass[0]) == pytest.approx(
                float(stock.body(link).mass[0]) + added)
            gopro = model.geom(f"{prefix}{side}_gopro")
            assert model.body(int(gopro.bodyid[0])).name == prefix + link
        pelvis = model.body(f"{prefix}pelvis").id
        total = model.body_subtreemass[pelvis] - stock.body_subtreemass[stock.body("pelvis").id]
        assert total == pytest.approx(2 * added, abs=1e-6)
    # The simulated cameras look out of the GoPros, and opening a gripper moves neither.
    m, d = sim.model, sim.data
    mujoco.mj_kinematics(m, d)
    for name in WRIST_CAMERAS:
        np.testing.assert_allclose(m.camera(name).pos, body.camera_pos)
    before = d.geom_xpos[m.geom("robot/left_gopro").id].copy()
    d.qpos[m.joint("robot/left_wrist_yaw_joint").qposadr[0]] = 1.2
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.geom_xpos[m.geom("robot/left_gopro").id], before, atol=1e-12)
    cfg = humi_tracking_env_cfg()
    assert cfg.events["ee_mass"].params["asset_cfg"].body_names == umi_gripper_bodies()


def test_task_registered_with_the_paper_terms():
    from mjlab.tasks.registry import list_tasks, load_env_cfg

    from humi.lowlevel import register
    from humi.lowlevel.motion_command import HumiMotionCommandCfg
    from humi.lowlevel.task import PLAY_TASK_ID, TASK_ID

    register()
    register()  # idempotent
    assert TASK_ID in list_tasks() and PLAY_TASK_ID in list_tasks()
    cfg = load_env_cfg(TASK_ID)
    assert isinstance(cfg.commands["motion"], HumiMotionCommandCfg)
    weights = {k: v.weight for k, v in cfg.rewards.items()}
    assert weights == {"body_pos": 1.0, "body_ori": 1.0, "body_lin_vel": 1.0,
                       "body_ang_vel": 1.0, "ee_position": 0.0, "ee_rotation": 0.0,
                       "action_rate": -5e-2, "joint_limit": -10.0, "undesired_contact": -0.1}
    stds = {k: cfg.rewards[k].params["std"] for k in ("body_pos", "body_ori", "body_lin_vel",
                                                       "body_ang_vel")}
    assert stds == pytest.approx({"body_pos": 0.3, "body_ori": 0.4, "body_lin_vel": 1.0,
                                  "body_ang_vel": 3.14159265})
    dr = DomainRandomization()
    assert cfg.events["foot_friction"].params["ranges"] == dr.static_friction
    assert cfg.events["default_joint_pos"].params["ranges"] == dr.default_joint_offset
    assert cfg.events["push_robot"].interval_range_s == dr.push_interval_s
    assert cfg.events["push_robot"].params["velocity_range"] == dr.push_velocity
    assert cfg.commands["motion"].pose_range == dr.reset_pose
    assert cfg.commands["motion"].velocity_range == dr.reset_velocity
    assert cfg.commands["motion"].reset_shift
    assert cfg.actions["joint_pos"].actuator_names == (r"^(?!.*wrist_yaw).*$",)
    play = load_env_cfg(TASK_ID, play=True)
    assert "push_robot" not in play.events and not play.commands["motion"].reset_shift


@pytest.fixture(scope="module")
def motions(walk_motions):
    return walk_motions


def test_env_steps_with_variable_speed_and_teacher_observation(motions, tmp_path):
    import numpy as np
    import torch
    from mjlab.envs import ManagerBasedRlEnv

    from humi.datasets import Motion
    from humi.lowlevel.task import humi_tracking_env_cfg

    motion = Motion.load(motions / "walk.npz")
    ramp = np.linspace(0.02, 0.08, motion.num_frames)
    motion.gripper_width = np.stack([ramp, ramp[::-1]], axis=1)
    motion.save(tmp_path / "walk_with_gripper.npz")
    cfg = humi_tracking_env_cfg(motions=str(tmp_path))
    cfg.scene.num_envs = 4
    env = ManagerBasedRlEnv(cfg=cfg, device="cpu")
    obs, _ = env.reset()
    # 27 policy joints; the teacher sees joints (2 x 29), base rate, gravity, last action
    # (27), reference joints (2 x 29) and the 14 links' reference pose and deviation.
    assert obs["actor"].shape == (4, 29 * 4 + 3 + 3 + 27 + 14 * (3 + 6 + 3 + 3))
    cmd = env.command_manager.get_term("motion")
    # Start every robot 1 s into the walk: no motion ends within this test's few steps.
    cmd.start_at(torch.arange(4), torch.full((4,), 50, dtype=torch.long))
    env.sim.forward()
    cmd.speed_sigma = 1.0
    action = torch.zeros(4, env.action_manager.total_action_dim)
    phase = cmd.phase.clone()
    for _ in range(5):
        env.step(action)
    assert torch.all((cmd.speed >= 0.25) & (cmd.speed <= 1.25))
    assert torch.all(cmd.phase != phase)
    # The wrist-yaw drives follow the commanded gripper width (the command as it stood when
    # the step began), not the policy.
    robot = env.scene["robot"]
    wrist = [robot.joint_names.index(n) for n in GRIPPER_JOINT_NAMES]
    width = cmd.gripper_width.clone()
    completions = cmd.completions.clone()
    _, _, terminated, truncated, _ = env.step(action)
    # A reset in this step (a termination, a time-out, or the motion's end and a resample)
    # clears that robot's targets.
    kept = ~(terminated | truncated) & (cmd.completions == completions)
    expected = GripperTransmission().angle(width)
    assert float(width.min()) >= 0.02 and float(width.max()) > 0.03
    assert kept.any()
    assert torch.allclose(robot.data.joint_pos_target[kept][:, wrist], expected[kept],
                          atol=1e-6)
    env.close()


def test_cpu_smoke_training_and_evaluation(lowlevel_chain):
    run = lowlevel_chain["teacher_run"]
    assert sorted(run.glob("model_*.pt")) and any(run.glob("events.out.tfevents.*"))
    code, printed, err = run_main("eval", "lowlevel", "--checkpoint", lowlevel_chain["teacher"],
                                  "--motions", lowlevel_chain["motions"], "--max-steps", "25",
                                  "--json")
    assert code == 0, err
    result = json.loads(printed)
    assert result["motions"] == 1
    for key in ("ee_position_mean_mm", "ee_position_p95_mm", "ee_rotation_mean_deg",
                "mpjpe_mm", "tracked_to_end"):
        assert key in result
    assert 0.0 <= result["tracked_to_end"] <= 1.0 and result["policy"] == "teacher"


def test_evaluation_of_a_student_checkpoint(lowlevel_chain):
    """A distilled student is evaluated on its own observation, from its checkpoint alone."""
    code, printed, err = run_main("eval", "lowlevel", "--checkpoint", lowlevel_chain["student"],
                                  "--motions", lowlevel_chain["motions"], "--max-steps", "25",
                                  "--json")
    assert code == 0, err
    result = json.loads(printed)
    assert result["policy"] == "student" and result["motions"] == 1
    assert math.isfinite(result["ee_position_mean_mm"])
    assert 0.0 <= result["tracked_to_end"] <= 1.0


@pytest.mark.parametrize("argv, says", [
    (["--gpus", "2"], "--gpus 2: only 0 CUDA devices here; rsl-rl's multi-process training "
                      "runs on NCCL"),
    (["--hosts", "node1,node2"], "--gpus 1 on each of --hosts node1,node2: only 0 CUDA"),
    (["--hosts", "gpu7"], "--gpus 1 on each of --hosts gpu7: only 0 CUDA"),
    (["--hosts", ",".join(f"n{i}" for i in range(10_000))],
     "--hosts n0,n1,n2,n3,n4,n5,n6,n7,... (10000 hosts): only 0 CUDA"),
    (["--hosts", "node1,,node2"], "--hosts: must be HOST[,HOST...]: 'node1,,node2'"),
    (["--hosts", "node1, my host"], "--hosts: must be HOST[,HOST...]"),
])
def test_multi_process_training_without_gpus_is_a_clear_error(argv, says, tmp_path):
    """Several GPUs or hosts need CUDA (rsl-rl's runner starts NCCL): on a CPU-only machine
    one line before any work, nothing written; a malformed host list is a usage error."""
    import torch

    if torch.cuda.device_count() >= 1:
        pytest.skip("this machine has GPUs")

    (tmp_path / "motions").mkdir()
    code, _, err = run_main("train", "lowlevel", "--motions", tmp_path / "motions", "--out",
                            tmp_path / "run", *argv)
    assert code == 2 and says in err.strip().splitlines()[-1], err  # one line says why
    assert "Traceback" not in err and len(err) < 2000
    assert not (tmp_path / "run").exists()


def test_several_motion_folders_never_touch_a_motion_file(processed, tmp_path):
    """Issue 36: --motions D/motions B --out D --resume refused with D's motion files intact
    (the resume check runs before the links are made, and the links never go into a folder
    that is read or holds motion files of its own)."""
    import shutil

    from humi.datasets import MotionLibrary
    from humi.errors import InputError

    d, b = tmp_path / "D", tmp_path / "B"
    (d / "motions").mkdir(parents=True)
    b.mkdir()
    source = sorted((processed[0] / "motions").glob("*.npz"))[0]
    shutil.copy(source, d / "motions" / "episode_0001.npz")
    shutil.copy(source, b / "walk.npz")
    before = (d / "motions" / "episode_0001.npz").read_bytes()
    code, _, err = run_main("train", "lowlevel", "--motions", d / "motions", b, "--out", d,
                            "--resume")
    assert code == 2 and "--resume: no checkpoint" in err, err
    assert (d / "motions" / "episode_0001.npz").read_bytes() == before
    assert not [p for p in (d / "motions").iterdir() if p.is_symlink()]
    library = MotionLibrary([d / "motions", b])
    with pytest.raises(InputError, match="one of the motion folders read"):
        library.link_into(d / "motions")
    assert (d / "motions" / "episode_0001.npz").read_bytes() == before


def test_mjlab_finds_the_task_through_its_entry_point():
    """mjlab's own script lists the task in a fresh interpreter that never imports humi."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "mjlab.scripts.list_envs"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Humi-Tracking-G1" in proc.stdout and "Humi-Tracking-G1-Play" in proc.stdout


@pytest.mark.parametrize("module", ["humi.lowlevel.motion_command", "humi.lowlevel.mdp"])
def test_each_task_module_imports_first(module):
    """A task module imported first in a fresh interpreter: its own ``import mjlab`` loads
    humi's mjlab entry point, which must not import the half-made module again (it had
    failed for the command and the mdp terms, each needing the other)."""
    proc = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
