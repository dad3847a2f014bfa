"""The IK preview in a real headless Chromium: record and stop from the page, see the robot."""

import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from humi.capture.mocap import BVHSource
from humi.capture.session import Session
from humi.capture.source import PacedSource
from humi.cli.sources import make_source
from humi.ik.solver import forward_keypoints
from humi.keypoints import KeypointTargets
from humi.preview.app import PreviewApp
from tests.conftest import REPO

SAMPLE = REPO / "data" / "sample" / "cmu_12_01_walk.bvh"
CHROMIUM = shutil.which("chromium")
CHROMEDRIVER = shutil.which("chromedriver")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def browser():
    if not (CHROMIUM and CHROMEDRIVER):
        pytest.skip("Debian's chromium and chromium-driver are not installed (.ci/run installs "
                    "them)")
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-dev-shm-usage", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--disable-quic", "--window-size=960,640"):
        options.add_argument(flag)
    options.binary_location = CHROMIUM
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    # Chromium renders the 3D scene in software: on a loaded machine (two test workers on two
    # cores) its page thread runs a script late, not never.
    driver.set_script_timeout(180)
    driver.set_page_load_timeout(180)
    yield driver
    driver.quit()


def test_record_and_stop_from_the_browser(tmp_path, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    session = tmp_path / "session"
    app = PreviewApp(make_source(f"bvh:{SAMPLE}"), session, port=free_port())
    app.start()
    try:
        browser.get(app.url)

        def button(text):
            return WebDriverWait(browser, 180).until(
                lambda d: d.find_element(By.XPATH, f"//button[contains(., '{text}')]"))

        record = button("Record")
        time.sleep(2.0)  # let the scene arrive and the robot move
        browser.execute_script("arguments[0].click();", record)
        stop = button("Stop")
        time.sleep(1.0)
        browser.execute_script("arguments[0].click();", stop)
        button("Record")
        time.sleep(1.0)
        shot = tmp_path / "preview.png"
        browser.save_screenshot(str(shot))
    finally:
        app.stop()
    episodes = Session.open(session).episodes
    assert len(episodes) == 1 and episodes[0].complete
    assert episodes[0].stop - episodes[0].start > 0.5
    # The robot is drawn: the 3D view (left of the panel) holds grey-white robot pixels that
    # are neither the white background nor the grid lines' uniform grey.
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    view = image[:, : int(image.shape[1] * 0.6)]
    assert view.std() > 10, "blank canvas"
    bluish = (view[..., 2] - view[..., 0] > 6) & (view.mean(axis=2) > 120)
    assert bluish.sum() > 200, "no robot pixels in the view"


def test_dropout_holds_the_last_target_and_is_reported(robot):
    """A tracker out for 0.5 s: the warning names it and the IK holds its last good target."""
    n = 180
    t = np.arange(n) / 90.0
    qpos = np.repeat(robot.natural_qpos[None], n, axis=0)
    qpos[:, 0] += 0.2 * t  # walk forward slowly so holding is distinguishable from following
    pos, quat = forward_keypoints(robot, qpos)
    valid = np.ones((n, 5), bool)
    valid[60:105, 2] = False  # the right gripper tracker is lost for 0.5 s
    pos[~valid] = np.nan
    targets = KeypointTargets.create(t, pos, quat, valid)
    app = PreviewApp(PacedSource(targets, loop=False), None, port=free_port())
    warnings, solved = [], []
    update_text, stream = app._update_text, app.ik.stream

    def spy_text(frame, feasibility):
        update_text(frame, feasibility)
        warnings.append((bool(frame.valid[2]), app.warning_md.content))

    def spy_stream(p, q, v, time):
        result = stream(p, q, v, time)
        solved.append(result)
        return result

    app._update_text, app.ik.stream = spy_text, spy_stream
    app.start()
    deadline = time.monotonic() + 30
    while app.running and time.monotonic() < deadline:
        time.sleep(0.05)
    app.stop()
    assert any(not ok and "tracking lost: right_gripper" in text for ok, text in warnings)
    tcp, _ = forward_keypoints(robot, np.array(solved))
    held = tcp[62:105, 2]
    last_good = targets.pos[59, 2]
    assert np.linalg.norm(held - last_good, axis=1).max() < 5e-3  # held, not jumping
    assert np.linalg.norm(tcp[-1, 2] - targets.pos[-1, 2]) < 5e-3  # and follows again


def test_calibrate_on_live_trackers_shows_applies_and_saves_it(tmp_path):
    """Raw tracker poses (the bundled session replayed uncalibrated, as live trackers give
    them): the page's Calibrate takes the next second as the standing pose, gets what
    `humi calibrate` gets for that second, scales the preview's pelvis, and saves it into the
    session being recorded."""
    from humi.capture.calibrate import CalibrationConfig, calibrate
    from humi.capture.source import session_targets

    sample = Session.open(REPO / "data" / "sample" / "session")
    lo, _ = calibrate(sample).standing_window  # where `humi calibrate` finds the standing pose
    raw = session_targets(sample, calibrated=False)
    keep = (raw.time >= lo) & (raw.time <= lo + 3.0)
    clip = KeypointTargets(raw.time[keep], raw.pos[keep], raw.quat[keep], raw.valid[keep])
    app = PreviewApp(PacedSource(clip, loop=False, speed=1.0, raw_trackers=True),
                     tmp_path / "recorded", port=0)
    assert "Uncalibrated" in app.calibration_md.content
    app.calibrate()  # before the first frame: the clip's first second is the standing pose
    app.start()
    deadline = time.monotonic() + 60
    while app.running and time.monotonic() < deadline:
        time.sleep(0.05)
    app.stop()
    assert app.calibration is not None, app.calibration_md.content
    # The same second on the session's clock (the replay stamps frames on the wall clock).
    expected = calibrate(sample, CalibrationConfig(standing=(lo, lo + 1.0)))
    assert app.calibration.pelvis_height_scale == pytest.approx(
        expected.pelvis_height_scale, abs=2e-3)
    assert app.calibration.floor_height == pytest.approx(expected.floor_height, abs=2e-3)
    assert app.calibration.pelvis_height_scale < 1.0
    assert f"pelvis scale {app.calibration.pelvis_height_scale:.3f}" in \
        app.calibration_md.content
    assert Session.open(tmp_path / "recorded").calibration == app.calibration
    # The preview's robot follows the scaled pelvis, not the demonstrator's height.
    z = app.ik.configuration.q[2]
    assert z < 0.85, z


def test_prompts_are_shown_per_episode_and_stored(tmp_path):
    """--prompt-file: the page shows episode N's line, the session stores it as the
    episode's prompt, the file wraps."""
    from humi.capture.prompts import Prompts

    prompts_file = tmp_path / "prompts.txt"
    prompts_file.write_text("pick up the ring\n\nput it on the shelf\n")
    prompts = Prompts.from_args(None, prompts_file)
    targets = BVHSource(SAMPLE).targets()
    app = PreviewApp(PacedSource(targets, loop=True), tmp_path / "s", port=0, prompts=prompts)
    assert app.label_text.value == "pick up the ring"
    app.start()
    try:
        deadline = time.monotonic() + 30
        while app._last_time is None and time.monotonic() < deadline:
            time.sleep(0.05)
        for _ in range(3):  # three episodes: the third wraps to the first line
            app.toggle_recording()
            time.sleep(0.2)
            app.toggle_recording()
        assert app.label_text.value == "put it on the shelf"  # episode 4's, ready
    finally:
        app.stop()
    episodes = Session.open(tmp_path / "s").episodes
    assert [e.label for e in episodes] == ["pick up the ring", "put it on the shelf",
                                           "pick up the ring"]


def test_prompt_arguments():
    from humi.capture.prompts import Prompts
    from humi.errors import HumiError

    assert Prompts.from_args("toss", None).for_episode(7) == "toss"
    assert Prompts.from_args(None, None).for_episode(1) == ""
    with pytest.raises(HumiError, match="give one"):
        Prompts.from_args("a", Path("b.txt"))
    with pytest.raises(HumiError, match=r"b\.txt"):
        Prompts.from_args(None, Path("b.txt"))
