"""Tracker calibration from a synthetic standing pose with unknown tracker mounts."""

import numpy as np
import pytest

from humi.capture.calibrate import CalibrationConfig, calibrate
from humi.capture.calibration import Calibration
from humi.capture.session import Session, SessionWriter
from humi.errors import HumiError
from humi.geometry import quat_distance, quat_rotate, so3_exp
from humi.robot import KEYPOINT_NAMES

FLOOR = 0.31  # the tracking universe's floor is not at z = 0
YAW = 0.7  # the demonstrator faces 40 degrees left of +x


def standing_session(tmp_path, swap_feet=False, seconds=3.0, rate=90.0):
    rng = np.random.default_rng(0)
    heading = so3_exp([0.0, 0.0, YAW])
    body = {  # tracker positions in the body's heading frame, z above the floor
        "pelvis": [-0.1, 0.0, 0.95], "left_gripper": [0.35, 0.25, 1.0],
        "right_gripper": [0.35, -0.25, 1.0], "left_foot": [0.05, 0.12, 0.07],
        "right_foot": [0.05, -0.12, 0.07],
    }
    if swap_feet:
        body["left_foot"], body["right_foot"] = body["right_foot"], body["left_foot"]
    mounts = {r: so3_exp(rng.normal(size=3)) for r in KEYPOINT_NAMES}  # unknown strapping
    writer = SessionWriter(tmp_path / "s", source="synthetic")
    for i in range(int(seconds * rate)):
        t = i / rate
        up = np.array([0.0, 0.0, FLOOR])
        pos = np.array([quat_rotate(heading, body[r]) + up for r in KEYPOINT_NAMES])
        pos += rng.normal(scale=0.002 if t > 1.0 else 0.05, size=pos.shape)  # calm after 1 s
        quat = np.array([mounts[r] for r in KEYPOINT_NAMES])
        writer.add_frame(t, pos, quat, np.ones(5, bool))
    writer.close()
    return Session.open(tmp_path / "s"), heading


def test_offsets_put_frames_upright_on_the_floor(tmp_path):
    session, heading = standing_session(tmp_path)
    c = calibrate(session, CalibrationConfig(foot_tracker_height=0.07))
    assert c.standing_window[0] >= 1.0  # found the calm part
    assert c.floor_height == pytest.approx(FLOOR, abs=0.005)
    assert c.standing_pelvis_height == pytest.approx(0.95, abs=0.005)
    assert c.pelvis_height_scale == pytest.approx(0.784 / 0.95, abs=0.01)
    for role in ("pelvis", "left_foot", "right_foot"):
        st = session.streams[role]
        p, q = c.apply(role, st.pos[-1], st.quat[-1])
        # The keypoint frame is upright with the demonstrator's heading ...
        assert np.degrees(quat_distance(q, heading)) < 1.0, role
        if role != "pelvis":
            assert abs(p[2]) < 0.01  # ... and the soles are on the floor
    assert Calibration.from_dict(c.to_dict()) == c


def test_the_session_checks_its_calibration_once_and_calibrate_replaces_a_damaged_one(tmp_path):
    """A stored calibration is read and checked when the session opens: a damaged field is one
    line naming it; `humi calibrate` opens the session without it and writes a good one; the
    mounts file is checked the same way."""
    import json

    from humi.errors import InputError
    from tests.conftest import run_cli

    session, _ = standing_session(tmp_path)
    session.write_calibration(calibrate(session))
    meta_path = session.path / "session.json"
    good = json.loads(meta_path.read_text())
    assert good["calibration"]["schema"] == "humi.calibration/1"
    for field, value, words in (("pelvis_height_scale", -1.0, "pelvis_height_scale must be"),
                                ("floor_height", True, "floor_height must be a number"),
                                ("standing_window", [3.0, 1.0], "standing_window"),
                                ("offsets", {"pelvis": [[0, 0, 0], [1, 0, 0, 0]]}, "offsets"),
                                ("schema", "humi.calibration/9", "schema")):
        damaged = json.loads(json.dumps(good))
        damaged["calibration"][field] = value
        meta_path.write_text(json.dumps(damaged))
        with pytest.raises(InputError, match=words):
            Session.open(session.path)
    proc = run_cli("calibrate", str(session.path), "--foot-tracker-height", "0.07")
    assert "written to" in proc.stdout
    assert Session.open(session.path).calibration.standing_pelvis_height == pytest.approx(
        0.95, abs=0.005)
    mounts = tmp_path / "mounts.json"
    for text, words in (('{"waist_to_pelvis": [0, 0]}', "not 3 finite numbers"),
                        ('{"hips": 1}', r"not \['hips'\]"), ("{", "cannot read the mounts"),
                        # Issue 36's rows: types and plausible bounds.
                        ('{"gripper_tcp_in_tracker": [1, 2]}', "not list"),
                        ('{"gripper_tcp_in_tracker": {"left_gripper": [[100, 0, 0], '
                         '[1, 0, 0, 0]]}}', "100 m is not a plausible mount"),
                        ('{"waist_to_pelvis": [50, 0, 0]}', "50 m is not a plausible mount"),
                        ('{"foot_tracker_height": true}', "not 1 numbers")):
        mounts.write_text(text)
        with pytest.raises(InputError, match=words):
            CalibrationConfig().with_mounts(mounts)
    mounts.write_text('{"foot_tracker_height": 0.05}')
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "humi.cli", "calibrate", str(session.path),
                           "--mounts", str(mounts), "--foot-tracker-height", "0.06"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "give the foot tracker's height once" in proc.stderr


def test_swapped_feet_fail_the_role_check(tmp_path):
    session, _ = standing_session(tmp_path, swap_feet=True)
    with pytest.raises(HumiError, match="role check failed"):
        calibrate(session)
