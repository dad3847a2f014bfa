"""The synthetic sample session: consistent trackers, GPMF and finger tags, with ground truth."""

import json

import numpy as np
import pytest

from humi.capture.mocap import BVHSource
from humi.capture.session import Session
from humi.capture.sources import session_targets
from humi.geometry import quat_distance
from humi.process.gripper import GripperWidthConfig, measure_gripper_widths
from humi.process.sample import GRIPPER_IDS, SampleConfig, build_sample_session
from humi.process.sync import synchronize
from humi.process.telemetry import read_telemetry
from humi.robot import KEYPOINT_NAMES
from tests.conftest import REPO

BVH = REPO / "data/sample/cmu_12_01_walk.bvh"


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    out = tmp_path_factory.mktemp("sample") / "session"
    truth = build_sample_session(out, BVH, SampleConfig(episodes=1, seed=3))
    return out, truth


def test_layout_and_ground_truth(sample):
    out, truth = sample
    session = Session.open(out)
    assert len(session.episodes) == 1 and session.episodes[0].accepted
    assert set(session.meta["videos"].values()) == set(GRIPPER_IDS)
    assert json.loads((out / "ground_truth.json").read_text())["videos"] == truth["videos"]
    with pytest.raises(Exception, match="exists"):
        build_sample_session(out, BVH)


def test_videos_sync_to_their_trackers_at_the_known_offsets(sample):
    out, truth = sample
    session = Session.open(out)
    for name, role in session.meta["videos"].items():
        tel = read_telemetry(out / "videos" / name)
        stream = session.streams[role]
        result = synchronize(tel.gyro.time, tel.gyro.data, stream.time, stream.quat,
                             stream.valid)
        assert abs(result.offset_s - truth["videos"][name]["offset_s"]) < 1e-3
        assert np.degrees(quat_distance(result.camera_to_tracker_quat,
                                        truth["camera_to_tracker"][role])) < 1.0


def test_videos_show_finger_tags_of_the_known_width(sample):
    out, truth = sample
    for name, role in Session.open(out).meta["videos"].items():
        config = GripperWidthConfig(gripper_id=GRIPPER_IDS[role], workers=1)
        widths = measure_gripper_widths(out / "videos" / name, config=config)
        err = np.abs(widths.width - np.asarray(truth["videos"][name]["width"]))
        assert widths.valid.mean() > 0.98
        assert np.nanmedian(err) < 2e-3


def test_calibrated_trackers_give_back_the_mocap_keypoints(sample):
    out, _ = sample
    session = Session.open(out)
    episode = session.episodes[0]
    times = np.linspace(episode.start, episode.stop, 50)
    targets = session_targets(session, times)
    clip = BVHSource(BVH).targets()
    # Inside the first pass the body follows the clip, started at the pass start.
    start = episode.start - SampleConfig().mark_inset
    idx = np.clip(np.searchsorted(clip.time, clip.time[0] + times - start), 0,
                  clip.num_frames - 1)
    for k, role in enumerate(KEYPOINT_NAMES):
        err = np.linalg.norm(targets.pos[:, k] - clip.pos[idx, k], axis=1)
        assert np.median(err) < 0.01, role  # nearest clip frame at 120 Hz, 0.5 mm noise
