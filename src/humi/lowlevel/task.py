"""The ``Humi-Tracking-G1`` task: mjlab's G1 tracking task with the paper's changes.

Kept from mjlab's ``Mjlab-Tracking-Flat-Unitree-G1`` (BeyondMimic): the G1 entity and its PD
actuators, the 200 Hz simulation with decimation 4 (50 Hz control), the 14 tracked bodies and
the torso anchor, the terminations (anchor height, anchor orientation, end-effector height),
the PPO runner. Changed, after the paper's appendix:

* the command: :class:`~humi.lowlevel.motion_command.HumiMotionCommand` (a motion library, variable
  speed, the reset pose shift; reset perturbations of the table);
* the actions: every joint but the two wrist-yaw joints, which drive HuMI's grippers and
  follow the motion's gripper width through the transmission (:mod:`humi.lowlevel.gripper_action`);
* the teacher observation, actor and critic alike: joint positions and velocities, base
  angular velocity, projected gravity, last action, reference joint positions and
  velocities, reference link positions and orientations and their deviations from the
  current links;
* the rewards of the paper's table, term by term (:mod:`humi.lowlevel.rewards`), the adaptive
  end-effector terms on the gripper TCPs, with the curriculum (:mod:`humi.lowlevel.schedules`);
* the robot: HuMI's grippers and GoPros in place of the rubber hands
  (:mod:`humi.robot.umi_gripper`), their mass included;
* the domain randomisation of the paper's table (:mod:`humi.lowlevel.randomization`).
  MuJoCo has one sliding friction coefficient per geom, not a static and a dynamic one, and
  no restitution coefficient: the sliding friction is drawn from the static range; the
  dynamic range and the restitution are kept in the configuration but have no MuJoCo field.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import mujoco
from mjlab.asset_zoo.robots.unitree_g1 import g1_constants
from mjlab.envs import mdp as envs_mdp
from mjlab.envs.mdp import dr
from mjlab.envs.mdp.actions import JointPositionActionCfg
from mjlab.managers.curriculum_manager import CurriculumTermCfg
from mjlab.managers.event_manager import EventTermCfg
from mjlab.managers.observation_manager import ObservationGroupCfg, ObservationTermCfg
from mjlab.managers.reward_manager import RewardTermCfg
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.sensor import ContactMatch, ContactSensorCfg
from mjlab.tasks.tracking import mdp as tracking_mdp
from mjlab.tasks.tracking.config.g1.env_cfgs import unitree_g1_flat_tracking_env_cfg
from mjlab.tasks.tracking.config.g1.rl_cfg import unitree_g1_tracking_ppo_runner_cfg
from mjlab.utils.noise import UniformNoiseCfg as Unoise

from humi.errors import InputError
from humi.lowlevel import mdp
from humi.lowlevel.gripper_action import GripperActionCfg
from humi.lowlevel.motion_command import HumiMotionCommandCfg
from humi.lowlevel.randomization import DomainRandomization
from humi.lowlevel.rewards import WHOLE_BODY_SIGMA
from humi.lowlevel.schedules import Curriculum
from humi.lowlevel.student import STATE_TERMS as STUDENT_STATE_TERMS
from humi.lowlevel.student import StudentObservationConfig
from humi.robot import add_umi_grippers, umi_gripper_bodies

TASK_ID = "Humi-Tracking-G1"
PLAY_TASK_ID = "Humi-Tracking-G1-Play"
POLICY_JOINTS = r"^(?!.*wrist_yaw).*$"
"""Every actuator except the wrist-yaw ones (the grippers)."""
CONTACT_PENALISED = r"^(?!.*(ankle|knee|hip)).*_link$|^pelvis$"


def humi_g1_spec() -> mujoco.MjSpec:
    """mjlab's G1 with HuMI's grippers in place of the rubber hands
    (:func:`humi.robot.add_umi_grippers`)."""
    return add_umi_grippers(g1_constants.get_spec())


def humi_tracking_env_cfg(motions: str = "", play: bool = False,
                          randomization: DomainRandomization | None = None,
                          curriculum: Curriculum | None = None,
                          student: StudentObservationConfig | None = None):
    """The task's configuration; with ``student`` the observation groups are the student's
    (``student``) and the teacher's (``actor``, as the teacher was trained), for DAgger."""
    dr_cfg = randomization or DomainRandomization()
    curriculum = curriculum or Curriculum()
    cfg = unitree_g1_flat_tracking_env_cfg(play=play)
    cfg.scene.entities["robot"].spec_fn = humi_g1_spec
    cfg.commands["motion"] = _motion_command(cfg.commands["motion"], motions, dr_cfg, play)
    ee_term = cfg.terminations["ee_body_pos"]
    ee_term.params["body_names"] = _wrist_pitch(ee_term.params["body_names"])
    _set_actions(cfg)
    cfg.observations = _observation_groups(student, play)
    contacts = ContactSensorCfg(
        name="undesired_contact",
        primary=ContactMatch(mode="body", pattern=CONTACT_PENALISED, entity="robot"),
        fields=("found", "force"), reduce="netforce", num_slots=1)
    cfg.scene.sensors = (*cfg.scene.sensors, contacts)
    cfg.rewards = _rewards(curriculum)
    cfg.curriculum = {"humi": CurriculumTermCfg(func=mdp.humi_curriculum,
                                                params={"curriculum": curriculum})}
    cfg.events = _events(dr_cfg, play)
    return cfg


