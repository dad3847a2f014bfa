"""The synthetic sample session: consistent trackers, GPMF and finger tags, with ground truth,
laid out as real hardware lays it out (Unix tracker clock, GoPro cards, chapters, metadata)."""

import json

import numpy as np
import pytest

from humi.capture.mocap import BVHSource
from humi.capture.session import Session
from humi.capture.source import session_targets
from humi.geometry import quat_distance
from humi.process.clock_prior import video_start_prior
from humi.process.gopro_metadata import read_gopro_metadata
from humi.process.gripper_width import GripperWidthConfig, measure_gripper_widths
from humi.process.sync import synchronize
from humi.process.telemetry import join_chapters, read_telemetry
from humi.robot import KEYPOINT_NAMES
from humi.synthetic.sample_session import CAMERAS, GRIPPER_IDS, SampleConfig, build_sample_session
from tests.conftest import REPO

BVH = REPO / "data/sample/cmu_12_01_walk.bvh"


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    out = tmp_path_factory.mktemp("sample") / "session"
    # Episode 1's recordings in two chapters, so the small sample has them too.
    truth = build_sample_session(out, BVH, SampleConfig(episodes=1, seed=3, chapter_episode=1))
    return out, truth


def test_layout_and_ground_truth(sample):
    out, truth = sample
    session = Session.open(out)
    assert len(session.episodes) == 1 and session.episodes[0].accepted
    recordings = session.recordings
    assert {r.role for r in recordings} == set(GRIPPER_IDS)
    for r in recordings:
        assert r.camera == CAMERAS[r.role]["serial"] and "finger tags" in r.role_source
        assert r.chapters == (f"{r.camera}/GX010001.MP4", f"{r.camera}/GX020001.MP4")
    assert json.loads((out / "ground_truth.json").read_text())["recordings"] == truth[
        "recordings"]
    # The tracker clock is Unix time, and the recording runs before and after the clips.
    span = session.tracker_span
    assert span[0] == pytest.approx(SampleConfig().clock_start, abs=0.01)
    starts = [v["offset_s"] for v in truth["recordings"].values()]
    assert span[0] < min(starts) - 5.0
    with pytest.raises(Exception, match="exists"):
        build_sample_session(out, BVH)


def test_the_files_carry_gopro_metadata(sample):
    out, truth = sample
    for name, rec in truth["recordings"].items():
        path = out / "videos" / name.split("/")[0] / rec["chapters"][0]
        meta = read_gopro_metadata(path)
        camera = CAMERAS[rec["role"]]
        assert meta.serial == camera["serial"] and meta.timecode and meta.creation_time
        gps = read_telemetry(path).gps_start_utc
        assert (gps is not None) == camera["gps"]
        prior = video_start_prior(meta, gps, "+01:00")
        # The camera's idea of the start: within its clock error (or GPS's 0.4 s).
        error = 0.4 if camera["gps"] else camera["clock_error"]
        assert prior.start - rec["offset_s"] == pytest.approx(error, abs=0.05)


def test_recordings_sync_to_their_trackers_at_the_known_offsets(sample):
    out, truth = sample
    session = Session.open(out)
    for rec in session.recordings:
        tel, starts = join_chapters([read_telemetry(out / "videos" / c) for c in rec.chapters])
        assert len(starts) == 2 and starts[1] > 1.0
        stream = session.streams[rec.role]
        result = synchronize(tel.gyro.time, tel.gyro.data, stream.time, stream.quat,
                             stream.valid)
        assert abs(result.offset_s - truth["recordings"][rec.name]["offset_s"]) < 1e-3
        assert np.degrees(quat_distance(result.camera_to_tracker_quat,
                                        truth["camera_to_tracker"][rec.role])) < 1.0


def test_videos_show_finger_tags_of_the_known_width(sample):
    out, truth = sample
    closed = SampleConfig().closed_separation
    for rec in Session.open(out).recordings:
        config = GripperWidthConfig(gripper_id=GRIPPER_IDS[rec.role], workers=1)
        raw = np.concatenate([measure_gripper_widths(out / "videos" / c, config=config).width
                              for c in rec.chapters])
        err = np.abs(raw - closed - np.asarray(truth["recordings"][rec.name]["width"]))
        assert np.isfinite(raw).mean() > 0.98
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


def test_the_stored_calibration_is_what_humi_calibrate_computes(sample, tmp_path):
    """Made sample and bundled sample alike: `humi calibrate SESSION --mounts mounts.json` on
    a copy writes exactly the stored calibration; its standing window is the demonstrator's
    stance on the session's own Unix clock, and its offsets are the true ones (ground_truth)."""
    import shutil

    from tests.conftest import run_cli

    for source in (sample[0], REPO / "data" / "sample" / "session"):
        stored = Session.open(source).calibration
        copy = tmp_path / source.parent.name / "session"
        shutil.copytree(source, copy, ignore=shutil.ignore_patterns("videos"))
        proc = run_cli("calibrate", str(copy), "--mounts", str(copy / "mounts.json"))
        assert proc.returncode == 0, proc.stderr
        assert Session.open(copy).calibration == stored, source
        session = Session.open(source)
        t0 = session.streams["pelvis"].time[0]
        lo, hi = stored.standing_window
        assert t0 + 0.5 <= lo < hi <= t0 + SampleConfig().recording_lead / 2, (lo - t0, hi - t0)
        truth = json.loads((source / "ground_truth.json").read_text())
        for role, (p, q) in truth["tracker_to_keypoint"].items():
            got_p, got_q = stored.offsets[role]
            assert np.linalg.norm(np.subtract(got_p, p)) < 2e-3, role
            assert np.degrees(quat_distance(np.array(got_q), np.array(q))) < 0.5, role
        assert stored.standing_pelvis_height == pytest.approx(truth["standing_pelvis_height"],
                                                              abs=3e-3)
