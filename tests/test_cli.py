"""The humi command line: --help, retarget end to end, one-line errors on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from humi.cli import main
from humi.datasets import Motion
from humi.ik.solver import forward_keypoints
from humi.keypoints import KeypointTargets
from humi.robot.random_motion import random_robot_motion
from tests.test_bvh import CHAIN


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "humi.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def keypoint_file(tmp_path_factory, robot):
    t, qpos = random_robot_motion(robot, seconds=1.0, fps=50.0, seed=11)
    pos, quat = forward_keypoints(robot, qpos)
    path = tmp_path_factory.mktemp("kp") / "targets.npz"
    KeypointTargets.create(t, pos, quat).save(path)
    return path


def test_help_lists_retarget(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "retarget" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["retarget", "--help"])
    assert "--report" in capsys.readouterr().out


def test_retarget_keypoint_file(tmp_path, keypoint_file, capsys):
    out, report = tmp_path / "m.npz", tmp_path / "r.json"
    assert (
        main(
            [
                "retarget",
                str(keypoint_file),
                "--out",
                str(out),
                "--report",
                str(report),
                "--fps",
                "50",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "feasible 100.0%" in printed
    r = json.loads(report.read_text())
    assert r["frames"] == 51 and r["fps"] == 50.0 and r["feasible_fraction"] == 1.0
    assert KeypointTargets.scale_of(r["keypoints_convention"]) == 1.0
    assert r["ik_frames_per_second"] > 0
    for kp in r["residuals"].values():
        assert kp["position_max_m"] < 1e-3
    motion = Motion.load(out)
    assert motion.num_frames == 51
    assert motion.keypoint_pos_w.shape == (51, 5, 3)


def bad_keypoint_file(tmp_path, name, mutate):
    t = np.arange(5) / 50.0
    data = {
        "time": t,
        "keypoints": np.array(
            ["pelvis", "left_gripper", "right_gripper", "left_foot", "right_foot"]
        ),
        "pos": np.zeros((5, 5, 3)),
        "quat": np.tile([1.0, 0, 0, 0], (5, 5, 1)),
    }
    mutate(data)
    path = tmp_path / name
    np.savez(path, **data)
    return path


def write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "make_input, message",
    [
        (lambda p: write(p / "t.bvh", CHAIN.rsplit("\n", 3)[0]), "truncated"),
        (lambda p: write(p / "c.bvh", CHAIN), "lacks the hips"),
        (
            lambda p: bad_keypoint_file(p, "nan.npz", lambda d: d["pos"].__setitem__(2, np.nan)),
            "NaN",
        ),
        (
            lambda p: bad_keypoint_file(
                p, "shape.npz", lambda d: d.update(pos=np.zeros((5, 4, 3)))
            ),
            "must have shape",
        ),
        (lambda p: p / "missing.bvh", "no such file"),
        (lambda p: write(p / "x.txt", "hi"), "unsupported input"),
    ],
)
def test_bad_input_ends_with_one_clear_line(tmp_path, make_input, message):
    path = make_input(tmp_path)
    out = tmp_path / "out.npz"
    proc = run_cli("retarget", path, "--out", out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("humi: error:") and message in lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_retarget_a_session_gives_one_motion_per_accepted_episode(tmp_path):
    """The offline-IK step for a recorded session: each complete, accepted episode becomes a
    motion in the robot's keypoint convention (pelvis height scaled by the calibration)."""
    from humi.capture.session import Session
    from humi.capture.source import session_targets
    from tests.conftest import REPO

    sample = REPO / "data" / "sample" / "session"
    proc = run_cli("retarget", sample, "--out", tmp_path / "one.npz")
    assert proc.returncode == 2 and "give --out a folder" in proc.stderr
    assert not (tmp_path / "one.npz").exists()
    proc = run_cli("retarget", sample, "--out", tmp_path / "motions", "--quiet")
    assert proc.returncode == 0, proc.stderr
    session = Session.open(sample)
    kept = [e for e in session.episodes if e.complete and e.accepted is not False]
    files = sorted((tmp_path / "motions").glob("episode_*.npz"))
    assert [f.stem for f in files] == [f"episode_{e.index:04d}" for e in kept]
    scale = session.calibration.pelvis_height_scale
    for f, episode in zip(files, kept, strict=True):
        assert (f.parent / f"{f.stem}.report.json").is_file()
        motion = Motion.load(f)
        assert motion.fps == 50.0
        first = session.streams[next(iter(session.streams))].time
        times = first[first >= episode.start][0] + np.arange(len(motion.joint_pos)) / motion.fps
        expected = session_targets(session, times).in_robot_convention(scale).pos
        error = np.linalg.norm(motion.keypoint_pos_w - expected, axis=-1)
        assert np.percentile(error, 99) < 0.01, f.name
