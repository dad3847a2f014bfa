r"""Whole-body IK for the G1 on five unscaled keypoint targets, with mink.

Each iteration solves mink's differential-IK quadratic program

.. math::

    \min_{\Delta q}\; \sum_{k=1}^{5} \lVert W_k (J_k \Delta q + e_k) \rVert^2
      + c_p^2 \lVert \Delta q - (q_\mathrm{nat} \ominus q) \rVert^2_{\text{joints}}
      + \mu \lVert \Delta q \rVert^2
    \quad \text{s.t.}\quad q \oplus \Delta q \in [q_{\min}, q_{\max}],\;
      d_{ij} + n_{ij}^\top J_{ij} \Delta q \ge d_\mathrm{margin},\;
      \Delta q_\mathrm{wrist\,yaw} = 0

(five ``FrameTask`` errors :math:`e_k` in :math:`\mathfrak{se}(3)`, a ``PostureTask``,
``ConfigurationLimit``, ``CollisionAvoidanceLimit`` linearised on the near geom pairs, and a
``DofFreezingTask`` equality constraint that holds the gripper-driving wrist-yaw joints at
zero), then integrates :math:`q \leftarrow q \oplus \Delta q`.

Two modes share the solver:

* **streaming** (:meth:`WholeBodyIK.stream`): warm-started from the previous frame, a fixed
  number of iterations, for the live preview;
* **batch** (:meth:`WholeBodyIK.solve_batch`): every frame iterated to a tolerance, then a
  null-space smoothing pass re-solves each frame from the moving average of its neighbours,
  with the posture task pulling toward that average, so redundant directions and unreachable
  frames change smoothly while reachable targets stay at tolerance.
"""

from __future__ import annotations

import copy
import time as _time
from dataclasses import dataclass

import mink
import mujoco
import numpy as np
from tqdm import tqdm

from humi.errors import HumiError
from humi.geometry import quat_make_continuous
from humi.ik.config import IKConfig
from humi.ik.feasibility import FeasibilityMonitor, FeasibilityReport, FrameFeasibility
from humi.ik.targets import KeypointTargets
from humi.robot import G1Robot, default_robot

# mink's QP is posed in velocities; the integration step only rescales them. The limits'
# bounds scale by 1/dt as well, so any positive value gives the same Δq.
_DT = 1.0


class SeparatingCollisionLimit(mink.CollisionAvoidanceLimit):
    r"""mink's collision limit, plus recovery for pairs already inside the margin.

    mink bounds the approach of a pair by :math:`\gamma (d - d_m)` while it is outside the
    margin and forbids approach (bound 0) once inside. The linearisation errs at second
    order, so over many iterations on an unreachable target a pair can creep inside and
    stay there. Here a pair inside the margin must separate by
    :math:`\min(\gamma (d_m - d), s_{\max})` per iteration instead, so the margin is
    restored rather than merely defended.
    """

    max_separation_step: float = 0.005

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        constraint = super().compute_qp_inequalities(configuration, dt)
        G, h = constraint.G, constraint.h
        if G is None or h is None:
            return constraint
        inside = np.flatnonzero((h <= self.bound_relaxation) & np.any(G != 0.0, axis=1))
        for row in inside:
            g1, g2 = self.geom_id_pairs[row]
            d = mujoco.mj_geomDistance(
                self.model,
                configuration.data,
                g1,
                g2,
                self.collision_detection_distance,
                self._fromto,
            )
            push = min(
                self.gain * (self.minimum_distance_from_collisions - d), self.max_separation_step
            )
            h[row] = -push / dt
        return constraint


@dataclass
class IKResult:
    """A solved trajectory and its feasibility."""

    targets: KeypointTargets
    """The targets actually solved for (pelvis height already scaled)."""
    qpos: np.ndarray
    """(T, nq) MuJoCo configurations: base position, wxyz base orientation, 29 joints."""
    report: FeasibilityReport
    iterations: np.ndarray
    """(T,) solver iterations spent per frame."""
    solve_seconds: float
    """Wall time of the solve alone (no model loading or I/O)."""

    @property
    def time(self) -> np.ndarray:
        return self.targets.time

    @property
    def frames_per_second(self) -> float:
        return float(len(self.qpos) / self.solve_seconds) if self.solve_seconds > 0 else 0.0


