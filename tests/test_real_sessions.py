"""Sessions as real hardware records them: Unix tracker clocks around the real GoPro Max clip,
its metadata (serial, timecode, GPS time), cards with chapter files, gripper layouts, and the
one image preprocessing shared by processing and deployment."""

import json
import shutil
from datetime import UTC, datetime

import numpy as np
import pytest

from humi.capture.session import Session, SessionWriter
from humi.errors import HumiError
from humi.geometry import so3_exp
from humi.process.clock_prior import parse_utc_offset, video_start_prior
from humi.process.gopro_metadata import parse_chapter_name, read_gopro_metadata
from humi.process.sync import synchronize
from humi.process.telemetry import parse_gpsu, read_telemetry
from humi.synthetic.tracker_simulation import lengthen_gyro, simulate_tracker, surround_gyro
from tests.conftest import REPO, SHARED, require_shared, run_main, run_ok

MAX = SHARED / "data/gopro/max-heromode.mp4"
MOUNT = so3_exp([0.3, -1.2, 2.0])
GPS_START = datetime(2019, 11, 18, 23, 45, 14, tzinfo=UTC).timestamp()
"""The Max clip's GPSU in its first payload (shared/DESIGN.md section 7)."""
SAMPLE_VIDEO = REPO / "data/sample/session/videos/C3441325107001/GX010001.MP4"


@pytest.fixture(scope="module")
def real():
    path = require_shared(MAX)
    tel = read_telemetry(path)
    return path, tel, read_gopro_metadata(path)


def _recording_around(tel, before=95.0, after=40.0, lead_error=0.8, seed=3):
    """A tracker recording in Unix time that runs ``before`` s before the clip and ``after``
    s after it; the clip starts ``lead_error`` s after its GPS time. Returns the tracker
    stream and the true offset (Unix time of video time 0)."""
    t, w = tel.gyro.time, tel.gyro.data
    long_t, long_w, clip_start = surround_gyro(t - t[0], w, before, after, seed=seed)
    truth = GPS_START + lead_error
    tt, q, v = simulate_tracker(long_t, long_w, MOUNT, offset=truth - clip_start + t[0],
                                dropout=(truth + 3.0, 0.3), seed=seed)
    return (tt, q, v), truth


def test_the_max_clip_tells_its_serial_clocks_and_gps_time(real):
    _, tel, meta = real
    assert meta.serial == "C3353424500199" and meta.model == "GoPro Max"
    assert meta.timecode == "15:44:35:10" and meta.creation_time.startswith("2019-11-18T15:45")
    assert tel.gps_start_utc == pytest.approx(GPS_START, abs=1e-3)
    gps = video_start_prior(meta, tel.gps_start_utc)
    clock = video_start_prior(meta, None, "America/Los_Angeles")  # PST, UTC-8, in November
    assert gps.source == "gps" and clock.source == "timecode"
    assert gps.start - clock.start == pytest.approx(38.67, abs=0.05)  # 39 s apart: loose
    unknown = video_start_prior(meta, None)
    assert unknown.admits(clock.start) and unknown.tolerance > 13 * 3600


def test_offsets_at_epoch_scale_keep_their_precision(real):
    """The issue's case: a clip inside a longer Unix-time recording, found with no flag."""
    _, tel, meta = real
    (tt, q, v), truth = _recording_around(tel)
    prior = video_start_prior(meta, tel.gps_start_utc)
    result = synchronize(tel.gyro.time, tel.gyro.data, tt, q, v, prior=prior)
    assert abs(result.offset_s - truth) < 5e-4, (result.offset_s - truth) * 1e3
    assert result.reference_time > 1.5e9 and result.candidates[0].admitted
    # The same recording on a clock from zero gives the same answer to 0.1 ms.
    zero = synchronize(tel.gyro.time, tel.gyro.data, tt - GPS_START, q, v)
    assert abs((result.offset_s - GPS_START) - zero.offset_s) < 1e-4