def _wrist_pitch(body_names: tuple[str, ...]) -> tuple[str, ...]:
    """Track the wrist-pitch links, not the wrist-yaw ones: the yaw joint is the gripper
    drive, so the yaw link's orientation would count every gripper opening as an error."""
    return tuple(n.replace("wrist_yaw", "wrist_pitch") for n in body_names)


def _motion_command(base, motions: str, dr_cfg: DomainRandomization, play: bool
                    ) -> HumiMotionCommandCfg:
    """mjlab's tracking command as HuMI's: the motion library, the reset perturbations and
    pose shift (none in play), the wrist-pitch links tracked."""
    command = HumiMotionCommandCfg(**{f.name: getattr(base, f.name) for f in fields(base)
                                      if f.init and f.name != "class_type"},
                                   motions=motions)
    command.pose_range = dict(dr_cfg.reset_pose) if not play else {}
    command.velocity_range = dict(dr_cfg.reset_velocity) if not play else {}
    command.joint_position_range = dr_cfg.reset_joint_position
    command.reset_shift = not play
    command.body_names = _wrist_pitch(command.body_names)
    return command


def _set_actions(cfg) -> None:
    """Joint positions for every joint but the wrist-yaw (gripper) ones, which the gripper
    action drives."""
    action = cfg.actions["joint_pos"]
    assert isinstance(action, JointPositionActionCfg)
    action.actuator_names = (POLICY_JOINTS,)
    if isinstance(action.scale, dict):  # mjlab's per-joint scales name the wrist yaw too
        action.scale = {k: v for k, v in action.scale.items() if "wrist_yaw" not in k}
    cfg.actions["gripper"] = GripperActionCfg(entity_name="robot")


def teacher_terms() -> dict[str, ObservationTermCfg]:
    """The teacher's observation (the appendix), for the actor and the critic alike: it is
    privileged, so corruption is off for both groups."""
    return {
        "joint_pos": ObservationTermCfg(func=envs_mdp.joint_pos_rel),
        "joint_vel": ObservationTermCfg(func=envs_mdp.joint_vel_rel),
        "base_ang_vel": ObservationTermCfg(func=envs_mdp.builtin_sensor,
                                           params={"sensor_name": "robot/imu_ang_vel"}),
        "projected_gravity": ObservationTermCfg(func=envs_mdp.projected_gravity),
        "actions": ObservationTermCfg(func=envs_mdp.last_action),
        "reference_joints": ObservationTermCfg(func=envs_mdp.generated_commands,
                                               params={"command_name": "motion"}),
        "reference_body_pos": ObservationTermCfg(func=mdp.reference_body_pos_b),
        "reference_body_ori": ObservationTermCfg(func=mdp.reference_body_ori_b),
        "body_pos_error": ObservationTermCfg(func=mdp.body_pos_error_b),
        "body_ori_error": ObservationTermCfg(func=mdp.body_ori_error),
    }