class FrameToFrameLimit(mink.Limit):
    r"""Velocity bounds between successive frames, for the whole of a frame's iterations.

    Every hinge: :math:`|q_t - q_{t-1}| \le \dot q_{\max} \Delta t`; the floating base:
    each component of :math:`q_t \ominus q_{t-1}` (world linear, local angular) within
    :math:`v_{\max} \Delta t` and :math:`\omega_{\max} \Delta t`. mink's ``VelocityLimit``
    bounds one iteration's step; this bounds the change from the previous *frame's*
    solution, so an IK branch switch (a wrist flipping, a leg snapping out of a stretched
    pose, the base swinging to reach an unreachable hand) is spread over several frames
    instead of happening in one. Inactive until :meth:`set_reference` is called.
    """

    def __init__(
        self,
        robot: G1Robot,
        max_joint_velocity: float,
        max_base_linear: float,
        max_base_angular: float,
    ) -> None:
        self.model = robot.model
        self.nv = robot.model.nv
        self.qpos_adr = robot.joint_qpos_adr
        self.rates = np.empty(self.nv)
        self.rates[:3] = max_base_linear
        self.rates[3:6] = max_base_angular
        self.rates[6:] = np.inf
        self.rates[robot.joint_dof_adr] = max_joint_velocity
        self._reference: np.ndarray | None = None
        self._max_change = np.zeros(self.nv)
        self._offset = np.zeros(self.nv)
        self._G = np.vstack([np.eye(self.nv), -np.eye(self.nv)])

    def set_reference(self, qpos: np.ndarray | None, frame_dt: float = 0.0) -> None:
        self._reference = None if qpos is None else np.array(qpos, dtype=float)
        self._max_change = self.rates * frame_dt

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        if self._reference is None:
            return mink.Constraint()
        # Tangent-space offset of the current configuration from the reference frame's.
        mujoco.mj_differentiatePos(self.model, self._offset, 1.0, self._reference, configuration.q)
        upper = np.maximum(self._max_change - self._offset, 0.0)
        lower = np.maximum(self._max_change + self._offset, 0.0)
        h = np.concatenate([upper, lower]) / dt
        keep = np.isfinite(h)
        return mink.Constraint(G=self._G[keep], h=h[keep])


