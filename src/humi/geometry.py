"""SE(3) and SO(3) helpers: the one place for rotation and pose arithmetic in humi.

Conventions (DESIGN §2): quaternions are **wxyz**, scalar first, as in MuJoCo and mjlab.
Every function is vectorised over leading dimensions (``(..., 4)`` quaternions, ``(..., 3)``
vectors) and built on :mod:`scipy.spatial.transform`, which is xyzw internally; the
conversion happens here and nowhere else. mink's own lie types appear only at the IK
boundary (:mod:`humi.ik`), where a single pose is handed to a ``FrameTask``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

ArrayLike = npt.ArrayLike
Array = np.ndarray


def xyzw_to_wxyz(quat_xyzw: ArrayLike) -> Array:
    """Reorder ``(..., 4)`` quaternions from scalar-last (scipy, OpenVR) to scalar-first."""
    q = np.asarray(quat_xyzw, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def wxyz_to_xyzw(quat_wxyz: ArrayLike) -> Array:
    """Reorder ``(..., 4)`` quaternions from scalar-first to scalar-last."""
    q = np.asarray(quat_wxyz, dtype=float)
    return np.concatenate([q[..., 1:], q[..., 0:1]], axis=-1)


def _rotation(quat_wxyz: ArrayLike) -> Rotation:
    q = np.asarray(quat_wxyz, dtype=float)
    return Rotation.from_quat(wxyz_to_xyzw(q.reshape(-1, 4)))


def _from_rotation(rotation: Rotation, shape: tuple[int, ...]) -> Array:
    return xyzw_to_wxyz(rotation.as_quat()).reshape(*shape, 4)


def quat_normalize(quat: ArrayLike) -> Array:
    """Unit quaternions; raises ``ValueError`` on a zero-norm quaternion."""
    q = np.asarray(quat, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("zero-norm quaternion")
    return q / norm


def quat_identity(shape: tuple[int, ...] = ()) -> Array:
    """Identity quaternions ``(*shape, 4)``."""
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def quat_multiply(a: ArrayLike, b: ArrayLike) -> Array:
    r"""Hamilton product :math:`a \otimes b` (rotation ``b`` first, then ``a``), broadcasting."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(quat: ArrayLike) -> Array:
    """Conjugate, the inverse of a unit quaternion."""
    q = np.array(quat, dtype=float)
    q[..., 1:] *= -1.0
    return q


