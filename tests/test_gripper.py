"""Gripper width from rendered finger-tag videos with known widths."""

import subprocess
import sys

import numpy as np
import pytest

from humi.bundled import umi_file
from humi.camera import ArucoConfig, FisheyeIntrinsics
from humi.errors import HumiError
from humi.process.gripper_width import (
    GripperCalibration,
    GripperWidthConfig,
    calibrate_gripper,
    measure_gripper_widths,
)
from humi.synthetic.render import render_gripper_video

N = 120
FPS = 30.0
LONG_OCCLUSION = slice(60, 75)  # 0.5 s: must stay invalid
SHORT_OCCLUSION = slice(90, 92)  # 67 ms: interpolated and flagged
DISTRACTOR = slice(10, 30)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    t = np.arange(N) / FPS
    widths = 0.03 + 0.025 * (1 - np.cos(2 * np.pi * t / 2.5))  # 30 to 80 mm
    occluded = np.zeros(N, bool)
    occluded[LONG_OCCLUSION] = True
    occluded[SHORT_OCCLUSION] = True
    distractor = np.zeros(N, bool)
    distractor[DISTRACTOR] = True
    path = tmp_path_factory.mktemp("grip") / "gripper0.mp4"
    truth = render_gripper_video(path, widths, fps=FPS, resolution=(672, 504),
                                 occluded=occluded, distractor=distractor, seed=3)
    return path, truth


@pytest.fixture(scope="module")
def measured(rendered):
    return measure_gripper_widths(rendered[0], config=GripperWidthConfig(workers=2))


def test_accuracy_on_unoccluded_frames(rendered, measured):
    _, truth = rendered
    seen = ~truth["occluded"]
    assert measured.valid[seen].mean() >= 0.98
    err = np.abs(measured.width[seen] - truth["width"][seen])
    err = err[np.isfinite(err)]
    assert np.median(err) <= 1e-3
    assert np.percentile(err, 95) <= 3e-3
    np.testing.assert_allclose(measured.time, truth["time"], atol=1e-6)


def test_occlusions_long_invalid_short_interpolated(measured):
    assert not measured.valid[LONG_OCCLUSION].any()
    assert np.isnan(measured.width[LONG_OCCLUSION]).all()
    assert measured.interpolated[SHORT_OCCLUSION].all()
    assert measured.valid[SHORT_OCCLUSION].all()
    assert not measured.interpolated[~np.isin(np.arange(N), np.r_[SHORT_OCCLUSION])].any()


def test_reflection_outside_the_depth_gate_is_ignored(rendered, measured):
    _, truth = rendered
    err = np.abs(measured.width[DISTRACTOR] - truth["width"][DISTRACTOR])
    assert measured.valid[DISTRACTOR].all() and err.max() < 3e-3
    assert (measured.tags_seen[DISTRACTOR] == 2).mean() >= 0.9


def test_roi_and_full_frame_agree(rendered, measured):
    full = measure_gripper_widths(rendered[0], config=GripperWidthConfig(use_roi=False,
                                                                         workers=1))
    both = measured.valid & full.valid
    assert both.mean() > 0.8
    np.testing.assert_allclose(measured.raw_width[both], full.raw_width[both], atol=1e-4)


def test_calibration_maps_travel_onto_the_physical_range(rendered, measured):
    calibration = calibrate_gripper(measured, gripper_id=0)
    assert calibration.closed_raw == pytest.approx(0.03, abs=2e-3)
    assert calibration.open_raw == pytest.approx(0.08, abs=2e-3)
    widths = calibration.apply(measured.raw_width[np.isfinite(measured.raw_width)])
    assert widths.min() >= 0.0 and widths.max() <= calibration.open_raw - calibration.closed_raw
    physical = GripperCalibration(0, 0.03, 0.08, 0.0, 0.085)
    assert physical.apply(np.array([0.03, 0.055, 0.08, 0.09])) == pytest.approx(
        [0.0, 0.0425, 0.085, 0.085])


