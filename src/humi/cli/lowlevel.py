"""``humi train lowlevel``, ``humi train lowlevel-student``, ``humi export lowlevel``,
``humi eval lowlevel`` and ``humi eval sim2sim``."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from humi.cli.config_arguments import add_config_arguments, config_from_args
from humi.cli.outputs import add_force, output_dir, output_file
from humi.deploy.config import Sim2SimConfig
from humi.lowlevel.config import (
    ExportConfig,
    LowLevelEvalConfig,
    LowLevelTrainConfig,
    StudentTrainConfig,
)
from humi.lowlevel.student import StudentObservationConfig
from humi.stats import figure


def add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lowlevel",
        help="train the whole-body tracking teacher (mjlab Humi-Tracking-G1, rsl-rl PPO)",
        description="PPO on Humi-Tracking-G1 over every motion file of --motions (humi "
        "process's DATASET/motions): the paper's rewards, adaptive end-effector tolerance "
        "and curriculum (over PPO iterations 10,000-15,000), variable-speed playback, reset "
        "pose shift and domain randomisation. TensorBoard logs and model_<iteration>.pt in "
        "RUN_DIR. On CPU it is a smoke test (about 100 env-steps/s here); train on a GPU.",
    )
    add_config_arguments(p, LowLevelTrainConfig, metavars=METAVARS)
    p.set_defaults(func=_run_train)

    p = sub.add_parser(
        "lowlevel-student",
        help="distil a teacher checkpoint into the deployable keypoint student (DAgger)",
        description="rsl-rl Distillation (DAgger: the student acts, the teacher labels) on "
        "Humi-Tracking-G1 with the teacher's randomisation and variable speed. The student "
        "sees 25 steps of joint positions, base velocities, projected gravity and actions, "
        "and 10 keypoint waypoints over the next 2 s of the chosen interface (sighted "
        "grippers: localized reference and deltas; blind pelvis/feet: displacement within "
        "the chunk). Checkpoints model_<iteration>.pt in RUN_DIR carry the deployment "
        "metadata; `humi export lowlevel` turns one into ONNX.",
    )
    add_config_arguments(p, StudentTrainConfig, skip=("student",), metavars=METAVARS)
    add_config_arguments(p, StudentObservationConfig,
                         skip=("history", "waypoints", "horizon_s", "control_dt"))
    p.add_argument("--absolute-blind", action="store_const", const="absolute",
                   dest="blind_mode", help="the same as --blind-mode absolute")
    p.set_defaults(func=_run_train_student)


METAVARS = {"motions": "DIR", "out": "RUN_DIR", "teacher": "CKPT",
            "save_interval": "ITERATIONS"}


def add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lowlevel",
        help="export a student checkpoint to ONNX with its deployment metadata",
        description="Writes the deterministic student (normaliser, MLP, mean action) as ONNX "
        "(opset 18, batch 1). Metadata: joint_names, joint_stiffness, joint_damping, "
        "default_joint_pos, action_scale (comma-separated, as mjlab's exporter records them) "
        "and `humi` (JSON: observation layout and interface, action joints, gripper "
        "transmission, keypoint offsets, and the robot model: the training scene as mesh-free "
        "MJCF), so the robot's computer needs this file alone (`pip install humi`, no torch "
        "or mjlab). Checks onnxruntime against torch on random observations before it "
        "reports success.",
    )
    add_config_arguments(p, ExportConfig, metavars={"checkpoint": "CKPT", "out": "ONNX"})
    add_force(p)
    p.set_defaults(func=_run_export)


def add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "lowlevel",
        help="tracking error of a teacher or student checkpoint on motion files (mjlab)",
        description="Each motion tracked once from its first frame by the deterministic "
        "policy in the play variant (no pushes or reset noise, speed 1): gripper TCP "
        "position (mm) and rotation (deg) error, mean and p95, whole-body MPJPE (mm) and the "
        "fraction of motions tracked to their end without a termination.",
    )
    add_config_arguments(p, LowLevelEvalConfig, metavars={"checkpoint": "CKPT",
                                                          "motions": "DIR", "max_steps": "N"})
    p.set_defaults(func=_run_eval)

    p = sub.add_parser(
        "sim2sim",
        help="run an exported student in plain MuJoCo (CPU) on motion files",
        description="The G1 in plain MuJoCo on the CPU (not Warp): 200 Hz physics, the "
        "policy's PD gains, 50 Hz control. An oracle high level publishes the motion's "
        "keypoints as 5 Hz chunks; the deployment controller builds the student's "
        "observation from the simulated sensors and those chunks. Reports the gripper TCP "
        "error (mean, p95, mm; rotation, deg), pelvis drift and success without a fall.",
    )
    add_config_arguments(p, Sim2SimConfig, metavars={"policy": "ONNX", "motions": "DIR",
                                                     "max_seconds": "S", "chunk_hz": "HZ",
                                                     "video": "MP4"})
    add_force(p)
    p.set_defaults(func=_run_sim2sim)


def _run_train(args: argparse.Namespace) -> int:
    from humi.lowlevel.train import train_lowlevel

    config = config_from_args(LowLevelTrainConfig, args)
    output_dir(Path(config.out), *map(Path, config.motions), fresh=None if config.resume else
               "a new training run (--resume continues the one there)")
    last = train_lowlevel(config)
    print(f"trained; checkpoint {last}")
    return 0


def _run_eval(args: argparse.Namespace) -> int:
    from humi.lowlevel.tracking_eval import evaluate_lowlevel

    config = config_from_args(LowLevelEvalConfig, args)
    # mjlab, warp and rsl-rl print progress on stdout; stdout is for the result.
    with contextlib.redirect_stdout(sys.stderr):
        result = evaluate_lowlevel(config)
    if config.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{result['motions']} motion(s): gripper TCP {result['ee_position_mean_mm']:.1f} mm "
              f"(p95 {result['ee_position_p95_mm']:.1f}), {result['ee_rotation_mean_deg']:.1f} "
              f"deg; MPJPE {result['mpjpe_mm']:.1f} mm; tracked to the end "
              f"{100 * result['tracked_to_end']:.0f}%")
    return 0


def _run_train_student(args: argparse.Namespace) -> int:
    from humi.lowlevel.distill import train_student

    config = config_from_args(StudentTrainConfig, args,
                              student=config_from_args(StudentObservationConfig, args))
    output_dir(Path(config.out), *map(Path, config.motions), Path(config.teacher),
               fresh="a new distillation run")
    last = train_student(config)
    print(f"distilled; checkpoint {last}")
    return 0


def _run_export(args: argparse.Namespace) -> int:
    from humi.lowlevel.export import check_export, export_lowlevel

    config = config_from_args(ExportConfig, args)
    output_file(config.out, config.checkpoint, force=args.force)
    with contextlib.redirect_stdout(sys.stderr):
        out = export_lowlevel(config.checkpoint, config.out)
        worst = check_export(config.checkpoint, out)
    print(f"wrote {out} (onnxruntime vs torch: max difference {worst:.1e})")
    return 0


def _run_sim2sim(args: argparse.Namespace) -> int:
    from humi.deploy.sim2sim import evaluate_sim2sim

    config = config_from_args(Sim2SimConfig, args)
    if config.video is not None:  # before the simulation, not after it
        output_file(Path(config.video), Path(config.policy), Path(config.motions), force=args.force)
    with contextlib.redirect_stdout(sys.stderr):
        result = evaluate_sim2sim(config)
    if config.json:
        print(json.dumps(result, indent=2))
    else:
        for m in result["per_motion"]:
            status = "ok" if m["success"] else f"fell at {m['fell_at_s']:.2f} s"
            print(f"{m['motion']}: {m['seconds']:.1f} s, {status}, gripper TCP "
                  f"{m['ee_position_mean_mm'] or float('nan'):.0f} mm, pelvis drift "
                  f"{m['pelvis_drift_mm']:.0f} mm")
        print(f"{result['motions']} motion(s): success {100 * result['success_rate']:.0f}%, "
              f"gripper TCP {figure(result['ee_position_mean_mm'])} mm (p95 "
              f"{figure(result['ee_position_p95_mm'])}), "
              f"{figure(result['ee_rotation_mean_deg'])} deg")
        if result["video"]:
            print(f"video: {result['video']}")
    return 0
