"""GoPro GPMF telemetry on the real files in ../shared/data/gopro, and bad inputs."""

from pathlib import Path

import numpy as np
import pytest

from humi.errors import HumiError
from humi.process.telemetry import Telemetry, read_telemetry, to_camera_frame
from tests.conftest import SHARED, require_shared

GOPRO = SHARED / "data" / "gopro"


@pytest.fixture(scope="module")
def gopro_dir() -> Path:
    return require_shared(GOPRO)


def test_mp4_gyro_on_the_video_clock(gopro_dir):
    tel = read_telemetry(gopro_dir / "max-heromode.mp4")
    g = tel.gyro
    assert len(g.time) == 2082
    assert g.rate == pytest.approx(197.5, abs=0.5)
    assert np.all(np.diff(g.time) > 0)
    assert abs(g.time[0]) < 0.05  # starts with the video
    assert tel.frame_times is not None and len(tel.frame_times) == 315
    assert tel.duration == pytest.approx(10.51, abs=0.02)
    assert g.time[-1] == pytest.approx(tel.duration, abs=0.1)
    assert tel.accl is not None and len(tel.accl.time) > 1000
    assert np.linalg.norm(tel.accl.data.mean(axis=0)) == pytest.approx(9.8, abs=0.3)
    assert tel.warnings == ()


@pytest.mark.parametrize("name, rate", [("hero5.raw", 399), ("hero6.raw", 204),
                                        ("hero6+ble.raw", 198), ("Fusion.raw", 3300)])
def test_raw_payloads_parse(gopro_dir, name, rate):
    tel = read_telemetry(gopro_dir / name)
    assert len(tel.gyro.time) == rate and tel.gyro.rate == rate
    assert np.all(np.diff(tel.gyro.time) > 0)
    assert tel.frame_times is None and tel.warnings


def test_both_hero6_conventions_agree_on_gravity(gopro_dir):
    """HERO6 files carry the axis order once as a stream name, once as ORIN: the mapping into
    humi's frame must put gravity (a level camera) on the same axis."""
    named = read_telemetry(gopro_dir / "hero6.raw").accl.data.mean(axis=0)
    orin = read_telemetry(gopro_dir / "hero6+ble.raw").accl.data.mean(axis=0)
    assert np.argmax(np.abs(named)) == np.argmax(np.abs(orin)) == 2


def test_round_trip(tmp_path, gopro_dir):
    tel = read_telemetry(gopro_dir / "max-heromode.mp4")
    tel.save(tmp_path / "imu.npz")
    back = Telemetry.load(tmp_path / "imu.npz")
    np.testing.assert_array_equal(back.gyro.data, tel.gyro.data)
    np.testing.assert_array_equal(back.frame_times, tel.frame_times)
    assert back.camera == tel.camera


def test_axis_mapping():
    stored = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(to_camera_frame(stored, "name:ZXY"), [[2.0, 3.0, 1.0]])
    # ORIN labels: humi x = -ORIN X, y = ORIN Z, z = ORIN Y.
    np.testing.assert_array_equal(to_camera_frame(stored, "XYZ"), [[-1.0, 3.0, 2.0]])
    np.testing.assert_array_equal(to_camera_frame(stored, "xYZ"), [[1.0, 3.0, 2.0]])
    with pytest.raises(HumiError):
        to_camera_frame(stored, "XXY")


def write_video_without_telemetry(path: Path) -> Path:
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=30)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        for i in range(10):
            image = np.full((48, 64, 3), i * 20, dtype=np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def test_video_without_gpmf_track(tmp_path):
    path = write_video_without_telemetry(tmp_path / "plain.mp4")
    with pytest.raises(HumiError, match="no GPMF telemetry track"):
        read_telemetry(path)


def test_truncated_and_non_video_files(tmp_path, gopro_dir):
    data = (gopro_dir / "max-heromode.mp4").read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(HumiError, match=r"truncated|corrupt|cannot"):
        read_telemetry(cut)
    text = tmp_path / "notes.mp4"
    text.write_text("not a video at all\n" * 100)
    with pytest.raises(HumiError):
        read_telemetry(text)
    with pytest.raises(HumiError, match="no such file"):
        read_telemetry(tmp_path / "missing.mp4")
