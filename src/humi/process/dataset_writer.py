"""The kept episodes written into a staging folder beside the dataset (the zarr, motion files
and report plots), then swapped in, each output by one rename."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from humi.capture.session import Session
from humi.errors import OutputError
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


def dataset_owner(out: Path) -> dict | None:
    """The session a ``humi process SESSION`` dataset in ``out`` was made from, by what it
    stores: ``{"path", "created"}`` from its manifest (``created``: the session's own
    ``session.json`` stamp, which survives moving both folders), else the path from its
    zarr's episode sources or its report (a run that kept nothing); None where ``out`` holds
    no such dataset."""
    import zarr

    try:
        manifest = json.loads((out / "cache" / "manifest.json").read_text())
        if isinstance(manifest, dict) and isinstance(manifest.get("session"), str):
            return {"path": manifest["session"], "created": manifest.get("session_created")}
    except (OSError, ValueError):
        pass
    try:
        sources = zarr.open_group(str(out / "highlevel.zarr"), mode="r").attrs.get("sources")
    except Exception:  # no zarr there, or not one: zarr raises several types
        sources = None
    origins = {str(s).rsplit("#", 1)[0] for s in sources or ()}
    if len(origins) == 1:
        return {"path": origins.pop(), "created": None}
    try:
        report = json.loads((out / "report" / "report.json").read_text())
    except (OSError, ValueError):
        return None
    session = report.get("session") if isinstance(report, dict) else None
    if isinstance(session, str) and not origins:
        return {"path": session, "created": None}
    return None


def check_output(session: Session, out: Path, force: bool = False) -> None:
    """``out`` is this run's to update: missing, empty, or humi's dataset of this very
    session (:func:`dataset_owner`: the same folder, or one of the same name and
    ``created`` stamp, moved). A folder of anything else, or the dataset of another session,
    is refused before any work unless ``force``."""
    if force or not out.is_dir() or not any(out.iterdir()):
        return
    owner = dataset_owner(out)
    if owner is None:
        raise OutputError(f"{out}: not empty, and not a dataset humi process wrote (no "
                          "highlevel.zarr or report of one); choose a new --out, or --force "
                          "to write into it")
    here = session.path.resolve()
    moved = (owner["created"] is not None and owner["created"] == session.meta.get("created")
             and Path(owner["path"]).name == here.name)
    if Path(owner["path"]).resolve() != here and not moved:
        raise OutputError(f"{out}: holds the dataset of {owner['path']}; choose a new --out "
                          "(or give both sessions: humi process A B --out DIR), or --force "
                          "to replace it")