def _observation_groups(student: StudentObservationConfig | None, play: bool
                        ) -> dict[str, ObservationGroupCfg]:
    """``actor`` and ``critic`` (the teacher's); for distillation ``actor`` (the teacher's
    labels) and ``student`` (noisy but in play)."""
    groups = {
        "actor": ObservationGroupCfg(terms=teacher_terms(), concatenate_terms=True,
                                     enable_corruption=False),
        "critic": ObservationGroupCfg(terms=teacher_terms(), concatenate_terms=True,
                                      enable_corruption=False),
    }
    if student is not None:
        del groups["critic"]  # distillation has no value function
        groups["student"] = ObservationGroupCfg(
            terms=student_terms(student), concatenate_terms=True, enable_corruption=not play)
    return groups


def _rewards(curriculum: Curriculum) -> dict[str, RewardTermCfg]:
    """The paper's reward table: whole-body tracking, the adaptive end-effector terms at
    the curriculum's starting weight, and the regularisers."""
    sig = WHOLE_BODY_SIGMA
    motion = {"command_name": "motion"}
    return {
        "body_pos": RewardTermCfg(func=tracking_mdp.motion_relative_body_position_error_exp,
                                  weight=1.0, params={**motion, "std": sig["position"]}),
        "body_ori": RewardTermCfg(func=tracking_mdp.motion_relative_body_orientation_error_exp,
                                  weight=1.0, params={**motion, "std": sig["rotation"]}),
        "body_lin_vel": RewardTermCfg(
            func=tracking_mdp.motion_global_body_linear_velocity_error_exp, weight=1.0,
            params={**motion, "std": sig["linear_velocity"]}),
        "body_ang_vel": RewardTermCfg(
            func=tracking_mdp.motion_global_body_angular_velocity_error_exp, weight=1.0,
            params={**motion, "std": sig["angular_velocity"]}),
        "ee_position": RewardTermCfg(func=mdp.adaptive_ee_position,
                                     weight=curriculum.ee_weight[0],
                                     params={"sigma_min": curriculum.ee_sigma_p_min[0]}),
        "ee_rotation": RewardTermCfg(func=mdp.adaptive_ee_rotation,
                                     weight=curriculum.ee_weight[0]),
        "action_rate": RewardTermCfg(func=envs_mdp.action_rate_l2, weight=-5e-2),
        "joint_limit": RewardTermCfg(func=mdp.joint_limit_count, weight=-10.0),
        "undesired_contact": RewardTermCfg(func=mdp.undesired_contact_count, weight=-0.1,
                                           params={"sensor_name": "undesired_contact",
                                                   "threshold": 1.0}),
    }


def _events(dr_cfg: DomainRandomization, play: bool) -> dict[str, EventTermCfg]:
    """The domain randomisation of the paper's table at start-up, and pushes (not in play)."""
    events = {
        "foot_friction": EventTermCfg(
            mode="startup", func=dr.geom_friction,
            params={"asset_cfg": SceneEntityCfg("robot", geom_names=(".*",)),
                    "operation": "abs", "ranges": dr_cfg.static_friction}),
        "default_joint_pos": EventTermCfg(
            mode="startup", func=dr.joint_default_pos,
            params={"asset_cfg": SceneEntityCfg("robot", joint_names=(".*",)),
                    "operation": "add", "ranges": dr_cfg.default_joint_offset}),
        "base_com": EventTermCfg(
            mode="startup", func=dr.body_com_offset,
            params={"asset_cfg": SceneEntityCfg("robot", body_names=("torso_link",)),
                    "operation": "add",
                    "ranges": {i: dr_cfg.torso_com_offset[a] for i, a in enumerate("xyz")}}),
        "ee_mass": EventTermCfg(  # the grippers: housing, camera, gear and fingers
            mode="startup", func=dr.pseudo_inertia,
            params={"asset_cfg": SceneEntityCfg("robot", body_names=umi_gripper_bodies()),
                    "alpha_range": _mass_scale_to_alpha(dr_cfg.end_effector_mass_scale)}),
    }
    if not play:
        events["push_robot"] = EventTermCfg(
            func=envs_mdp.push_by_setting_velocity, mode="interval",
            interval_range_s=dr_cfg.push_interval_s,
            params={"velocity_range": dict(dr_cfg.push_velocity),
                    "asset_cfg": SceneEntityCfg("robot")})
    return events