def test_a_near_tie_is_refused_naming_both_unless_the_prior_decides(real):
    _, tel, meta = real
    t, w = tel.gyro.time - tel.gyro.time[0], tel.gyro.data
    rate = (len(t) - 1) / t[-1]
    filler = lengthen_gyro(t, w, 300.0, seed=9)[1]
    head = lengthen_gyro(t, w, 60.0, seed=10)[1]
    rates = np.concatenate([head, w, filler, w, head[:2000]])  # the clip's motion, twice
    long_t = np.arange(len(rates)) / rate
    first = len(head) / rate
    truth = GPS_START + 0.5
    tt, q, v = simulate_tracker(long_t, rates, MOUNT, offset=truth - first + tel.gyro.time[0],
                                seed=4)
    with pytest.raises(HumiError, match="two candidates are near-equal") as refused:
        synchronize(tel.gyro.time, tel.gyro.data, tt, q, v)
    assert "2019-11-18 23:45:14" in str(refused.value)  # both named: the true one...
    assert "2019-11-18 23:50:2" in str(refused.value)  # ...and the repeat 311 s later
    prior = video_start_prior(meta, tel.gps_start_utc)
    result = synchronize(tel.gyro.time, tel.gyro.data, tt, q, v, prior=prior)
    assert abs(result.offset_s - truth) < 1e-3
    assert [c.admitted for c in result.candidates[:2]].count(True) == 1


def test_cli_sync_finds_a_clip_in_a_unix_time_session(real, tmp_path):
    path, tel, _ = real
    (tt, q, v), truth = _recording_around(tel, seed=5)
    writer = SessionWriter(tmp_path / "session", source="test", roles=("right_gripper",))
    for i in range(len(tt)):
        writer.add("right_gripper", tt[i], np.zeros(3), np.nan_to_num(q[i]), bool(v[i]))
    writer.close()
    out = json.loads(run_ok("sync", "--video", path, "--trackers", tmp_path / "session",
                            "--role", "right_gripper", "--json"))
    assert abs(out["offset_s"] - truth) < 5e-4 and out["prior"]["source"] == "gps"


def _session_at(path, start, seconds=200.0):
    """A five-role session of standing trackers from ``start`` (Unix) for ``seconds``."""
    writer = SessionWriter(path, source="test")
    for t in np.arange(start, start + seconds, 0.5):
        writer.add_frame(float(t), np.zeros((5, 3)), np.tile([1.0, 0, 0, 0], (5, 1)),
                         np.ones(5, bool))
    writer.close()
    return path


def test_add_videos_from_a_card(real, tmp_path):
    path, _, _ = real
    card = tmp_path / "card" / "DCIM" / "100GOPRO"
    card.mkdir(parents=True)
    shutil.copy(path, card / "GX010042.MP4")
    session = _session_at(tmp_path / "session", GPS_START - 100.0)
    cmd = ["session", "add-videos", session, tmp_path / "card"]
    # No finger tags in this clip: its role cannot be found, and nobody guesses one.
    code, printed, _ = run_main(*cmd)
    assert code == 2 and "pass --role" in printed
    run_ok(*cmd, "--role", "right_gripper")
    (rec,) = Session.open(session).recordings
    assert rec.camera == "C3353424500199" and rec.role == "right_gripper"
    assert rec.chapters == ("C3353424500199/GX010042.MP4",)
    assert (session / "videos" / rec.chapters[0]).stat().st_size == path.stat().st_size
    # Added again: skipped, not duplicated.
    _, printed, _ = run_main(*cmd, "--role", "right_gripper")
    assert "already in the session" in printed and len(Session.open(session).recordings) == 1
    # Another day's session: the clip is skipped with the reason, kept for the report.
    other = _session_at(tmp_path / "other", GPS_START + 3 * 86400.0)
    code, printed, _ = run_main("session", "add-videos", other, tmp_path / "card", "--role",
                                "left_gripper")
    assert code == 2 and "outside the session's span" in printed
    meta = json.loads((other / "session.json").read_text())
    assert meta["recordings"] == [] and "outside" in meta["skipped_videos"][0]["reason"]


def test_a_recording_missing_a_chapter_is_skipped(real, tmp_path):
    from humi.process.add_videos import AddVideosConfig, add_videos

    path, _, _ = real
    card = tmp_path / "card"
    card.mkdir()
    for name in ("GX010007.MP4", "GX030007.MP4"):
        shutil.copy(path, card / name)
    session = _session_at(tmp_path / "session", GPS_START - 100.0)
    result = add_videos(session, [card], AddVideosConfig(role="left_gripper"))
    assert not result.added and len(result.skipped) == 2
    assert "chapters [1, 3]" in result.skipped[0]["reason"]


