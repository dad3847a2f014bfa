import numpy as np
import pytest

from humi.errors import HumiError
from humi.geometry import quat_identity
from humi.keypoints import KeypointTargets
from humi.robot import KEYPOINT_NAMES


def make_targets(n=10, fps=50.0):
    t = np.arange(n) / fps
    pos = np.random.default_rng(0).normal(size=(n, 5, 3))
    return KeypointTargets.create(t, pos, quat_identity((n, 5)))


def test_round_trip(tmp_path):
    tg = make_targets()
    tg.save(tmp_path / "k.npz")
    back = KeypointTargets.load(tmp_path / "k.npz")
    np.testing.assert_array_equal(back.pos, tg.pos)
    np.testing.assert_array_equal(back.quat, tg.quat)
    assert back.keypoints == KEYPOINT_NAMES


def test_pelvis_scaling_changes_only_pelvis_height():
    tg = make_targets()
    scaled = tg.with_pelvis_height_scaled(0.8, floor_height=0.1)
    pelvis = KEYPOINT_NAMES.index("pelvis")
    np.testing.assert_allclose(scaled.pos[:, pelvis, 2], 0.1 + 0.8 * (tg.pos[:, pelvis, 2] - 0.1))
    changed = scaled.pos != tg.pos
    assert not changed[:, :, :2].any()
    assert not np.delete(changed, pelvis, axis=1).any()
    np.testing.assert_array_equal(scaled.quat, tg.quat)


def test_resample_keeps_span_and_interpolates():
    tg = make_targets(11, fps=10.0)
    out = tg.resampled(20.0)
    assert out.num_frames == 21 and out.time[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(out.pos[1], 0.5 * (tg.pos[0] + tg.pos[1]))


def test_resample_propagates_invalid():
    tg = make_targets(5, fps=10.0)
    valid = tg.valid.copy()
    valid[2, 1] = False
    pos = tg.pos.copy()
    pos[2, 1] = np.nan
    tg = KeypointTargets.create(tg.time, pos, tg.quat, valid)
    out = tg.resampled(20.0)
    assert not out.valid[3:6, 1].any() and out.valid[:3, 1].all()


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.update(pos=d["pos"][:, :4]), "pos must have shape"),
        (lambda d: d.update(quat=d["quat"][..., :3]), "quat must have shape"),
        (lambda d: d["pos"].__setitem__((3, 2, 0), np.nan), "NaN"),
        (lambda d: d.update(time=d["time"][::-1].copy()), "strictly increasing"),
        (lambda d: d.update(keypoints=("a", "b", "c", "d", "e")), "keypoints must be"),
    ],
)
def test_bad_targets_are_rejected(mutate, message):
    d = {
        "time": np.arange(5) / 50.0,
        "pos": np.zeros((5, 5, 3)),
        "quat": quat_identity((5, 5)),
        "keypoints": KEYPOINT_NAMES,
    }
    mutate(d)
    with pytest.raises(HumiError, match=message):
        KeypointTargets.create(d["time"], d["pos"], d["quat"], keypoints=d["keypoints"])


def test_corrupt_and_incomplete_files(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(HumiError, match="not a readable"):
        KeypointTargets.load(bad)
    partial = tmp_path / "partial.npz"
    np.savez(partial, time=np.arange(3.0))
    with pytest.raises(HumiError, match="lacks"):
        KeypointTargets.load(partial)
    with pytest.raises(HumiError, match="no such file"):
        KeypointTargets.load(tmp_path / "missing.npz")