def test_calibration_round_trip(tmp_path):
    c = GripperCalibration(1, 0.031, 0.079, 0.0, 0.088)
    c.save(tmp_path / "c.json")
    assert GripperCalibration.load(tmp_path / "c.json") == c


def test_video_without_tags_gives_all_invalid_and_a_message(tmp_path):
    """No frame shows the gripper's tags: the measurement is all invalid with the reason
    (humi process rejects such a recording with it), and ``humi gripper-width`` ends with
    that reason as an error and writes nothing (a 0%-valid widths file helps nobody)."""
    from humi.process.gripper_width import measure_gripper_widths
    from tests.test_telemetry import write_video_without_telemetry

    video = write_video_without_telemetry(tmp_path / "plain.mp4")
    widths = measure_gripper_widths(video)
    assert not widths.valid.any() and len(widths.valid) == 10
    assert "no finger tag of gripper 0" in widths.messages[0]
    out = tmp_path / "w.npz"
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "gripper-width", str(video),
                           "--out", str(out), "--json"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "humi: error:" in proc.stderr and "no finger tag of gripper 0" in proc.stderr
    assert not out.exists() and proc.stdout == ""


def test_umi_files_and_scaling():
    intr = FisheyeIntrinsics.from_umi_json(umi_file("gopro_intrinsics_2_7k.json"))
    assert (intr.width, intr.height) == (2704, 2028)
    assert intr.K[0, 0] == pytest.approx(796.85, abs=0.01)
    half = intr.scaled_to(1352, 1014)
    assert half.K[0, 0] == pytest.approx(intr.K[0, 0] / 2)
    assert half.K[1, 2] == pytest.approx(intr.K[1, 2] / 2)
    point = np.array([[0.02, 0.03, 0.072]])
    np.testing.assert_allclose(half.project(point), intr.project(point) / 2, atol=1e-6)
    np.testing.assert_allclose(intr.undistort(intr.project(point)), point[:, :2] / 0.072,
                               atol=1e-9)
    with pytest.raises(HumiError, match="aspect ratio"):
        intr.scaled_to(1920, 1080)
    aruco = ArucoConfig.from_umi_yaml(umi_file("aruco_config.yaml"))
    assert aruco.dictionary == "DICT_4X4_50"
    assert aruco.size(0) == aruco.size(7) == 0.016 and aruco.size(99) == 0.16


def test_full_resolution_tags_are_found_on_a_reduced_copy(tmp_path):
    """At 2.7K the tags are ~180 px: detection runs on a reduced copy of the tracked region,
    corners refined at full resolution, with the same sub-millimetre error."""
    import av

    from humi.process.gripper_width import FingerTagMeter, _luma

    t = np.arange(16) / 60.0
    widths = 0.03 + 0.02 * (1 - np.cos(2 * np.pi * t / 0.5))
    path = tmp_path / "gx.mp4"
    truth = render_gripper_video(path, widths, fps=60.0, resolution=(2704, 2028), seed=5,
                                 crf=20, texture_noise=3.0)
    cam = FisheyeIntrinsics.from_umi_json(umi_file("gopro_intrinsics_2_7k.json"))
    meter = FingerTagMeter(cam, ArucoConfig.from_umi_yaml(umi_file("aruco_config.yaml")),
                           GripperWidthConfig())
    with av.open(str(path)) as container:
        raw = np.array([meter.measure(_luma(f))[0] for f in container.decode(video=0)])
    assert meter.tag_pixels > 2 * GripperWidthConfig().detect_tag_pixels  # reduced path taken
    assert np.isfinite(raw).all()
    assert np.median(np.abs(raw - truth["width"])) < 5e-4


def test_segments_start_at_key_frames():
    from humi.process.gripper_width import segment_bounds

    keys = np.array([0, 22, 52, 69, 99, 129, 159, 189, 219])
    assert segment_bounds(240, 2, keys).tolist() == [0, 129, 240]
    assert segment_bounds(240, 3, keys).tolist() == [0, 69, 159, 240]
    assert segment_bounds(240, 4, np.array([0])).tolist() == [0, 240]  # one GOP: one segment
