"""The kept episodes written into a staging folder beside the dataset (the zarr, motion files
and report plots), then swapped in, each output by one rename."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from humi.io import load_npz
from humi.keypoints import convention_of
from humi.process.episode_ik import motion_path
from humi.process.episode_plan import EpisodeContext, EpisodePlan
from humi.process.gripper_layout import GRIPPER_ROLES
from humi.process.results import ProcessResult


def write_outputs(plans: list[EpisodePlan], errors: dict[int, str], ctx: EpisodeContext,
                   result: ProcessResult, staging: Path) -> None:
    """The zarr, motion files and report plots of the kept episodes, into ``staging``."""
    from humi.datasets import Motion
    from humi.datasets.highlevel import HighLevelDatasetWriter
    from humi.robot import default_robot

    config = ctx.config
    robot = default_robot()
    writer = HighLevelDatasetWriter(
        staging / "highlevel.zarr", robot.joint_names, fps=config.fps,
        image_size=config.image_size,
        attrs={"image": config.view.summary(), "tracker_calibrated": result.tracker_calibrated,
               "gripper_layout": ctx.layout.to_dict(), "clock": "unix",
               "keypoints_convention": convention_of(ctx.pelvis_height_scale)})
    motions, report_dir = staging / "motions", staging / "report"
    motions.mkdir(parents=True)
    report_dir.mkdir(parents=True)
    for plan in plans:
        entry = plan.entry
        if plan.episode.index in errors:
            result.rejected.append({**entry, "reason": errors[plan.episode.index]})
            continue
        ik = load_npz(plan.stem.with_suffix(".npz"), ("joint_pos", "time", "summary"))
        summary = json.loads(str(ik["summary"]))
        feasible = summary["feasible_fraction"]
        if feasible < config.min_feasible_fraction:
            result.rejected.append({**entry, "reason": (
                f"mostly unreachable for the robot: feasible {100 * feasible:.0f}% < "
                f"{100 * config.min_feasible_fraction:.0f}%"), **summary})
            continue
        times = plan.times
        joint_pos = np.stack([np.interp(times, ik["time"], ik["joint_pos"][:, j])
                              for j in range(ik["joint_pos"].shape[1])], axis=1)
        images = {}
        for cam, role in zip(("camera0", "camera1"), GRIPPER_ROLES, strict=True):
            r = plan.chosen[role]
            d = ctx.data[r.name]
            rows = d["grid_rows"][np.searchsorted(d["grid"], plan.steps)]
            images[cam] = np.load(ctx.cache / f"{r.key}.npy", mmap_mode="r")[rows]
        motion_name = f"episode_{plan.episode.index:04d}.npz"
        writer.add_episode(times, images, plan.keypoints.pos, plan.keypoints.quat, plan.widths,
                           joint_pos, source=f"{ctx.session.path}#{plan.episode.index}",
                           info={"label": plan.episode.label, "prompt": plan.episode.label,
                                 "videos": entry["videos"],
                                 "width_calibrated": entry["width_calibrated"],
                                 "width_range": entry["width_range"], "motion": motion_name})
        motion = Motion.load(motion_path(plan))  # the cached IK, with today's prompt
        motion.prompt = plan.episode.label
        motion.save(motions / motion_name)
        plot_name = f"episode_{plan.episode.index:04d}.png"
        shutil.copyfile(plan.stem.parent / (plan.stem.name + ".png"), report_dir / plot_name)
        result.kept.append({**entry, "steps": len(plan.steps),
                            "seconds": float(times[-1] - times[0]), "motion": motion_name,
                            "plot": plot_name, **summary})
    result.rejected.sort(key=lambda e: e["episode"])
    for r in result.recordings:
        png = ctx.cache / f"{r.key}-sync.png"
        if png.exists():
            shutil.copyfile(png, report_dir / f"sync_{r.name.replace('/', '_')}.png")



def existing_episodes(out: Path) -> int:
    manifest = out / "cache" / "manifest.json"
    try:
        return len(json.loads(manifest.read_text())["kept"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0



def swap_in(staging: Path, out: Path) -> None:
    """Replace the dataset's outputs (zarr, motions, report) by the staged ones, each by a
    rename; the staging folder goes."""
    for name in ("highlevel.zarr", "motions", "report"):
        target = out / name
        old = out / f".{name}.old"
        shutil.rmtree(old, ignore_errors=True)
        if target.exists():
            target.rename(old)
        (staging / name).rename(target)
        shutil.rmtree(old, ignore_errors=True)
    shutil.rmtree(staging, ignore_errors=True)
