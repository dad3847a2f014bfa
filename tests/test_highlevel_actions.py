"""The high-level action representation: exact round trips and chunk continuity."""

import numpy as np
import pytest

from humi.geometry import quat_distance, quat_normalize
from humi.highlevel.actions import (
    ActionConfig,
    Chunk,
    ChunkReference,
    chunk_times,
    decode_chunk,
    encode_chunk,
    matrix_to_rot6d,
    rot6d_to_matrix,
)
from humi.highlevel.samples import MIN_SCALE, Normalizer


def random_poses(rng, shape):
    return rng.normal(size=(*shape, 3)), quat_normalize(rng.normal(size=(*shape, 4)))


def test_rot6d_round_trip_and_gram_schmidt():
    from humi.geometry import quat_to_matrix

    rng = np.random.default_rng(0)
    r = quat_to_matrix(quat_normalize(rng.normal(size=(100, 4))))
    assert np.abs(rot6d_to_matrix(matrix_to_rot6d(r)) - r).max() < 1e-12
    noisy = rot6d_to_matrix(matrix_to_rot6d(r) + 0.01 * rng.normal(size=(100, 6)))
    assert np.allclose(noisy @ np.swapaxes(noisy, -1, -2), np.eye(3), atol=1e-12)


def test_absolute_relative_absolute_is_exact():
    rng = np.random.default_rng(1)
    pos, quat = random_poses(rng, (48, 3))
    ref_pos, ref_quat = random_poses(rng, (3,))
    widths = rng.uniform(0, 0.1, (48, 2))
    actions = encode_chunk(pos, quat, widths, ref_pos, ref_quat)
    assert actions.shape == (48, ActionConfig().dim) == (48, 29)
    p, q, w = decode_chunk(actions, ref_pos, ref_quat)
    assert np.abs(p - pos).max() < 1e-12
    assert quat_distance(q, quat).max() < 1e-7  # the float64 arccos floor
    assert np.array_equal(w, widths)
    # The reference itself is the identity: zero position, the identity's 6-D rotation.
    first = encode_chunk(ref_pos[None], ref_quat[None], widths[:1], ref_pos, ref_quat)[0]
    assert np.allclose(first[:3], 0) and np.allclose(first[3:9], [1, 0, 0, 0, 1, 0])


def test_blind_keypoints_flagged():
    assert list(ActionConfig().blind) == [True, False, False]
    assert ActionConfig(keypoints=("left_gripper", "right_gripper")).dim == 20
    with pytest.raises(Exception, match="unknown keypoints"):
        ActionConfig(keypoints=("head",))


def test_normalizer_maps_to_unit_range_and_constants_to_themselves():
    rng = np.random.default_rng(2)
    data = rng.normal(size=(500, 48, 29)) * 3 + 1
    data[..., 5] = 0.7  # a dimension that never varies
    norm = Normalizer.fit(data)
    x = norm.normalize(data)
    varying = np.arange(29) != 5
    assert np.allclose(x[..., varying].min(axis=(0, 1)), -1)
    assert np.allclose(x[..., varying].max(axis=(0, 1)), 1)
    assert np.allclose(x[..., 5], 0) and norm.scale[5] == MIN_SCALE
    assert np.allclose(norm.unnormalize(np.ones(29))[5], 0.7 + MIN_SCALE)
    assert np.allclose(norm.unnormalize(x), data)
    assert np.allclose(Normalizer.from_state(norm.state()).normalize(data), x)


def _run_toss(mode: str, lag: float = 0.1, speed: float = 1.0):
    """A constant-speed throw along x, executed with a tracking lag, chunk every 0.2 s.

    The "policy" is an oracle: the demonstration's relative chunk (the motion is the same
    wherever it starts). Returns the scheduled target x at 100 Hz and the boundary times.
    """
    config = ActionConfig(keypoints=("left_gripper",), horizon=48)
    quat = np.array([[1.0, 0, 0, 0]])
    rel = np.zeros((48, 1, 3))
    rel[:, 0, 0] = speed * np.arange(1, 49) / config.fps
    actions = encode_chunk(rel, np.repeat(quat[None], 48, 0), np.zeros((48, 2)),
                           np.zeros((1, 3)), quat)
    reference = ChunkReference(mode)
    schedule: list[tuple[float, Chunk]] = []  # (start, chunk), the latest one rules

    def target(t):
        return [c for s, c in schedule if s <= t + 1e-9][-1].at(t)[0][0, 0, 0]

    boundaries = np.arange(0.0, 2.0, 0.2)
    for t0 in boundaries:
        executed = np.array([[target(t0 - lag) if schedule else 0.0, 0.0, 0.0]])
        ref_pos, ref_quat = reference.reference(t0, executed, quat)
        pos, q, w = decode_chunk(actions, ref_pos, ref_quat)
        chunk = Chunk(chunk_times(t0, config), config.keypoints, pos, q, w, ref_pos, ref_quat,
                      start=t0)
        reference.update(chunk)
        schedule.append((t0, chunk))
    grid = np.arange(0.0, 1.99, 0.01)
    return grid, np.array([target(t) for t in grid]), boundaries


def test_chunks_referenced_to_the_target_join_smoothly():
    _, x, _ = _run_toss("target")
    steps = np.diff(x)
    assert steps.min() > 0  # never goes backwards
    assert np.abs(steps - 0.01).max() < 1e-9  # the demonstrated speed throughout


def test_chunks_referenced_to_the_executed_pose_reverse():
    grid, x, boundaries = _run_toss("executed")
    steps = np.diff(x)
    back = grid[1:][steps < 0]
    # Every boundary after the first jumps back by about speed x lag = 0.1 m.
    assert len(back) == len(boundaries) - 1
    assert np.allclose(steps[steps < 0], -0.1 + 0.01, atol=0.011)
