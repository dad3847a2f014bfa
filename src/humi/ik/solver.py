r"""Whole-body IK for the G1 on five unscaled keypoint targets, with mink.

Each iteration solves mink's differential-IK quadratic program

.. math::

    \min_{\Delta q}\; \sum_{k=1}^{5} \lVert W_k (J_k \Delta q + e_k) \rVert^2
      + c_p^2 \lVert \Delta q - (q_\mathrm{nat} \ominus q) \rVert^2_{\text{joints}}
      + \mu \lVert \Delta q \rVert^2
    \quad \text{s.t.}\quad q \oplus \Delta q \in [q_{\min}, q_{\max}],\;
      d_{ij} + n_{ij}^\top J_{ij} \Delta q \ge d_\mathrm{margin},\;
      \Delta q_\mathrm{wrist\,yaw} = 0

(five ``FrameTask`` errors :math:`e_k` in :math:`\mathfrak{se}(3)`, a ``PostureTask``, a
box on :math:`\Delta q` joining the joint range, a per-iteration trust region and the
frame-to-frame velocity bounds (:class:`~humi.ik.limits.JointBoxLimit`), mink's collision
limit linearised on the near geom pairs (:class:`~humi.ik.limits.SeparatingCollisionLimit`),
and a ``DofFreezingTask`` equality constraint that holds the gripper-driving wrist-yaw joints
at zero), then integrates :math:`q \leftarrow q \oplus \Delta q`.

Two modes share the solver:

* **streaming** (:meth:`WholeBodyIK.stream`): warm-started from the previous frame, a fixed
  number of iterations, for the live preview;
* **batch** (:meth:`WholeBodyIK.solve_batch`): every frame iterated to a tolerance.

Both are time-consistent the same way: each frame is warm-started from the previous
solution, and joints and base move at most their frame-to-frame velocity bounds
(:class:`~humi.ik.limits.JointBoxLimit`), so a branch switch of the IK (a wrist flipping, a
leg snapping out of a stretched pose) is spread over several frames instead of one.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import mink
import mujoco
import numpy as np
from tqdm import tqdm

from humi.errors import ConfigError, InputError
from humi.geometry import quat_make_continuous
from humi.ik.config import IKConfig
from humi.ik.feasibility import FeasibilityMonitor, FeasibilityReport, FrameFeasibility
from humi.ik.limits import JointBoxLimit, SeparatingCollisionLimit
from humi.keypoints import KeypointTargets
from humi.robot import G1Robot, default_robot

# mink's QP is posed in velocities; the integration step only rescales them. The limits'
# bounds scale by 1/dt as well, so any positive value gives the same Δq.
_DT = 1.0


@dataclass
class IKResult:
    """A solved trajectory and its feasibility."""

    targets: KeypointTargets
    """The targets solved for, as given (the robot's keypoint convention: the solver scales
    nothing)."""
    qpos: np.ndarray
    """(T, nq) MuJoCo configurations: base position, wxyz base orientation, 29 joints."""
    report: FeasibilityReport
    iterations: np.ndarray
    """(T,) solver iterations spent per frame."""
    solve_seconds: float
    """Wall time of the solve alone (no model loading, feasibility report or I/O)."""

    @property
    def time(self) -> np.ndarray:
        return self.targets.time

    @property
    def frames_per_second(self) -> float:
        return float(len(self.qpos) / self.solve_seconds) if self.solve_seconds > 0 else 0.0


class WholeBodyIK:
    """The G1 whole-body IK on the five keypoints (see the module docstring for the math)."""

    def __init__(self, robot: G1Robot | None = None, config: IKConfig | None = None) -> None:
        self.robot = robot or default_robot()
        self.config = config or IKConfig()
        cfg = self.config
        model = self.robot.model
        missing = set(self.robot.keypoint_names) - set(cfg.keypoint_costs)
        if missing:
            raise ConfigError(f"IK config has no cost for keypoints {sorted(missing)}")
        self.configuration = mink.Configuration(model, q=self.robot.natural_qpos.copy())
        self.frame_tasks = [
            mink.FrameTask(
                frame_name=k.frame_name,
                frame_type=k.frame_type,
                position_cost=cfg.keypoint_costs[k.name].position,
                orientation_cost=cfg.keypoint_costs[k.name].orientation,
                lm_damping=cfg.lm_damping,
            )
            for k in self.robot.keypoints
        ]
        self.posture_task = mink.PostureTask(model, cost=cfg.posture_cost)
        self.posture_task.set_target(self.robot.natural_qpos)
        self.tasks: list[mink.Task] = [*self.frame_tasks, self.posture_task]
        self.box_limit = JointBoxLimit(
            self.robot,
            self._ik_joint_ranges(),
            gain=cfg.limit_gain,
            max_step=cfg.max_joint_step,
            max_joint_velocity=cfg.max_joint_velocity,
            max_base_linear_velocity=cfg.max_base_linear_velocity,
            max_base_angular_velocity=cfg.max_base_angular_velocity,
        )
        self.limits: list[mink.Limit] = [self.box_limit]
        self.collision_limit: SeparatingCollisionLimit | None = None
        if cfg.collision.enabled:
            self.collision_limit = SeparatingCollisionLimit(
                model,
                geom_pairs=[(list(a), list(b)) for a, b in cfg.collision.pairs],
                gain=cfg.collision.gain,
                minimum_distance_from_collisions=cfg.collision.margin + cfg.collision.solver_buffer,
                collision_detection_distance=cfg.collision.detection_distance,
            )
            self.limits.append(self.collision_limit)
        self.constraints = [
            mink.DofFreezingTask(model, dof_indices=[int(i) for i in self.robot.gripper_dof_adr])
        ]
        self.monitor = FeasibilityMonitor(self.robot, cfg.collision, cfg.feasibility)
        self._target_pos = np.full((len(self.frame_tasks), 3), np.nan)
        self._target_quat = np.full((len(self.frame_tasks), 4), np.nan)
        self._has_target = np.zeros(len(self.frame_tasks), dtype=bool)
        self.reset()

    def _ik_joint_ranges(self) -> np.ndarray:
        """(29, 2) joint ranges with the IK-only tightening of ``IKConfig.joint_ranges``."""
        ranges = self.robot.joint_limits.copy()
        for name, (lower, upper) in self.config.joint_ranges.items():
            if name not in self.robot.joint_names:
                raise InputError(f"IK joint range names an unknown joint {name!r}")
            j = self.robot.joint_names.index(name)
            if lower is not None:
                ranges[j, 0] = max(ranges[j, 0], lower)
            if upper is not None:
                ranges[j, 1] = min(ranges[j, 1], upper)
        return ranges

    # ----------------------------------------------------------------------------- state

    @property
    def qpos(self) -> np.ndarray:
        return self.configuration.q.copy()

    def reset(self, qpos: np.ndarray | None = None) -> None:
        """Forget targets and return to ``qpos`` (default: the natural posture)."""
        q = self.robot.natural_qpos if qpos is None else qpos
        self.configuration.update(np.asarray(q, dtype=float).copy())
        self._has_target[:] = False
        self._last_time: float | None = None
        self._previous: np.ndarray | None = None
        self.box_limit.set_reference(None)

    def set_targets(
        self, pos: np.ndarray, quat: np.ndarray, valid: np.ndarray | None = None
    ) -> None:
        """Set the frame-task targets of the valid keypoints; invalid ones hold their last.

        A keypoint that never had a valid target holds the robot's current frame pose.
        """
        valid = np.ones(len(pos), dtype=bool) if valid is None else np.asarray(valid, bool)
        for i, task in enumerate(self.frame_tasks):
            if valid[i]:
                self._target_pos[i] = pos[i]
                self._target_quat[i] = quat[i]
                self._has_target[i] = True
                task.set_target(mink.SE3(wxyz_xyz=np.concatenate([quat[i], pos[i]])))
            elif not self._has_target[i]:
                task.set_target_from_configuration(self.configuration)
                fp, fq = self.monitor.keypoint_poses(self.configuration.data)
                self._target_pos[i], self._target_quat[i] = fp[i], fq[i]

    def _place_at_pelvis_target(self) -> None:
        """Natural posture placed at the pelvis target: a sane start for a first frame."""
        q = self.robot.natural_qpos.copy()
        pelvis = self.robot.keypoint_names.index("pelvis")
        if self._has_target[pelvis]:
            q[:3] = self._target_pos[pelvis]
            q[3:7] = self._target_quat[pelvis]
        self.configuration.update(q)

    # ----------------------------------------------------------------------------- solving

    def _step(self) -> None:
        velocity = mink.solve_ik(
            self.configuration,
            self.tasks,
            _DT,
            solver=self.config.solver,
            damping=1e-12,
            limits=self.limits,
            constraints=self.constraints,
        )
        if self.collision_limit is None or not self.collision_limit.active_pairs:
            self.configuration.integrate_inplace(velocity, _DT)
            return
        # Backtracking on the collision constraint: it is linearised, and between two nearly
        # parallel capsules the closest points can jump from one end to the other, so a full
        # step the QP thought safe can cut into the margin. Halve it until it does not.
        data = self.configuration.data
        before = self.collision_limit.min_active_distance(data)
        floor = min(before, self.config.collision.margin) - 1e-4
        start = self.configuration.q.copy()
        for fraction in (1.0, 0.5, 0.25, 0.125):
            self.configuration.update(start)
            self.configuration.integrate_inplace(velocity * fraction, _DT)
            if self.collision_limit.min_active_distance(data) >= floor:
                return
        self.configuration.update(start)

    def _task_errors(self) -> tuple[float, float, float]:
        """Largest position (m) and orientation (rad) frame-task error over valid keypoints,
        and the frame tasks' weighted squared error :math:`\\sum_k \\lVert W_k e_k \\rVert^2`."""
        pos_err, ori_err, cost = 0.0, 0.0, 0.0
        for i, task in enumerate(self.frame_tasks):
            if self._has_target[i]:
                e = task.compute_error(self.configuration)
                pos_err = max(pos_err, float(np.linalg.norm(e[:3])))
                ori_err = max(ori_err, float(np.linalg.norm(e[3:])))
                cost += float(np.sum((task.cost * e) ** 2))
        return pos_err, ori_err, cost

    def iterate(
        self,
        max_iterations: int,
        position_tolerance: float = 0.0,
        orientation_tolerance: float = 0.0,
        min_improvement: float = 0.0,
        separation_iterations: int = 0,
    ) -> int:
        """Solve up to ``max_iterations`` QPs; stop early at tolerance or on stagnation.

        While a collision pair is inside the margin, iterating goes on (up to
        ``separation_iterations`` in all) so the margin is restored before stopping.
        Returns the number of iterations spent. With zero tolerances this is a fixed budget
        (no error evaluation at all, the streaming mode).
        """
        check = position_tolerance > 0.0 or orientation_tolerance > 0.0
        prev = np.inf
        for it in range(1, max_iterations + 1):
            try:
                self._step()
            except mink.NoSolutionFound:
                # Infeasible QP (e.g. a start inside a collision margin): keep the last
                # configuration rather than inventing one; the report flags the frame.
                return it
            if check:
                pos_err, ori_err, cost = self._task_errors()
                if it < separation_iterations and self._inside_margin():
                    continue  # keep separating (SeparatingCollisionLimit) before stopping
                if pos_err <= position_tolerance and ori_err <= orientation_tolerance:
                    return it
                # Stagnation of the whole objective, not of the worst keypoint: an
                # unreachable keypoint stalls while the others still converge.
                if np.sqrt(prev) - np.sqrt(cost) < min_improvement:
                    return it
                prev = cost
        return max_iterations

    def _inside_margin(self, tolerance: float = 5e-4) -> bool:
        if self.collision_limit is None:
            return False
        distance = self.collision_limit.min_active_distance(self.configuration.data)
        return distance < self.config.collision.margin - tolerance

    def evaluate(self) -> FrameFeasibility:
        """Feasibility of the current configuration against the current targets."""
        return self.monitor.evaluate(
            self.configuration.data, self._target_pos, self._target_quat, self._has_target
        )

    def stream(
        self,
        pos: np.ndarray,
        quat: np.ndarray,
        valid: np.ndarray | None = None,
        time: float | None = None,
    ) -> np.ndarray:
        """One live frame: set targets, spend the streaming budget, return ``qpos``.

        Warm-started from the previous frame; the first frame starts from the natural
        posture at the pelvis target and is solved to tolerance. With ``time`` (seconds) the
        frame-to-frame velocity bounds apply.
        """
        self._advance(pos, quat, valid, time, to_tolerance=False)
        return self.configuration.q.copy()

    def _advance(
        self,
        pos: np.ndarray,
        quat: np.ndarray,
        valid: np.ndarray | None,
        time: float | None,
        to_tolerance: bool,
    ) -> int:
        """Solve the next frame of a sequence; returns the iterations spent."""
        b = self.config.batch
        self.set_targets(pos, quat, valid)
        if self._previous is None:
            self._place_at_pelvis_target()
            self.box_limit.set_reference(None)
            budget = b.first_frame_iterations
            to_tolerance = True
        else:
            dt = None if time is None or self._last_time is None else time - self._last_time
            self.box_limit.set_reference(self._previous if dt is not None else None, dt or 0.0)
            budget = b.max_iterations if to_tolerance else self.config.streaming.iterations
        if to_tolerance:
            spent = self.iterate(
                budget,
                b.position_tolerance,
                b.orientation_tolerance,
                b.min_improvement,
                b.separation_iterations,
            )
        else:
            spent = self.iterate(budget)
        self._last_time = time
        self._previous = self.configuration.q.copy()
        return spent

    def solve_streaming(self, targets: KeypointTargets) -> IKResult:
        """Run a whole clip through the streaming mode (what the preview would show)."""
        self.reset()
        qpos = np.empty((targets.num_frames, self.robot.model.nq))
        frames: list[FrameFeasibility] = []
        iterations = np.full(targets.num_frames, self.config.streaming.iterations)
        elapsed = 0.0
        for t in range(targets.num_frames):
            start = _time.perf_counter()
            qpos[t] = self.stream(targets.pos[t], targets.quat[t], targets.valid[t],
                                  float(targets.time[t]))
            elapsed += _time.perf_counter() - start
            frames.append(self.evaluate())
        return self._result(targets, qpos, frames, iterations, elapsed)

    def solve_batch(self, targets: KeypointTargets, progress: bool = False) -> IKResult:
        """Solve every frame to tolerance, warm-started from the previous one."""
        n = targets.num_frames
        qpos = np.empty((n, self.robot.model.nq))
        iterations = np.zeros(n, dtype=int)
        frames: list[FrameFeasibility] = []
        self.reset()
        elapsed = 0.0
        for t in tqdm(range(n), desc="batch IK", unit="frame", disable=not progress, leave=False):
            start = _time.perf_counter()
            iterations[t] = self._advance(
                targets.pos[t], targets.quat[t], targets.valid[t], float(targets.time[t]), True
            )
            elapsed += _time.perf_counter() - start
            qpos[t] = self.configuration.q
            frames.append(self.evaluate())
        qpos[:, 3:7] = quat_make_continuous(qpos[:, 3:7])
        return self._result(targets, qpos, frames, iterations, elapsed)

    def _result(
        self,
        targets: KeypointTargets,
        qpos: np.ndarray,
        frames: list[FrameFeasibility],
        iterations: np.ndarray,
        elapsed: float,
    ) -> IKResult:
        joint_pos = qpos[:, self.robot.joint_qpos_adr]
        lim = self.robot.joint_limits
        violations = int(np.sum((joint_pos < lim[:, 0] - 1e-6) | (joint_pos > lim[:, 1] + 1e-6)))
        report = FeasibilityReport.from_frames(
            targets.time, frames, violations, self.robot.joint_names
        )
        return IKResult(targets, qpos, report, iterations, elapsed)


def forward_keypoints(robot: G1Robot, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 5, 3) positions and (T, 5, 4) wxyz orientations of the keypoints for ``qpos``."""
    monitor = FeasibilityMonitor(robot, IKConfig().collision, IKConfig().feasibility)
    data = mujoco.MjData(robot.model)
    qpos = np.atleast_2d(qpos)
    pos = np.empty((len(qpos), len(robot.keypoints), 3))
    quat = np.empty((len(qpos), len(robot.keypoints), 4))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(robot.model, data)
        pos[t], quat[t] = monitor.keypoint_poses(data)
    return pos, quat
