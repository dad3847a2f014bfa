"""High-level zarr dataset round trip and windows; the motion library."""

import numpy as np
import pytest

from humi.datasets import (
    HighLevelDataset,
    HighLevelDatasetWriter,
    MotionLibrary,
    Window,
    motion_from_qpos,
)
from humi.errors import HumiError
from humi.geometry import quat_identity
from humi.robot.random_motion import random_robot_motion


def episode(t, seed):
    rng = np.random.default_rng(seed)
    return dict(
        timestamp=np.arange(t) / 20.0 + seed,
        images={c: rng.integers(0, 255, (t, 224, 224, 3), dtype=np.uint8)
                for c in ("camera0", "camera1")},
        keypoint_pos=rng.normal(size=(t, 5, 3)),
        keypoint_quat=np.broadcast_to(quat_identity(), (t, 5, 4)).copy(),
        gripper_widths=rng.uniform(0, 0.08, (t, 2)),
        joint_pos=rng.normal(size=(t, 29)),
    )


@pytest.fixture
def dataset_path(tmp_path, robot):
    path = tmp_path / "hl.zarr"
    writer = HighLevelDatasetWriter(path, robot.joint_names)
    episodes = [episode(30, 1), episode(12, 2)]
    for i, e in enumerate(episodes):
        writer.add_episode(**e, source=f"session/{i}")
    return path, episodes


def test_round_trip_and_episode_ends(dataset_path):
    path, episodes = dataset_path
    ds = HighLevelDataset(path)
    assert ds.num_episodes == 2 and len(ds) == 42
    np.testing.assert_array_equal(ds.episode_ends, [30, 42])
    np.testing.assert_array_equal(ds.episode(1, "camera1_rgb"), episodes[1]["images"]["camera1"])
    np.testing.assert_allclose(ds.episode(0, "left_foot_pos"), episodes[0]["keypoint_pos"][:, 3])
    np.testing.assert_allclose(ds.episode(1, "right_gripper_width")[:, 0],
                               episodes[1]["gripper_widths"][:, 1], rtol=1e-6)
    assert ds.group.attrs["sources"] == ["session/0", "session/1"]
    assert ds.fps == 20.0


def test_windows_are_clamped_to_their_episode(dataset_path):
    path, episodes = dataset_path
    ds = HighLevelDataset(path, windows={"joint_pos": Window(-2, 3),
                                         "pelvis_pos": Window(0, 49)})
    first = ds[0]  # step 0 of episode 0: history padded with step 0
    jp = episodes[0]["joint_pos"].astype(np.float32)
    np.testing.assert_allclose(first["joint_pos"], jp[[0, 0, 0]])
    last_of_first = ds[29]
    pelvis = episodes[0]["keypoint_pos"][:, 0]
    assert last_of_first["pelvis_pos"].shape == (49, 3)
    np.testing.assert_allclose(last_of_first["pelvis_pos"], np.repeat(pelvis[29:30], 49, 0))
    second = ds[30]  # the second episode never sees the first one's steps
    np.testing.assert_allclose(second["joint_pos"],
                               episodes[1]["joint_pos"].astype(np.float32)[[0, 0, 0]])


def test_images_read_whole_or_per_window_give_the_same_windows(dataset_path):
    """A dataset within the budget is read into memory at its first window; one beyond it
    is read per window; the windows are the same."""
    path, episodes = dataset_path
    whole, per_window = HighLevelDataset(path), HighLevelDataset(path, whole_read_bytes=0)
    for i in (0, 17, 29, 30, 41):
        a, b = whole[i], per_window[i]
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert isinstance(whole._arrays["camera0_rgb"], np.ndarray)
    assert not isinstance(per_window._arrays["camera0_rgb"], np.ndarray)
    np.testing.assert_array_equal(whole[41]["camera1_rgb"][0], episodes[1]["images"]["camera1"][11])


def test_bad_episodes_and_paths(tmp_path, robot):
    writer = HighLevelDatasetWriter(tmp_path / "x.zarr", robot.joint_names)
    bad = episode(5, 0)
    bad["joint_pos"] = bad["joint_pos"][:, :10]
    with pytest.raises(HumiError, match="joint_pos must have shape"):
        writer.add_episode(**bad)
    with pytest.raises(HumiError, match="exists"):
        HighLevelDatasetWriter(tmp_path / "x.zarr", robot.joint_names)
    with pytest.raises(HumiError, match="no such dataset"):
        HighLevelDataset(tmp_path / "missing.zarr")


def test_motion_library(tmp_path, robot):
    for seed in range(3):
        _, qpos = random_robot_motion(robot, seconds=1.0 + seed, fps=50.0, seed=seed)
        motion_from_qpos(robot, qpos, 50.0).save(tmp_path / f"m{seed}.npz")
    lib = MotionLibrary(tmp_path)
    assert len(lib) == 3 and lib.fps == 50.0
    np.testing.assert_allclose(lib.durations, [1.0, 2.0, 3.0])
    k, start = lib.sample(np.random.default_rng(0))
    assert 0 <= k < 3 and 0 <= start <= lib.durations[k]
    with pytest.raises(HumiError, match="no motion files"):
        MotionLibrary(tmp_path / "empty")
