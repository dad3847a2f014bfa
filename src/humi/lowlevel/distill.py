"""Student distillation: DAgger with rsl-rl's ``Distillation`` (the student acts, the teacher
labels the states the student visits).

``humi train lowlevel-student`` builds ``Humi-Tracking-G1`` with two observation groups, the
student's (:mod:`humi.lowlevel.student`) and the teacher's (``actor``, exactly as the teacher
was trained), loads the teacher PPO checkpoint into rsl-rl's teacher model (its
``actor_state_dict``), and minimises the mean squared error between the student's and the
teacher's actions over rollouts of the student's own (slightly noisy) actions. The
environment is the teacher's: the same domain randomisation, variable speed and reset shift,
and the curricula start where the teacher's training left them (the runner restores the
environment step counter from the teacher checkpoint).

Each ``model_<iteration>.pt`` also carries what deployment needs (``infos["humi"]``: the
student's architecture and observation layout, joint order, PD gains, action scale and
default pose), so ``humi export lowlevel`` needs no environment.
"""

from __future__ import annotations

import copy
from dataclasses import asdict
from pathlib import Path

import torch
from rsl_rl.runners import DistillationRunner

from humi.devices import pick_device
from humi.errors import InputError
from humi.lowlevel.checkpoint import check_teacher
from humi.lowlevel.config import StudentTrainConfig
from humi.lowlevel.policy_metadata import POLICY_SCHEMA
from humi.lowlevel.student import StudentObservationConfig


def runner_cfg(config: StudentTrainConfig) -> dict:
    """rsl-rl's distillation runner configuration: the teacher exactly as the PPO actor was
    built (so its checkpoint loads strictly), the student an MLP with observation
    normalisation."""
    from humi.lowlevel.task import humi_tracking_rl_cfg

    ppo = asdict(humi_tracking_rl_cfg())
    teacher = {k: v for k, v in ppo["actor"].items() if v is not None
               and k not in ("rnn_hidden_dim", "rnn_num_layers")}
    student = copy.deepcopy(teacher)
    student["hidden_dims"] = tuple(config.hidden_dims)
    student["distribution_cfg"] = {"class_name": "GaussianDistribution",
                                   "init_std": config.action_noise_std, "std_type": "scalar"}
    return {
        "class_name": "DistillationRunner",
        "seed": config.seed,
        "num_steps_per_env": ppo["num_steps_per_env"],
        "max_iterations": config.max_iterations,
        "save_interval": config.save_interval,
        "experiment_name": "humi_student",
        "run_name": "",
        "logger": "tensorboard",
        "upload_model": False,
        "clip_actions": None,
        "obs_groups": {"student": ("student",), "teacher": ("actor",)},
        "student": student,
        "teacher": teacher,
        "algorithm": {"class_name": "Distillation", "num_learning_epochs": 2,
                      "gradient_length": 15, "learning_rate": config.learning_rate,
                      "max_grad_norm": 1.0, "loss_type": "mse", "optimizer": "adam"},
    }


def _student_runner_class():
    from mjlab.rl import MjlabOnPolicyRunner

    class StudentRunner(MjlabOnPolicyRunner, DistillationRunner):
        """rsl-rl's distillation runner with mjlab's checkpoint handling (environment step
        counter, legacy keys) and humi's deployment metadata in every checkpoint."""

        humi_infos: dict = {}  # noqa: RUF012 (set per instance before saving)

        def save(self, path: str, infos: dict | None = None) -> None:
            super().save(path, {**(infos or {}), "humi": self.humi_infos})

    return StudentRunner


def deployment_metadata(env, student: StudentObservationConfig, model_cfg: dict,
                        obs_dim: int) -> dict:
    """What the runtime needs to run the student without mjlab: joint order, PD gains,
    action scale, nominal default pose, gripper transmission, observation layout."""
    import re

    from mjlab.rl.exporter_utils import get_base_metadata

    from humi.robot import GRIPPER_JOINT_NAMES, GripperTransmission, default_robot

    robot = env.scene["robot"]
    base = get_base_metadata(env, "humi")
    names = list(robot.joint_names)
    # The nominal default pose (the randomised one differs per environment).
    default = []
    for name in names:
        value = 0.0
        for pattern, v in robot.cfg.init_state.joint_pos.items():
            if re.fullmatch(pattern, name):
                value = float(v)
                break
        default.append(value)
    action = env.action_manager.get_term("joint_pos")
    scale = action.scale
    scale = scale[0].cpu().tolist() if isinstance(scale, torch.Tensor) else [float(scale)] * len(
        action.target_names)
    limits = robot.data.soft_joint_pos_limits[0].cpu().tolist()
    transmission = GripperTransmission()
    links = default_robot().keypoint_links
    return {
        "schema": POLICY_SCHEMA,
        "joint_names": names,
        "default_joint_pos": default,
        "joint_stiffness": [float(x) for x in base["joint_stiffness"]],
        "joint_damping": [float(x) for x in base["joint_damping"]],
        "soft_joint_limits": limits,
        "joint_limits": default_robot().joint_limits.tolist(),
        "action_joint_names": list(action.target_names),
        "action_scale": scale,
        "gripper_joint_names": list(GRIPPER_JOINT_NAMES),
        "gripper_transmission": asdict(transmission),
        "control_dt": float(env.step_dt),
        "physics_dt": float(env.physics_dt),
        "observation": {**asdict(student), "dim": obs_dim,
                        "layout": student.layout(len(names), len(action.target_names)),
                        "keypoints": list(student.keypoints)},
        "keypoint_links": {k: asdict(links[k]) for k in student.keypoints},
        "model": {k: (list(v) if isinstance(v, tuple) else v) for k, v in model_cfg.items()},
    }


def train_student(config: StudentTrainConfig) -> Path:
    """Distil the teacher checkpoint into the student; returns the last checkpoint."""
    from mjlab.rl import RslRlVecEnvWrapper

    from humi.lowlevel.task import make_env

    teacher = Path(config.teacher)
    check_teacher(teacher)
    device = str(pick_device(config.device))
    env, _ = make_env(config.motion_source(), config.num_envs, device, seed=config.seed,
                      student=config.student)
    cfg = runner_cfg(config)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    wrapped = RslRlVecEnvWrapper(env, clip_actions=None)
    student_model_cfg = copy.deepcopy(cfg["student"])
    obs_dim = int(env.observation_manager.group_obs_dim["student"][0])
    runner = _student_runner_class()(wrapped, cfg, str(out), device)
    runner.humi_infos = deployment_metadata(env, config.student, student_model_cfg, obs_dim)
    try:
        runner.load(str(teacher), map_location=device)
    except Exception as exc:  # torch/rsl-rl raise many types for a mismatched checkpoint
        raise InputError(f"{teacher}: not a Humi-Tracking-G1 teacher checkpoint ({exc})"
                        ) from None
    runner.learn(num_learning_iterations=config.max_iterations, init_at_random_ep_len=True)
    last = out / f"model_{runner.current_learning_iteration}.pt"
    runner.save(str(last))
    env.close()
    return last
