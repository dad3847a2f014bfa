import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from humi import geometry as g


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def random_quats(rng, n):
    return g.xyzw_to_wxyz(Rotation.random(n, random_state=rng.integers(1 << 31)).as_quat())


def test_xyzw_round_trip(rng):
    q = random_quats(rng, 10)
    np.testing.assert_allclose(g.xyzw_to_wxyz(g.wxyz_to_xyzw(q)), q)


def test_multiply_matches_matrices(rng):
    a, b = random_quats(rng, 20), random_quats(rng, 20)
    ab = g.quat_to_matrix(g.quat_multiply(a, b))
    np.testing.assert_allclose(ab, g.quat_to_matrix(a) @ g.quat_to_matrix(b), atol=1e-12)


def test_rotate_matches_matrix(rng):
    q = random_quats(rng, 20)
    v = rng.normal(size=(20, 3))
    np.testing.assert_allclose(
        g.quat_rotate(q, v), np.einsum("nij,nj->ni", g.quat_to_matrix(q), v), atol=1e-12
    )


def test_matrix_round_trip_and_positive_scalar(rng):
    q = random_quats(rng, 20)
    back = g.matrix_to_quat(g.quat_to_matrix(q))
    assert np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(g.quat_distance(q, back), 0.0, atol=1e-7)


def test_euler_intrinsic_zyx_is_rz_ry_rx():
    angles = np.array([30.0, -20.0, 50.0])
    q = g.quat_from_euler(angles, "ZYX", degrees=True)
    a, b, c = np.radians(angles)
    rz = g.quat_to_matrix(g.so3_exp([0, 0, a]))
    ry = g.quat_to_matrix(g.so3_exp([0, b, 0]))
    rx = g.quat_to_matrix(g.so3_exp([c, 0, 0]))
    np.testing.assert_allclose(g.quat_to_matrix(q), rz @ ry @ rx, atol=1e-12)


def test_log_exp_and_angle(rng):
    w = rng.normal(size=(10, 3))
    w *= (np.pi * 0.9 / np.linalg.norm(w, axis=1))[:, None] * rng.uniform(0, 1, (10, 1))
    q = g.so3_exp(w)
    np.testing.assert_allclose(g.so3_log(q), w, atol=1e-10)
    np.testing.assert_allclose(g.quat_angle(q), np.linalg.norm(w, axis=1), atol=1e-10)


def test_continuity_flips_signs(rng):
    q = g.quat_slerp(g.quat_identity((50,)), g.so3_exp([0, 0, 3.0]), np.linspace(0, 1, 50))
    flipped = q * np.where(rng.uniform(size=(50, 1)) < 0.5, -1.0, 1.0)
    fixed = g.quat_make_continuous(flipped)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=1) > 0)
    np.testing.assert_allclose(g.quat_distance(fixed, q), 0.0, atol=1e-7)


def test_slerp_endpoints_and_midpoint():
    a = g.quat_identity()
    b = g.so3_exp([0.0, 0.0, 1.0])
    np.testing.assert_allclose(g.quat_slerp(a, b, 0.0), a, atol=1e-12)
    np.testing.assert_allclose(g.quat_distance(g.quat_slerp(a, b, 1.0), b), 0, atol=1e-7)
    np.testing.assert_allclose(g.so3_log(g.quat_slerp(a, b, 0.5)), [0, 0, 0.5], atol=1e-12)


@pytest.mark.parametrize("frame", ["world", "body"])
def test_angular_velocity_of_constant_rotation(frame):
    omega = np.array([0.3, -0.5, 1.2])
    t = np.linspace(0.0, 2.0, 101)
    start = g.so3_exp([0.4, 0.1, -0.2])
    rot = g.so3_exp(omega[None] * t[:, None])
    # Spin about a world axis: q(t) = exp(w t) q0, so the body rate is R0^T w.
    q = g.quat_multiply(rot, start)
    expected = omega if frame == "world" else g.quat_rotate(g.quat_conjugate(start), omega)
    np.testing.assert_allclose(
        g.angular_velocity(q, t, frame), np.broadcast_to(expected, (101, 3)), atol=1e-6
    )
    np.testing.assert_allclose(g.angular_velocity(q, t[1] - t[0], frame)[50], expected, atol=1e-6)


def test_quat_between(rng):
    a = rng.normal(size=(10, 3))
    b = rng.normal(size=(10, 3))
    q = g.quat_between(a, b)
    rotated = g.quat_rotate(q, a / np.linalg.norm(a, axis=1, keepdims=True))
    np.testing.assert_allclose(rotated, b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-10)
    opposite = g.quat_between([1.0, 0, 0], [-1.0, 0, 0])
    np.testing.assert_allclose(g.quat_rotate(opposite, [1.0, 0, 0]), [-1, 0, 0], atol=1e-12)


def _matrix(p, q):
    m = np.zeros((*np.shape(p)[:-1], 4, 4))
    m[..., :3, :3], m[..., :3, 3], m[..., 3, 3] = g.quat_to_matrix(q), p, 1.0
    return m


def test_pose_matrices(rng):
    q = random_quats(rng, 5)
    p = rng.normal(size=(5, 3))
    m = _matrix(p, q)
    p2, q2 = g.pose_from_matrix(m[:, :3, :])
    np.testing.assert_allclose(p2, p)
    np.testing.assert_allclose(g.quat_distance(q, q2), 0, atol=1e-7)
    with pytest.raises(ValueError):
        g.pose_from_matrix(np.eye(3))
    pc, qc = g.pose_compose(p[0], q[0], p[1], q[1])
    np.testing.assert_allclose(_matrix(pc, qc), m[0] @ m[1], atol=1e-12)


def test_zero_quaternion_rejected():
    with pytest.raises(ValueError):
        g.quat_normalize([0.0, 0.0, 0.0, 0.0])
