r"""The two inequality limits of humi's IK, as mink ``Limit`` subclasses.

* :class:`JointBoxLimit`: one box on the tangent step :math:`\Delta q` that intersects the
  joint range (approached at a gain, like mink's ``ConfigurationLimit``), a per-iteration
  trust region on every hinge, and the frame-to-frame velocity bounds. Three box limits as
  one keeps the QP at :math:`2 n_v` rows instead of about three times that, which is most
  of daqp's time per solve.
* :class:`SeparatingCollisionLimit`: mink's ``CollisionAvoidanceLimit`` plus recovery for
  pairs already inside the margin.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from humi.robot import G1Robot


class JointBoxLimit(mink.Limit):
    r"""Box constraint :math:`\ell \le \Delta q \le u` on the tangent step, where per hinge

    .. math::

        u = \min(\gamma (q_{\max} - q),\; s_{\max},\; \dot q_{\max}\Delta t - \delta),

        \ell = \max(\gamma (q_{\min} - q),\; -s_{\max},\; -\dot q_{\max}\Delta t - \delta),
        \qquad \delta = q \ominus q_{t-1},

    and on the floating base only the frame-to-frame terms, with :math:`v_{\max}` for the
    world-frame linear and :math:`\omega_{\max}` for the local angular components.

    The frame-to-frame terms (:meth:`set_reference`) bound the change from the previous
    frame's solution over all of a frame's iterations, so an IK branch switch (a wrist
    flipping, a leg snapping out of a stretched pose, the base swinging toward an unreachable
    hand) is spread over several frames instead of happening in one.
    """

    def __init__(
        self,
        robot: G1Robot,
        joint_ranges: np.ndarray,
        gain: float,
        max_step: float,
        max_joint_velocity: float,
        max_base_linear_velocity: float,
        max_base_angular_velocity: float,
    ) -> None:
        self.model = robot.model
        self.nv = robot.model.nv
        self.qpos_adr = robot.joint_qpos_adr
        self.dof_adr = robot.joint_dof_adr
        self.joint_ranges = np.asarray(joint_ranges, dtype=float)
        self.gain = gain
        self.max_step = max_step
        self.rates = np.full(self.nv, np.inf)
        self.rates[:3] = max_base_linear_velocity
        self.rates[3:6] = max_base_angular_velocity
        self.rates[self.dof_adr] = max_joint_velocity
        self._reference: np.ndarray | None = None
        self._max_change = np.zeros(self.nv)
        self._offset = np.zeros(self.nv)
        self._G = np.vstack([np.eye(self.nv), -np.eye(self.nv)])

    def set_reference(self, qpos: np.ndarray | None, frame_dt: float = 0.0) -> None:
        """Bound the change from ``qpos`` (the previous frame) to rates times ``frame_dt``."""
        self._reference = None if qpos is None else np.array(qpos, dtype=float)
        self._max_change = self.rates * frame_dt

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        upper = np.full(self.nv, np.inf)
        lower = np.full(self.nv, -np.inf)
        q = configuration.q[self.qpos_adr]
        upper[self.dof_adr] = np.minimum(self.gain * (self.joint_ranges[:, 1] - q), self.max_step)
        lower[self.dof_adr] = np.maximum(self.gain * (self.joint_ranges[:, 0] - q), -self.max_step)
        if self._reference is not None:
            mujoco.mj_differentiatePos(
                self.model, self._offset, 1.0, self._reference, configuration.q
            )
            upper = np.minimum(upper, np.maximum(self._max_change - self._offset, 0.0))
            lower = np.maximum(lower, np.minimum(-self._max_change - self._offset, 0.0))
        # Where bounds conflict (a configuration already outside one of them), the joint
        # range and trust region win over the frame-to-frame bound.
        upper = np.maximum(upper, lower)
        h = np.concatenate([upper, -lower]) / dt
        keep = np.isfinite(h)
        return mink.Constraint(G=self._G[keep], h=h[keep])


class SeparatingCollisionLimit(mink.CollisionAvoidanceLimit):
    r"""mink's collision limit, plus recovery for pairs already inside the margin.

    mink bounds the approach of a pair by :math:`\gamma (d - d_m)` while it is outside the
    margin and forbids approach (bound 0) once inside. The linearisation errs at second
    order, so over many iterations on an unreachable target a pair can creep inside and
    stay there. Here a pair inside the margin must separate by
    :math:`\min(\gamma (d_m - d), s_{\max})` per iteration instead, so the margin is
    restored rather than merely defended. The pairs that entered the last QP are kept, so
    :meth:`min_active_distance` can check the margin without testing every pair.
    """

    max_separation_step: float = 0.005

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.active_pairs: list[tuple[int, int]] = []

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        constraint = super().compute_qp_inequalities(configuration, dt)
        G, h = constraint.G, constraint.h
        if G is None or h is None:
            self.active_pairs = []
            return constraint
        active = np.any(G != 0.0, axis=1)
        self.active_pairs = [self.geom_id_pairs[row] for row in np.flatnonzero(active)]
        for row in np.flatnonzero(active & (h <= self.bound_relaxation)):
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

    def min_active_distance(self, data: mujoco.MjData) -> float:
        """Smallest distance now over the pairs of the last QP (inf when none was near)."""
        best = np.inf
        for g1, g2 in self.active_pairs:
            d = mujoco.mj_geomDistance(
                self.model, data, g1, g2, self.collision_detection_distance, self._fromto
            )
            best = min(best, d)
        return best
