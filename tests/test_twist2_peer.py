"""TWIST2's released tracker as humi's low level, tested against TWIST2's own code
(``../shared/peers/twist2``, run in its own virtualenv ``.venv-twist2``): the observation
humi builds equals what their sim2sim low level builds, the reference humi makes from a motion
equals their motion server's, and a file that is not their tracker is refused."""

from __future__ import annotations

import pickle
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PEER_DRIVERS, REPO, TWIST2, require_shared
from tests.conftest import TWIST2_RELEASE as RELEASE

TWIST2_PYTHON = REPO / ".venv-twist2" / "bin" / "python"
"""Their virtualenv (``make .venv-twist2/.installed``)."""
EXAMPLE = TWIST2 / "assets" / "example_motions" / "0807_yanjie_walk_001.pkl"


def _their_python() -> Path:
    require_shared(TWIST2)
    if not TWIST2_PYTHON.exists():
        pytest.skip(f"their virtualenv is missing: {TWIST2_PYTHON} (make test builds it)")
    return TWIST2_PYTHON


def _run(driver: str, *args: str, timeout: float = 300) -> None:
    proc = subprocess.run([str(_their_python()), str(PEER_DRIVERS / driver), str(TWIST2),
                           *args], capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


@pytest.fixture
def redis_server():
    """Debian's redis-server on 127.0.0.1:6379 (the address their code has), for one test."""
    binary = shutil.which("redis-server")
    if binary is None:
        pytest.skip("redis-server is missing (apt-get install redis-server; .ci/run does)")
    with socket.socket() as s:
        if s.connect_ex(("127.0.0.1", 6379)) == 0:
            pytest.skip("127.0.0.1:6379 is taken; their code talks to Redis there")
    proc = subprocess.Popen([binary, "--bind", "127.0.0.1", "--port", "6379", "--save", "",
                             "--appendonly", "no"], stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", 6379)) == 0:
                break
        time.sleep(0.05)
    yield
    proc.terminate()
    proc.wait(10)


def test_humi_builds_the_observation_their_sim2sim_builds(tmp_path, redis_server):
    """Their controller runs their G1 at 1 kHz with a reference that changes every policy
    step; fed the states their code read and the same references, humi's observation (this
    step, the 10-step history, the future slot, the previous raw action, the zeroed ankle
    velocities) equals theirs to float32 precision (their policy input is float32) at every
    one of 60 steps, and humi's PD targets from their actions equal their formula's."""
    from humi.deploy.tracker.twist2 import TWIST2 as SPEC
    from humi.deploy.tracker.twist2 import Twist2Observation

    out = tmp_path / "theirs.npz"
    _run("twist2_sim_obs.py", str(out), "60")
    theirs = np.load(out)
    assert theirs["obs"].shape == (60, SPEC.observation_size)
    ours = Twist2Observation()
    for k in range(60):
        qpos, qvel = theirs["qpos"][k], theirs["qvel"][k]
        obs = ours.step(theirs["reference"][k], qpos[7:36], qvel[6:35], qvel[3:6], qpos[3:7])
        np.testing.assert_allclose(obs.astype(np.float32), theirs["obs"][k], rtol=1e-6,
                                   atol=1e-6, err_msg=f"policy step {k}")
        ours.record_action(theirs["action"][k])
    # The robot moved and the history filled: the comparison covers every term.
    assert np.ptp(theirs["qpos"][:, 7:], axis=0).max() > 0.01
    assert np.abs(theirs["obs"][-1, 127:127 * 11]).min() >= 0.0
    assert np.count_nonzero(theirs["obs"][-1, 127:127 * 11]) > 1000
    default = np.asarray(SPEC.default_joint_pos)
    a = theirs["action"][-1]
    np.testing.assert_allclose(SPEC.targets(a), np.clip(a, -10, 10) * 0.5 + default)


def _humi_motion(pkl: Path, path: Path):
    """Their motion file as a humi motion file (root xyzw -> wxyz, every body by forward
    kinematics of humi's G1, whose joints are theirs in the same order)."""
    from humi.datasets import Motion
    from humi.datasets.motion import motion_from_qpos
    from humi.geometry import xyzw_to_wxyz
    from humi.robot import default_robot

    with open(pkl, "rb") as f:
        data = pickle.load(f)
    robot = default_robot()
    qpos = np.stack([robot.joint_pos_to_qpos(q, p, xyzw_to_wxyz(r)) for q, p, r in
                     zip(data["dof_pos"], data["root_pos"], data["root_rot"], strict=True)])
    motion_from_qpos(robot, qpos, float(data["fps"])).save(path)
    return Motion.load(path)


def test_humi_reference_from_a_motion_equals_their_build_mimic_obs(tmp_path):
    """Their example motion, converted to humi's motion format, gives the reference their
    motion server streams (build_mimic_obs at every 0.02 s step, one step ahead), to 1e-5 in
    double precision; in their float32 the velocities differ by float32 rounding only."""
    from humi.deploy.tracker.twist2 import MotionFrames

    require_shared(TWIST2)
    motion = _humi_motion(EXAMPLE, tmp_path / "walk.npz")
    frames = MotionFrames.from_motion(motion)
    steps = int(frames.length / 0.02)
    ours = np.stack([frames.reference((k + 1) * 0.02) for k in range(steps)])
    for precision, tolerance in (("float64", 1e-5), ("float32", 2e-2)):
        out = tmp_path / f"{precision}.npz"
        _run("twist2_mimic.py", str(EXAMPLE), str(out), str(steps), precision)
        theirs = np.load(out)["mimic"]
        assert theirs.shape == ours.shape == (steps, 35)
        np.testing.assert_allclose(ours, theirs, atol=tolerance, err_msg=precision)
    # Heights, tilts and joints agree to their float32 interpolation's rounding too.
    np.testing.assert_allclose(ours[:, [2, 3, 4, *range(6, 35)]],
                               theirs[:, [2, 3, 4, *range(6, 35)]], atol=1e-4)
    assert np.abs(ours[:, :2]).max() > 0.3, "the example walks"


def test_a_file_that_is_not_their_tracker_is_refused(tmp_path, lowlevel_chain):
    """A humi student (another input size) and a missing file each get one line; the
    release is named by its digest."""
    from humi.deploy.tracker.twist2 import Twist2Policy
    from humi.errors import ConfigError, InputError

    with pytest.raises(ConfigError, match="not a TWIST2 tracker"):
        Twist2Policy(lowlevel_chain["policy"])
    with pytest.raises(InputError, match="no such policy file"):
        Twist2Policy(tmp_path / "missing.onnx")
    require_shared(TWIST2)
    assert Twist2Policy(RELEASE).release == "twist2_1017_20k"
