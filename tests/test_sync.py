"""Video-to-tracker sync: ground truth from simulated trackers on real and synthetic gyro."""

import json

import numpy as np
import pytest

from humi.errors import HumiError
from humi.geometry import quat_distance, so3_exp
from humi.process.sync import SyncConfig, synchronize, tracker_angular_velocity
from humi.process.telemetry import read_telemetry
from humi.synthetic.tracker_simulation import integrate_gyro, lengthen_gyro, simulate_tracker
from tests.conftest import SHARED, require_shared, run_main, run_ok

MOUNT = so3_exp([0.3, -1.2, 2.0])  # a deliberately awkward camera-to-tracker rotation


@pytest.fixture(scope="module")
def real_gyro():
    tel = read_telemetry(require_shared(SHARED / "data/gopro/max-heromode.mp4"))
    return tel.gyro.time, tel.gyro.data


def synthetic_gyro(seconds=30.0, rate=200.0, seed=0):
    """Smooth random body rates (no real data needed)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate)) / rate
    w = np.zeros((len(t), 3))
    for _ in range(12):
        f = rng.uniform(0.1, 2.0)
        phase = rng.uniform(0, 2 * np.pi)
        w += rng.normal(scale=0.6, size=3) * np.sin(2 * np.pi * f * t + phase)[:, None]
    return t, w


def check(result, offset, drift, mount=MOUNT, offset_tol=1e-3, drift_tol=20.0):
    assert abs(result.offset_s - offset) < offset_tol, result.offset_s - offset
    assert abs(result.drift_ppm - drift) < drift_tol, result.drift_ppm
    assert np.degrees(quat_distance(result.camera_to_tracker_quat, mount)) < 1.0
    assert 0.0 < result.confidence <= 1.0


def test_real_gyro_short_clip(real_gyro):
    t, w = real_gyro
    tt, q, v = simulate_tracker(t, w, MOUNT, offset=2.345, dropout=(5.0, 0.3), seed=2)
    assert (~v).sum() > 20  # the dropout is there
    check(synchronize(t, w, tt, q, v), 2.345, 0.0)


def test_real_gyro_long_recording_with_drift(real_gyro):
    t, w = lengthen_gyro(*real_gyro, seconds=180.0, seed=3)
    tt, q, v = simulate_tracker(t, w, MOUNT, offset=-7.21, drift_ppm=90.0,
                                dropout=(40.0, 0.3), seed=4)
    result = synchronize(t, w, tt, q, v)
    check(result, -7.21, 90.0)
    assert len(result.window_offsets) >= 3
    # The mapping puts video times on the tracker clock.
    np.testing.assert_allclose(result.video_to_tracker(100.0), 100.0 * (1 + 90e-6) - 7.21,
                               atol=1e-3)


def test_synthetic_gyro_negative_offset():
    t, w = synthetic_gyro()
    mount = so3_exp([-2.0, 0.4, 0.1])
    tt, q, v = simulate_tracker(t, w, mount, offset=-3.5, seed=5)
    check(synchronize(t, w, tt, q, v), -3.5, 0.0, mount=mount)


def test_motionless_input_is_refused():
    rng = np.random.default_rng(0)
    t = np.arange(4000) / 200.0
    w = rng.normal(scale=0.003, size=(len(t), 3))  # gyro noise of a camera on a table
    tt, q, v = simulate_tracker(t, w, MOUNT, offset=1.0, seed=1)
    with pytest.raises(HumiError, match="motion too weak"):
        synchronize(t, w, tt, q, v)


def test_periodic_motion_is_refused_as_ambiguous():
    t = np.arange(6000) / 200.0
    w = np.zeros((len(t), 3))
    w[:, 2] = 1.0 + np.sin(2 * np.pi * 0.5 * t)  # a metronome: every 2 s looks the same
    tt, q, v = simulate_tracker(t, w, MOUNT, offset=0.7, seed=1)
    with pytest.raises(HumiError, match="ambiguous"):
        synchronize(t, w, tt, q, v)


def test_tracker_rates_with_irregular_times_and_invalid_samples():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.008, 0.014, 300))
    omega = np.array([0.4, -1.1, 0.7])
    q = so3_exp(omega[None] * t[:, None])
    valid = np.ones(len(t), dtype=bool)
    valid[100:130] = False
    q[100:130] = np.nan
    starts, ends, w = tracker_angular_velocity(t, q, valid, max_gap=0.05)
    np.testing.assert_allclose(w, np.broadcast_to(omega, w.shape), atol=1e-9)
    assert not np.any((starts < t[129]) & (ends > t[100]))  # nothing bridges the dropout


def test_integrated_gyro_round_trip():
    t, w = synthetic_gyro(5.0)
    q = integrate_gyro(t, w)
    _, _, back = tracker_angular_velocity(t, q)
    mid = 0.5 * (w[1:] + w[:-1])
    np.testing.assert_allclose(back, mid, atol=2e-3)


def test_offset_outside_the_search_window_is_refused():
    t, w = synthetic_gyro()
    tt, q, v = simulate_tracker(t, w, MOUNT, offset=8.0, seed=6)
    with pytest.raises(HumiError, match=r"no convincing match|no consistent match|ambiguous"):
        synchronize(t, w, tt, q, v, SyncConfig(max_offset=2.0))


def test_cli_json_and_plot(tmp_path, real_gyro):
    t, w = real_gyro
    tt, q, v = simulate_tracker(t, w, MOUNT, offset=1.5, seed=7)
    trackers = tmp_path / "right.npz"
    np.savez(trackers, time=tt, quat=q, valid=v)
    video = SHARED / "data/gopro/max-heromode.mp4"
    out = json.loads(run_ok("sync", "--video", video, "--trackers", trackers, "--role",
                            "right_gripper", "--json", "--plot", tmp_path / "sync.png"))
    assert abs(out["offset_s"] - 1.5) < 1e-3
    assert set(out) >= {"offset_s", "drift_ppm", "confidence", "camera_to_tracker_quat"}
    assert (tmp_path / "sync.png").stat().st_size > 10_000


def test_cli_reads_the_tracker_from_a_session(tmp_path, real_gyro):
    from humi.capture.session import SessionWriter

    t, w = real_gyro
    tt, q, v = simulate_tracker(t, w, MOUNT, offset=4.25, dropout=(7.0, 0.3), seed=8)
    writer = SessionWriter(tmp_path / "session", source="test", roles=("left_gripper",))
    for i in range(len(tt)):
        writer.add("left_gripper", tt[i], np.zeros(3), np.nan_to_num(q[i]), bool(v[i]))
    writer.close()
    video = SHARED / "data/gopro/max-heromode.mp4"
    printed = run_ok("sync", "--video", video, "--trackers", tmp_path / "session", "--role",
                     "left_gripper", "--json")
    assert abs(json.loads(printed)["offset_s"] - 4.25) < 1e-3
    code, _, err = run_main("sync", "--video", video, "--trackers", tmp_path / "session",
                            "--role", "pelvis")
    assert code == 2 and "no pelvis stream" in err


def test_cli_video_without_telemetry_fails_clearly(tmp_path):
    from tests.test_telemetry import write_video_without_telemetry

    video = write_video_without_telemetry(tmp_path / "plain.mp4")
    trackers = tmp_path / "t.npz"
    np.savez(trackers, time=np.arange(10.0), quat=np.tile([1.0, 0, 0, 0], (10, 1)))
    code, _, err = run_main("sync", "--video", video, "--trackers", trackers)
    assert code == 2
    assert err.startswith("humi: error:") and "no GPMF telemetry track" in err
