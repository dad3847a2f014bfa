"""The batch IK of the planned episodes at the motion rate (a worker process each): one
low-level motion file, its plot and summary per episode, cached per episode."""

from __future__ import annotations

import json
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.io import save_npz_atomic
from humi.keypoints import KeypointTargets
from humi.process.episode_plan import EpisodeContext, EpisodePlan
from humi.process.results import ProcessResult


@dataclass(frozen=True)
class _EpisodeTask:
    targets: KeypointTargets
    """The 50 Hz keypoint targets of the episode."""
    motion_fps: float
    motion_path: Path
    cache: Path
    times: np.ndarray
    """(T,) the 20 Hz grid of the episode, with its keypoint positions and widths."""
    keypoint_pos: np.ndarray
    widths: np.ndarray
    plot_path: Path
    title: str



def _episode_step(task: _EpisodeTask) -> dict:
    """Batch IK of one episode, its motion file and plot (a worker process)."""
    from humi.ik import IKConfig
    from humi.ik.solver import WholeBodyIK
    from humi.process.plots import plot_episode
    from humi.retarget import motion_from_ik
    from humi.robot import default_robot

    robot = default_robot()
    ik = WholeBodyIK(robot, IKConfig())  # the targets are in the robot's convention already
    solved = ik.solve_batch(task.targets)
    motion = motion_from_ik(robot, solved, task.motion_fps)
    # The gripper command at the motion's rate, for the low-level controller's grippers.
    motion.gripper_width = np.stack([np.interp(solved.targets.time, task.times,
                                               task.widths[:, c]) for c in (0, 1)], 1)
    motion.save(task.motion_path)
    report = solved.report
    t0 = float(task.times[0])
    plot_episode(task.plot_path, task.times - t0, task.keypoint_pos, task.widths,
                 solved.targets.time - t0, report.position_error, report.unreachable,
                 ik.config.feasibility.max_position_error, title=task.title)
    summary = {"feasible_fraction": report.feasible_fraction,
               "mean_position_error_mm": float(1000 * np.nanmean(report.position_error)),
               "min_collision_distance_mm": float(1000 * np.min(
                   report.min_collision_distance)),
               "joint_limit_violations": int(report.joint_limit_violations)}
    save_npz_atomic(task.cache, time=solved.targets.time, joint_pos=motion.joint_pos,
                    summary=np.array(json.dumps(summary)))
    return summary



class InlineExecutor(Executor):
    """An executor that runs each task at once in this process (``workers=1``)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            future.set_exception(exc)
        return future



def motion_path(plan: EpisodePlan) -> Path:
    return plan.stem.parent / (plan.stem.name + "-motion.npz")



def solve_episodes(plans: list[EpisodePlan], ctx: EpisodeContext, pool: Executor,
                    result: ProcessResult) -> dict[int, str]:
    """IK of every plan not in the cache; returns the errors by episode index."""
    from tqdm import tqdm

    config = ctx.config
    futures = {}
    for plan in plans:
        if not config.force and plan.stem.with_suffix(".npz").exists() and motion_path(
                plan).exists():
            result.cached_episodes += 1
            continue
        lo, hi = plan.times[0], plan.times[-1]
        targets = ctx.targets(np.arange(lo, hi + 1e-9, 1.0 / config.motion_fps))
        task = _EpisodeTask(targets, config.motion_fps, motion_path(plan),
                            plan.stem.with_suffix(".npz"), plan.times, plan.keypoints.pos,
                            plan.widths, plan.stem.parent / (plan.stem.name + ".png"),
                            f"episode {plan.episode.index} {plan.episode.label}".strip())
        futures[pool.submit(_episode_step, task)] = plan.episode.index
    result.computed_episodes = len(futures)
    bar = tqdm(total=len(futures), desc="episodes (IK)", unit="episode",
               disable=not config.progress or not futures)
    errors = {}
    for future, index in futures.items():
        try:
            future.result()
        except Exception as exc:
            errors[index] = f"IK failed: {exc!r}"
        bar.update()
    bar.close()
    return errors
