"""The synthetic sample session: real GPMF gyro in rendered videos, consistent trackers."""

import json

import numpy as np
import pytest

from humi.capture.session import Session
from humi.geometry import quat_distance
from humi.process.gripper import GripperWidthConfig, measure_gripper_widths
from humi.process.sample import GRIPPER_IDS, VIDEO_ROLES, build_sample_session
from humi.process.sync import synchronize
from humi.process.telemetry import read_telemetry
from tests.conftest import REPO, SHARED, require_shared


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    gopro = require_shared(SHARED / "data/gopro/max-heromode.mp4")
    out = tmp_path_factory.mktemp("sample") / "session"
    truth = build_sample_session(out, gopro, REPO / "data/sample/cmu_12_01_walk.bvh")
    return out, truth


def test_videos_carry_real_telemetry_and_sync_to_their_trackers(sample):
    out, truth = sample
    session = Session.open(out)
    assert session.meta["videos"] == VIDEO_ROLES
    assert json.loads((out / "ground_truth.json").read_text())["offset_s"] == truth["offset_s"]
    for name, role in VIDEO_ROLES.items():
        tel = read_telemetry(out / "videos" / name)
        assert len(tel.gyro.time) == 2082 and len(tel.frame_times) == 315
        stream = session.streams[role]
        result = synchronize(tel.gyro.time, tel.gyro.data, stream.time, stream.quat,
                             stream.valid)
        assert abs(result.offset_s - truth["offset_s"][role]) < 1e-3
        assert np.degrees(quat_distance(result.camera_to_tracker_quat,
                                        truth["mount_wxyz"][role])) < 1.0


def test_videos_show_finger_tags_of_the_known_width(sample):
    out, truth = sample
    for name, role in VIDEO_ROLES.items():
        config = GripperWidthConfig(gripper_id=GRIPPER_IDS[role], workers=1)
        widths = measure_gripper_widths(out / "videos" / name, config=config)
        err = np.abs(widths.width - np.asarray(truth["width"][role]))
        assert widths.valid.mean() > 0.98
        assert np.nanmedian(err) < 2e-3