def quat_rotate(quat: ArrayLike, vec: ArrayLike) -> Array:
    r"""Rotate vectors: :math:`v' = R(q)\,v`, broadcasting ``(..., 4)`` against ``(..., 3)``."""
    q = np.asarray(quat, dtype=float)
    v = np.asarray(vec, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    # v' = v + 2 w (u x v) + 2 u x (u x v), the expanded sandwich product q v q*.
    uv = _cross(u, v)
    return v + 2.0 * w * uv + 2.0 * _cross(u, uv)


def _cross(a: Array, b: Array) -> Array:
    """``a x b`` over the last axis, broadcasting (component-wise: ``np.cross`` costs ten
    times as much on the small arrays of the 50 Hz loop)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def quat_to_matrix(quat: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` from ``(..., 4)`` wxyz quaternions."""
    q = np.asarray(quat, dtype=float)
    return _rotation(q).as_matrix().reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(matrix: ArrayLike) -> Array:
    """wxyz quaternions with non-negative scalar part from ``(..., 3, 3)`` rotation matrices."""
    m = np.asarray(matrix, dtype=float)
    q = _from_rotation(Rotation.from_matrix(m.reshape(-1, 3, 3)), m.shape[:-2])
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_from_euler(angles: ArrayLike, axes: str, degrees: bool = False) -> Array:
    """Quaternions from Euler angles ``(..., len(axes))``.

    ``axes`` is scipy's sequence string: upper case for intrinsic rotations about the moving
    axes (BVH's ``Zrotation Yrotation Xrotation`` channels are ``"ZYX"``, i.e.
    :math:`R = R_z R_y R_x`), lower case for extrinsic ones.
    """
    a = np.asarray(angles, dtype=float)
    rot = Rotation.from_euler(axes, a.reshape(-1, len(axes)), degrees=degrees)
    return _from_rotation(rot, a.shape[:-1])


def so3_log(quat: ArrayLike) -> Array:
    r"""Rotation vectors :math:`\log(q)^\vee = \theta\,\hat u` with :math:`\theta \in [0, \pi]`."""
    q = np.asarray(quat, dtype=float)
    return _rotation(q).as_rotvec().reshape(*q.shape[:-1], 3)


def so3_exp(rotvec: ArrayLike) -> Array:
    r"""Quaternions :math:`\exp(\theta\,\hat u)` from ``(..., 3)`` rotation vectors."""
    w = np.asarray(rotvec, dtype=float)
    return _from_rotation(Rotation.from_rotvec(w.reshape(-1, 3)), w.shape[:-1])


def quat_angle(quat: ArrayLike) -> Array:
    r"""Rotation angle :math:`\theta = 2\,\mathrm{atan2}(\lVert u\rVert, |w|) \in [0, \pi]`."""
    q = np.asarray(quat, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def quat_distance(a: ArrayLike, b: ArrayLike) -> Array:
    r"""Geodesic angle between orientations: :math:`\theta(a^{-1} \otimes b)`, radians."""
    return quat_angle(quat_multiply(quat_conjugate(a), b))


def quat_make_continuous(quat: ArrayLike, axis: int = 0) -> Array:
    """Flip signs along ``axis`` so successive quaternions lie in the same hemisphere.

    ``q`` and ``-q`` are the same rotation; interpolation and finite differences need the
    representation that changes continuously.
    """
    q = np.moveaxis(np.array(quat, dtype=float), axis, 0)
    for i in range(1, q.shape[0]):
        flip = np.sum(q[i] * q[i - 1], axis=-1) < 0.0
        q[i][flip] *= -1.0
    return np.moveaxis(q, 0, axis)


def quat_slerp(a: ArrayLike, b: ArrayLike, fraction: ArrayLike) -> Array:
    r"""Spherical interpolation :math:`a \otimes \exp(f \log(a^{-1} b))`, shortest path."""
    a = np.asarray(a, dtype=float)
    delta = quat_multiply(quat_conjugate(a), b)
    f = np.asarray(fraction, dtype=float)[..., None]
    return quat_multiply(a, so3_exp(so3_log(delta) * f))


def interpolate_poses(
    time: ArrayLike, pos: ArrayLike, quat: ArrayLike, valid: ArrayLike, at: ArrayLike,
    max_gap: float = 0.1,
) -> tuple[Array, Array, Array]:
    """A pose trajectory at times ``at``: linear positions, slerp rotations, between the two
    valid samples around each time.

    ``(T,)`` sorted ``time``, ``(T, 3)`` ``pos``, ``(T, 4)`` ``quat``, ``(T,)`` ``valid``.
    A result is valid inside the valid samples' span where its two neighbours are at most
    ``max_gap`` seconds apart (a dropout is not bridged) or where it falls on a valid sample;
    invalid results are NaN.
    """
    ok = np.asarray(valid, dtype=bool)
    t, p, q = np.asarray(time, float)[ok], np.asarray(pos, float)[ok], np.asarray(quat, float)[ok]
    at = np.asarray(at, dtype=float)
    out_p = np.full((len(at), 3), np.nan)
    out_q = np.full((len(at), 4), np.nan)
    if len(t) < 2:
        hit = (len(t) == 1) & (np.abs(at - (t[0] if len(t) else 0.0)) < 1e-9)
        out_p[hit], out_q[hit] = p[0] if len(t) else 0, q[0] if len(t) else 0
        return out_p, out_q, hit
    hi = np.clip(np.searchsorted(t, at), 1, len(t) - 1)
    lo = hi - 1
    frac = np.clip((at - t[lo]) / (t[hi] - t[lo]), 0.0, 1.0)
    on_sample = (np.abs(at - t[lo]) < 1e-9) | (np.abs(at - t[hi]) < 1e-9)
    inside = (at >= t[0]) & (at <= t[-1]) & ((t[hi] - t[lo] <= max_gap) | on_sample)
    out_p[inside] = ((1 - frac)[:, None] * p[lo] + frac[:, None] * p[hi])[inside]
    out_q[inside] = quat_slerp(q[lo[inside]], q[hi[inside]], frac[inside])
    return out_p, out_q, inside


def angular_velocity(quat: ArrayLike, dt: float | ArrayLike, frame: str = "world") -> Array:
    r"""Angular velocity of a ``(T, ..., 4)`` orientation sequence by central differences.

    World frame: :math:`\omega_t = \log(q_{t+1} q_{t-1}^{-1}) / (t_{t+1} - t_{t-1})`;
    body frame: :math:`\log(q_{t-1}^{-1} q_{t+1})`. One-sided differences at the ends.
    ``dt`` is either a constant step (scalar) or the ``(T,)`` sample timestamps, for
    irregular sampling.
    """
    q = np.asarray(quat, dtype=float)
    if q.shape[0] < 2:
        return np.zeros((*q.shape[:-1], 3))
    dt_arr = np.asarray(dt, dtype=float)
    times = np.arange(q.shape[0]) * float(dt_arr) if dt_arr.ndim == 0 else dt_arr
    prev_idx = np.r_[0, np.arange(q.shape[0] - 2), q.shape[0] - 2]
    next_idx = np.r_[1, np.arange(2, q.shape[0]), q.shape[0] - 1]
    q_prev, q_next = q[prev_idx], q[next_idx]
    if frame == "world":
        delta = quat_multiply(q_next, quat_conjugate(q_prev))
    elif frame == "body":
        delta = quat_multiply(quat_conjugate(q_prev), q_next)
    else:
        raise ValueError(f"frame must be 'world' or 'body', not {frame!r}")
    span = (times[next_idx] - times[prev_idx]).reshape(-1, *([1] * (q.ndim - 1)))
    return so3_log(delta) / span


def pose_from_matrix(matrix: ArrayLike) -> tuple[Array, Array]:
    """Position and wxyz quaternion from ``(..., 3, 4)`` or ``(..., 4, 4)`` transforms."""
    m = np.asarray(matrix, dtype=float)
    if m.shape[-2:] not in ((3, 4), (4, 4)):
        raise ValueError(f"expected (..., 3, 4) or (..., 4, 4) matrices, got {m.shape}")
    return m[..., :3, 3].copy(), matrix_to_quat(m[..., :3, :3])


def pose_compose(
    pos_a: ArrayLike, quat_a: ArrayLike, pos_b: ArrayLike, quat_b: ArrayLike
) -> tuple[Array, Array]:
    r"""Composition :math:`T_a T_b`: ``b`` given in ``a``'s frame, returned in ``a``'s parent."""
    return (
        np.asarray(pos_a, dtype=float) + quat_rotate(quat_a, pos_b),
        quat_multiply(quat_a, quat_b),
    )


def quat_between(a: ArrayLike, b: ArrayLike) -> Array:
    r"""Shortest-arc rotation taking direction ``a`` to direction ``b`` (``(..., 3)``).

    :math:`q \propto (1 + \hat a \cdot \hat b,\; \hat a \times \hat b)`; for opposite
    directions, a half turn about an axis perpendicular to ``a``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    w = 1.0 + np.sum(a * b, axis=-1, keepdims=True)
    q = np.concatenate([w, np.cross(a, b)], axis=-1)
    opposite = w[..., 0] < 1e-9
    if np.any(opposite):
        helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        axis = np.cross(a, helper)
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        q = np.where(opposite[..., None], np.concatenate([np.zeros_like(w), axis], -1), q)
    return quat_normalize(q)


def heading(quat: ArrayLike) -> float:
    """Yaw of a frame: the angle of its x axis projected on the floor (of its y axis where x
    points straight up or down); ``atan2(R[1, 0], R[0, 0])``, the yaw of a ZYX roll-pitch-yaw
    decomposition."""
    x = quat_rotate(quat, [1.0, 0.0, 0.0])
    if np.hypot(x[0], x[1]) < 1e-6:
        y = quat_rotate(quat, [0.0, 1.0, 0.0])
        return float(np.arctan2(y[1], y[0]) - np.pi / 2)
    return float(np.arctan2(x[1], x[0]))


def with_heading(quat: ArrayLike, yaw: float) -> Array:
    """``quat`` turned about the world's z axis so that its heading is ``yaw``."""
    turn = quat_from_euler([0.0, 0.0, yaw - heading(quat)], "xyz")
    return quat_normalize(quat_multiply(turn, quat))


def quat_mean(quat: ArrayLike) -> Array:
    r"""Mean of unit quaternions, sign-free: the principal eigenvector of
    :math:`\sum_i q_i q_i^\top` (Markley et al.), with :math:`w \ge 0`."""
    q = np.asarray(quat, dtype=float).reshape(-1, 4)
    _, vectors = np.linalg.eigh(q.T @ q)
    mean = vectors[:, -1]
    return mean if mean[0] >= 0 else -mean
