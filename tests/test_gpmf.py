"""GPMF writing: what humi writes, GoPro's own parser reads back."""

import numpy as np
import pytest

from humi.process.telemetry import from_camera_frame, read_telemetry, to_camera_frame
from humi.synthetic.gpmf_writer import (
    GYRO_SCALE,
    SensorStream,
    encode_payloads,
    klv,
    write_gopro_mp4,
)
from humi.synthetic.render import render_gripper_video


@pytest.mark.parametrize("order", ["XzY", "YxZ", "name:ZXY", "name:xYz"])
def test_axis_order_round_trip(order):
    v = np.random.default_rng(0).normal(size=(20, 3))
    assert np.allclose(to_camera_frame(from_camera_frame(v, order), order), v)


def test_klv_pads_to_32_bits_and_checks_sizes():
    entry = klv("STNM", "c", 1, 5, b"hello")
    assert len(entry) == 16 and entry[:4] == b"STNM" and entry[8:13] == b"hello"
    with pytest.raises(ValueError):
        klv("GYRO", "s", 6, 2, b"\0" * 6)


def test_payloads_split_per_second():
    gyro = SensorStream("GYRO", "Gyroscope", "rad/s", GYRO_SCALE, np.zeros((450, 3)), 200.0)
    payloads = encode_payloads([gyro])
    assert len(payloads) == 3 and all(p[:4] == b"DEVC" and len(p) % 4 == 0 for p in payloads)


def test_gopro_parser_reads_back_what_humi_writes(tmp_path):
    render_gripper_video(tmp_path / "pictures.mp4", np.full(75, 0.05), fps=30.0,
                         resolution=(336, 252))
    rate = 200.0
    t = np.arange(int(2.5 * rate)) / rate
    gyro = np.stack([np.sin(3 * t), 0.5 * np.cos(2 * t), -2.0 * np.sin(t)], axis=1)
    accl = np.stack([0.1 * t, -0.2 * t, 9.81 + 0 * t], axis=1)
    write_gopro_mp4(tmp_path / "pictures.mp4", tmp_path / "gopro.mp4", gyro, rate, accl, rate)
    tel = read_telemetry(tmp_path / "gopro.mp4")
    assert tel.gyro.rate == pytest.approx(rate, rel=1e-9)
    assert tel.gyro.time[0] == pytest.approx(0.0, abs=1e-9)
    assert len(tel.gyro.time) == len(t) and not tel.warnings
    assert np.abs(tel.gyro.data - gyro).max() <= 0.5 / GYRO_SCALE + 1e-12
    assert np.abs(tel.accl.data - accl).max() < 2e-3
    assert len(tel.frame_times) == 75