STUDENT_NOISE = {"joint_pos": 0.01, "base_lin_vel": 0.5, "base_ang_vel": 0.2,
                 "projected_gravity": 0.05}
"""Uniform noise half-widths on the student's proprioception: mjlab's G1 tracking policy's."""


def student_terms(config: StudentObservationConfig) -> dict[str, ObservationTermCfg]:
    """The student observation (:mod:`humi.lowlevel.student`): proprioception and actions
    with ``config.history`` steps, then the keypoint command, in that order."""
    h = config.history
    sensor = {"base_lin_vel": "robot/imu_lin_vel", "base_ang_vel": "robot/imu_ang_vel"}
    terms = {}
    for name in STUDENT_STATE_TERMS:
        noise = Unoise(n_min=-STUDENT_NOISE[name], n_max=STUDENT_NOISE[name])
        if name in sensor:
            terms[name] = ObservationTermCfg(func=envs_mdp.builtin_sensor, noise=noise,
                                             params={"sensor_name": sensor[name]},
                                             history_length=h)
        else:
            func = envs_mdp.joint_pos_rel if name == "joint_pos" else envs_mdp.projected_gravity
            terms[name] = ObservationTermCfg(func=func, noise=noise, history_length=h)
    terms["actions"] = ObservationTermCfg(func=envs_mdp.last_action, history_length=h)
    terms["keypoint_command"] = ObservationTermCfg(
        func=mdp.student_keypoint_command,
        params={"interface": config.interface, "waypoints": config.waypoints,
                "horizon_s": config.horizon_s, "blind_mode": config.blind_mode})
    return terms


def _mass_scale_to_alpha(scale: tuple[float, float]) -> tuple[float, float]:
    """mjlab's pseudo-inertia alpha scales mass by exp(2 alpha)."""
    import math

    return 0.5 * math.log(scale[0]), 0.5 * math.log(scale[1])


def humi_tracking_rl_cfg():
    cfg = unitree_g1_tracking_ppo_runner_cfg()
    cfg.experiment_name = "humi_tracking"
    return cfg


def make_env(motions: str | Path, num_envs: int, device: str, play: bool = False,
             seed: int = 42, student: StudentObservationConfig | None = None):
    """``Humi-Tracking-G1`` on ``motions`` (a directory of motion files, or one), built;
    with ``student``, the distillation variant. Returns the environment and its config."""
    from mjlab.envs import ManagerBasedRlEnv

    if not Path(motions).exists():
        raise InputError(f"{motions}: no such motion directory or file")
    cfg = humi_tracking_env_cfg(motions=str(motions), play=play, student=student)
    cfg.scene.num_envs = num_envs
    cfg.seed = seed
    return ManagerBasedRlEnv(cfg=cfg, device=device), cfg


def register() -> None:
    """Register both variants with mjlab's task registry (once)."""
    from mjlab.tasks.registry import list_tasks, register_mjlab_task
    from mjlab.tasks.tracking.rl import MotionTrackingOnPolicyRunner

    if TASK_ID in list_tasks():
        return
    register_mjlab_task(task_id=TASK_ID, env_cfg=humi_tracking_env_cfg(),
                        play_env_cfg=humi_tracking_env_cfg(play=True),
                        rl_cfg=humi_tracking_rl_cfg(),
                        runner_cls=MotionTrackingOnPolicyRunner)
    register_mjlab_task(task_id=PLAY_TASK_ID, env_cfg=humi_tracking_env_cfg(play=True),
                        play_env_cfg=humi_tracking_env_cfg(play=True),
                        rl_cfg=humi_tracking_rl_cfg(),
                        runner_cls=MotionTrackingOnPolicyRunner)