def test_chapter_names():
    assert parse_chapter_name("GX020013.MP4").recording == "0013"
    assert parse_chapter_name("GX020013.MP4").chapter == 2
    assert parse_chapter_name("GOPR0042.MP4").chapter == 1
    assert parse_chapter_name("GP010042.MP4").chapter == 2  # older cameras' second chapter
    assert parse_chapter_name("holiday.mp4") is None


def test_clock_parsing():
    assert parse_gpsu("191118234514.000") == GPS_START
    local = datetime(2026, 7, 1, 12, 0)
    assert parse_utc_offset("Europe/Zurich", local).total_seconds() == 7200  # summer time
    assert parse_utc_offset("-05:30", local).total_seconds() == -19800
    with pytest.raises(HumiError, match="IANA"):
        parse_utc_offset("Mars/Olympus", local)


def test_gripper_layouts_name_the_hands():
    from humi.process.gripper_identity import identify_gripper
    from humi.process.gripper_layout import GripperLayout, preset

    umi, openhlm = preset("umi"), preset("humi-openhlm")
    assert umi.finger_tags("left_gripper") == (0, 1)
    assert openhlm.finger_tags("right_gripper") == (0, 1)  # their gripper 0 is the right hand
    assert umi.gripper_of_tag(7) == 1 and umi.gripper_of_tag(8) is None
    # The sample's left camera sees gripper 0's tags: left under UMI, right under OpenHLM.
    assert identify_gripper(SAMPLE_VIDEO, umi).role == "left_gripper"
    assert identify_gripper(SAMPLE_VIDEO, openhlm).role == "right_gripper"
    with pytest.raises(HumiError, match="distinct"):
        GripperLayout("bad", {"left_gripper": 1, "right_gripper": 1})
    with pytest.raises(HumiError, match=r"unknown gripper layout 'nope'; use one of humi-openh"):
        preset("nope")


def test_processing_and_deployment_make_the_same_pixels(tmp_path):
    """One frame through humi process's thumbnail path and humi deploy's camera reader."""
    import av

    from humi.camera import PinholeRectifier, PinholeView, default_intrinsics
    from humi.deploy.cameras import prepare_frame
    from humi.process.gripper_width import GripperWidthConfig, Thumbnails, measure_gripper_widths

    thumbs = Thumbnails(np.array([5, 40]), tmp_path / "thumbs.npy", PinholeView())
    measure_gripper_widths(SAMPLE_VIDEO, config=GripperWidthConfig(workers=1),
                           thumbnails=thumbs)
    processed = np.load(tmp_path / "thumbs.npy")
    with av.open(str(SAMPLE_VIDEO)) as container:
        frames = [f.to_ndarray(format="bgr24") for _, f in zip(range(41),
                                                                container.decode(video=0),
                                                                strict=False)]
    rectify = PinholeRectifier(default_intrinsics())
    for row, index in enumerate((5, 40)):
        deployed = prepare_frame(rectify, frames[index])
        assert deployed.shape == (224, 224, 3)
        np.testing.assert_array_equal(processed[row], deployed)
    assert processed[0].std() > 5  # a picture, not a blank


def test_the_rectified_view_keeps_straight_lines_straight():
    """Points on a 3D line project through the fisheye, then rectify back onto a line."""
    import cv2

    from humi.camera import PinholeRectifier, PinholeView, default_intrinsics

    cam = default_intrinsics().scaled_to(1352, 1014)
    image = np.zeros((1014, 1352, 3), np.uint8)
    line = np.stack([np.linspace(-0.6, 0.6, 400), np.full(400, 0.35), np.ones(400)], 1)
    for x, y in cam.project(line).astype(int):
        cv2.circle(image, (int(x), int(y)), 6, (255, 255, 255), -1)
    out = PinholeRectifier(cam, PinholeView(224, 90.0))(image)
    ys, xs = np.nonzero(out[..., 0] > 128)
    fit = np.polyfit(xs, ys, 1)
    assert np.abs(np.polyval(fit, xs) - ys).max() < 3.0  # a straight row, not an arc
    assert abs(fit[0]) < 0.02