class WholeBodyIK:
    """The G1 whole-body IK on the five keypoints (see the module docstring for the math)."""

    def __init__(self, robot: G1Robot | None = None, config: IKConfig | None = None) -> None:
        self.robot = robot or default_robot()
        self.config = config or IKConfig()
        cfg = self.config
        model = self.robot.model
        missing = set(self.robot.keypoint_names) - set(cfg.keypoint_costs)
        if missing:
            raise HumiError(f"IK config has no cost for keypoints {sorted(missing)}")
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
        self.limits: list[mink.Limit] = [
            mink.ConfigurationLimit(self._limit_model(), gain=cfg.limit_gain),
            mink.VelocityLimit(
                model, {n: cfg.max_joint_step / _DT for n in self.robot.joint_names}
            ),
        ]
        self.frame_limit = FrameToFrameLimit(
            self.robot,
            cfg.max_joint_velocity,
            cfg.max_base_linear_velocity,
            cfg.max_base_angular_velocity,
        )
        self.limits.append(self.frame_limit)
        if cfg.collision.enabled:
            self.limits.append(
                SeparatingCollisionLimit(
                    model,
                    geom_pairs=[(list(a), list(b)) for a, b in cfg.collision.pairs],
                    gain=cfg.collision.gain,
                    minimum_distance_from_collisions=cfg.collision.margin
                    + cfg.collision.solver_buffer,
                    collision_detection_distance=cfg.collision.detection_distance,
                )
            )
        self.constraints = [
            mink.DofFreezingTask(model, dof_indices=[int(i) for i in self.robot.gripper_dof_adr])
        ]
        self.monitor = FeasibilityMonitor(self.robot, cfg.collision, cfg.feasibility)
        self._target_pos = np.full((len(self.frame_tasks), 3), np.nan)
        self._target_quat = np.full((len(self.frame_tasks), 4), np.nan)
        self._has_target = np.zeros(len(self.frame_tasks), dtype=bool)
        self._started = False

    def _limit_model(self) -> mujoco.MjModel:
        """A copy of the model whose joint ranges carry the IK-only tightening."""
        model = copy.copy(self.robot.model)
        for name, (lower, upper) in self.config.joint_ranges.items():
            try:
                jid = model.joint(name).id
            except KeyError:
                raise HumiError(f"IK joint range names an unknown joint {name!r}") from None
            low, high = model.jnt_range[jid]
            model.jnt_range[jid] = (
                low if lower is None else max(low, lower),
                high if upper is None else min(high, upper),
            )
        return model

    # ----------------------------------------------------------------------------- state

    @property
    def qpos(self) -> np.ndarray:
        return self.configuration.q.copy()

    def reset(self, qpos: np.ndarray | None = None) -> None:
        """Forget targets and return to ``qpos`` (default: the natural posture)."""
        q = self.robot.natural_qpos if qpos is None else qpos
        self.configuration.update(np.asarray(q, dtype=float).copy())
        self._has_target[:] = False
        self._started = False
        self._last_time: float | None = None
        self.frame_limit.set_reference(None)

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
        self.configuration.integrate_inplace(velocity, _DT)

    def _max_errors(self) -> tuple[float, float]:
        """Largest position (m) and orientation (rad) frame-task error over valid keypoints."""
        pos_err, ori_err = 0.0, 0.0
        for i, task in enumerate(self.frame_tasks):
            if self._has_target[i]:
                e = task.compute_error(self.configuration)
                pos_err = max(pos_err, float(np.linalg.norm(e[:3])))
                ori_err = max(ori_err, float(np.linalg.norm(e[3:])))
        return pos_err, ori_err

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
                pos_err, ori_err = self._max_errors()
                if it < separation_iterations and self._inside_margin():
                    continue  # keep separating (SeparatingCollisionLimit) before stopping
                if pos_err <= position_tolerance and ori_err <= orientation_tolerance:
                    return it
                score = pos_err + 0.1 * ori_err
                if prev - score < min_improvement:
                    return it
                prev = score
        return max_iterations

    def _inside_margin(self, tolerance: float = 5e-4) -> bool:
        if not self.config.collision.enabled:
            return False
        distance, _ = self.monitor.min_collision_distance(self.configuration.data)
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
        posture at the pelvis target and gets the batch first-frame budget. With ``time``
        (seconds), joints move at most ``max_joint_velocity`` since the previous frame.
        """
        self.set_targets(pos, quat, valid)
        self._limit_change_since_last_frame(time)
        if not self._started:
            self._place_at_pelvis_target()
            b = self.config.batch
            self.iterate(
                b.first_frame_iterations,
                b.position_tolerance,
                b.orientation_tolerance,
                b.min_improvement,
                b.separation_iterations,
            )
            self._started = True
        else:
            self.iterate(self.config.streaming.iterations)
        return self.configuration.q.copy()

    def _limit_change_since_last_frame(self, time: float | None) -> None:
        if time is None or self._last_time is None or not self._started:
            self.frame_limit.set_reference(None)
        else:
            self.frame_limit.set_reference(self.configuration.q, max(time - self._last_time, 0.0))
        self._last_time = time

    def scaled_targets(self, targets: KeypointTargets) -> KeypointTargets:
        """Targets with the configured pelvis height scale applied (and nothing else)."""
        if self.config.pelvis_height_scale == 1.0:
            return targets
        return targets.with_pelvis_height_scaled(
            self.config.pelvis_height_scale, self.config.floor_height
        )

    def solve_streaming(self, targets: KeypointTargets) -> IKResult:
        """Run a whole clip through the streaming mode (what the preview would show)."""
        targets = self.scaled_targets(targets)
        self.reset()
        qpos = np.empty((targets.num_frames, self.robot.model.nq))
        frames: list[FrameFeasibility] = []
        iterations = np.full(targets.num_frames, self.config.streaming.iterations)
        start = _time.perf_counter()
        for t in range(targets.num_frames):
            qpos[t] = self.stream(
                targets.pos[t], targets.quat[t], targets.valid[t], float(targets.time[t])
            )
            frames.append(self.evaluate())
        elapsed = _time.perf_counter() - start
        return self._result(targets, qpos, frames, iterations, elapsed)

    def solve_batch(self, targets: KeypointTargets, progress: bool = False) -> IKResult:
        """Solve every frame to tolerance, then smooth in the task null space."""
        targets = self.scaled_targets(targets)
        b = self.config.batch
        n = targets.num_frames
        qpos = np.empty((n, self.robot.model.nq))
        iterations = np.zeros(n, dtype=int)
        self.reset()
        start = _time.perf_counter()
        bar = tqdm(total=n, desc="batch IK", unit="frame", disable=not progress, leave=False)
        for t in range(n):
            self.set_targets(targets.pos[t], targets.quat[t], targets.valid[t])
            if t == 0:
                self._place_at_pelvis_target()
            else:
                self.frame_limit.set_reference(qpos[t - 1], targets.time[t] - targets.time[t - 1])
            budget = b.first_frame_iterations if t == 0 else b.max_iterations
            iterations[t] = self.iterate(
                budget,
                b.position_tolerance,
                b.orientation_tolerance,
                b.min_improvement,
                b.separation_iterations,
            )
            qpos[t] = self.configuration.q
            bar.update()
        bar.close()
        self.frame_limit.set_reference(None)
        qpos[:, 3:7] = quat_make_continuous(qpos[:, 3:7])
        if b.smoothing_window > 0 and n > 2:
            qpos, extra = self._smooth(targets, qpos, progress)
            iterations += extra
        frames = []
        for t in range(n):
            self.set_targets(targets.pos[t], targets.quat[t], targets.valid[t])
            self.configuration.update(qpos[t])
            frames.append(self.evaluate())
        elapsed = _time.perf_counter() - start
        self.posture_task.set_target(self.robot.natural_qpos)
        return self._result(targets, qpos, frames, iterations, elapsed)

    def _smooth(
        self, targets: KeypointTargets, qpos: np.ndarray, progress: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        b = self.config.batch
        n = len(qpos)
        dt = float(np.median(np.diff(targets.time)))
        half = max(1, round(b.smoothing_window / dt / 2))
        joints = self.robot.joint_qpos_adr
        # Moving average of the joint angles (the base follows the pelvis task exactly).
        padded = np.pad(qpos[:, joints], ((half, half), (0, 0)), mode="edge")
        kernel = np.ones(2 * half + 1) / (2 * half + 1)
        averaged = np.stack(
            [np.convolve(padded[:, j], kernel, "valid") for j in range(len(joints))], axis=1
        )
        out = qpos.copy()
        extra = np.zeros(n, dtype=int)
        saved_cost = self.posture_task.cost.copy()
        self.posture_task.set_cost(b.smoothing_posture_cost)
        bar = tqdm(total=n, desc="smoothing", unit="frame", disable=not progress, leave=False)
        for t in range(n):
            self.set_targets(targets.pos[t], targets.quat[t], targets.valid[t])
            start_q = qpos[t].copy()
            start_q[joints] = averaged[t]
            if t > 0:
                frame_dt = targets.time[t] - targets.time[t - 1]
                # Start inside the frame-to-frame bound so the bound holds for the result.
                reach = self.config.max_joint_velocity * frame_dt
                previous = out[t - 1, joints]
                start_q[joints] = np.clip(start_q[joints], previous - reach, previous + reach)
                self.frame_limit.set_reference(out[t - 1], frame_dt)
            self.posture_task.set_target(start_q)
            self.configuration.update(start_q)
            extra[t] = self.iterate(
                b.smoothing_iterations,
                b.position_tolerance,
                b.orientation_tolerance,
                b.min_improvement,
                b.separation_iterations,
            )
            out[t] = self.configuration.q
            bar.update()
        bar.close()
        self.frame_limit.set_reference(None)
        self.posture_task.cost[:] = saved_cost
        out[:, 3:7] = quat_make_continuous(out[:, 3:7])
        return out, extra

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
