from pathlib import Path

import numpy as np
import pytest

from humi.errors import ConventionError, HumiError, InputError
from humi.geometry import quat_identity
from humi.keypoints import KeypointTargets, pelvis_height_scale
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


def test_the_robot_convention_scales_only_the_pelvis_height():
    tg = make_targets()
    scaled = tg.in_robot_convention(0.8)
    pelvis = KEYPOINT_NAMES.index("pelvis")
    np.testing.assert_allclose(scaled.pos[:, pelvis, 2], 0.8 * tg.pos[:, pelvis, 2])
    changed = scaled.pos != tg.pos
    assert not changed[:, :, :2].any()
    assert not np.delete(changed, pelvis, axis=1).any()
    np.testing.assert_array_equal(scaled.quat, tg.quat)
    assert tg.pelvis_height_scale is None and scaled.pelvis_height_scale == 0.8


def test_converting_twice_is_an_error_and_the_convention_survives_resampling_and_files(tmp_path):
    scaled = make_targets(11, fps=10.0).in_robot_convention(0.8)
    with pytest.raises(ConventionError, match="already"):
        scaled.in_robot_convention(0.8)
    assert scaled.resampled(20.0).pelvis_height_scale == 0.8
    with pytest.raises(ConventionError):
        scaled.resampled(20.0).in_robot_convention(1.0)
    scaled.save(tmp_path / "k.npz")
    back = KeypointTargets.load(tmp_path / "k.npz")
    assert back.pelvis_height_scale == 0.8 and back.convention() == scaled.convention()
    with pytest.raises(ConventionError):
        back.in_robot_convention(0.8)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="positive"):
            make_targets().in_robot_convention(bad)
    with pytest.raises(InputError, match="not a keypoint convention"):
        KeypointTargets.scale_of({"frame": "robot"})


def test_the_pelvis_scale_is_computed_in_one_function_and_named_only_by_the_serialisers():
    """`pelvis_height_scale` as a string (a stored key) only where the calibration and the
    keypoint convention are written and read; the scale itself is computed only by
    humi.keypoints.pelvis_height_scale."""
    import ast

    import humi

    root = Path(humi.__file__).parent
    named, computed = set(), set()
    for path in root.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value == "pelvis_height_scale":
                named.add(path.relative_to(root).as_posix())
            if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div)
                    and "standing" in ast.unparse(node) and path.name != "keypoints.py"):
                computed.add(f"{path.relative_to(root).as_posix()}: {ast.unparse(node)}")
    assert named == {"keypoints.py", "capture/calibration.py"}
    assert computed == set()
    assert pelvis_height_scale(0.9, 0.72) == pytest.approx(0.8)
    with pytest.raises(InputError, match="standing pelvis height"):
        pelvis_height_scale(0.0)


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
