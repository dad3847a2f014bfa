"""humi's robot side against Unitree's own code (``../shared/peers/unitree``, run in
``.venv-unitree``): their SDK's LowState_ publisher, LowCmd_ subscriber, CRC and RPC server,
and their MuJoCo simulator over DDS (its bridge unchanged, run headless under Debian's
xvfb-run by ``tests/peers/unitree_sim.py``). humi's side runs from its robot install
(``.venv-robot``: no torch, mjlab or rsl-rl), or for the tracker low level from ``.venv``.
Loopback DDS only; one test at a time (each on a DDS domain of its own)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from humi.deploy.lowlevel_node import FALL_PELVIS_HEIGHT_M
from tests.conftest import PEER_DRIVERS, REPO, SHARED, TWIST2_RELEASE, require_shared

UNITREE = SHARED / "peers" / "unitree"
SDK = UNITREE / "unitree_sdk2_python"
SIMULATE = UNITREE / "unitree_mujoco" / "simulate_python"
UNITREE_PYTHON = REPO / ".venv-unitree" / "bin" / "python"
ROBOT_PYTHON = REPO / ".venv-robot" / "bin" / "python"
pytestmark = pytest.mark.xdist_group("unitree")
ALONE = pytest.mark.unitree_sim
"""Tests of their simulator, which needs the machine to itself to keep real time (a 50 Hz
controller at 0.7x real time is a 36 Hz one, and the G1 falls): `make test` runs them after
the rest, in one process."""


def _pythons() -> tuple[Path, Path]:
    require_shared(UNITREE)
    for python in (UNITREE_PYTHON, ROBOT_PYTHON):
        if not python.exists():
            pytest.skip(f"virtualenv missing: {python} (make test builds it)")
    return UNITREE_PYTHON, ROBOT_PYTHON


def _their_env() -> dict:
    return {**os.environ, "PYTHONPATH": str(SDK)}


def _peer_robot(domain: int, seconds: float, out: Path, case: str = "normal"):
    """Their SDK as a G1 stand-in (tests/peers/unitree_sdk.py), ready to talk."""
    theirs, _ = _pythons()
    proc = subprocess.Popen([str(theirs), str(PEER_DRIVERS / "unitree_sdk.py"), str(domain),
                             str(seconds), str(out), case], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=_their_env())
    while "ready" not in (line := proc.stdout.readline()):  # their SDK prints too
        assert line, "their SDK ended before it was ready"
    return proc


def _humi_link(domain: int, seconds: float, out: Path, *extra: str, timeout: float = 60):
    _, robot = _pythons()
    return subprocess.run([str(robot), str(PEER_DRIVERS / "humi_g1_link.py"), str(domain),
                           str(seconds), str(out), *extra], capture_output=True, text=True,
                          timeout=timeout)


def test_the_robot_install_imports_the_unitree_path():
    """humi[robot] alone (a fresh venv): the unitree backend's modules import and the CLI
    explains the backend."""
    _, robot = _pythons()
    code = ("import humi.deploy.unitree.backend, sys; "
            "sys.exit(any(m in sys.modules for m in ('torch', 'mjlab', 'rsl_rl')))")
    assert subprocess.run([str(robot), "-c", code]).returncode == 0
    out = subprocess.run([str(robot.parent / "humi"), "deploy", "lowlevel", "--backend",
                          "unitree", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--unitree-sim" in out.stdout


def test_state_in_and_commands_out_against_unitrees_sdk(tmp_path):
    """humi reads their LowState_ (joint order, IMU quaternion w-x-y-z, gyro) and releases
    the motion mode through their RPC server; they receive humi's LowCmd_ with mode_pr 0,
    mode_machine 5, motors 0-28 enabled with humi's q, kp, kd (dq, tau 0), 29-34 off, and
    every CRC equal to their CRC()'s."""
    peer = _peer_robot(11, 4.0, tmp_path / "theirs.json")
    humi = _humi_link(11, 2.0, tmp_path / "humi.json")
    assert humi.returncode == 0, humi.stderr[-2000:]
    peer.wait(20)
    theirs = json.loads((tmp_path / "theirs.json").read_text())
    ours = json.loads((tmp_path / "humi.json").read_text())
    i = np.arange(29)
    first = ours["first"]
    np.testing.assert_allclose(first["q"], 0.01 * i, atol=1e-6)
    np.testing.assert_allclose(first["dq"], -0.001 * i, atol=1e-7)
    np.testing.assert_allclose(first["gyro"], [0.125, -0.25, 0.5])
    np.testing.assert_allclose(first["imu_quat"], [0.9950, 0.0100, -0.0500, 0.0860],
                               atol=1e-6)
    # Their publisher is Python at 500 Hz: beside the rest of the suite it pauses at times,
    # which humi calls a stale state; no other fault.
    assert all("no rt/lowstate for" in why for _, why in ours["faults"]), ours["faults"][:3]
    assert theirs["check_calls"] >= 2 and theirs["release_calls"] == 1
    assert theirs["received"] >= 50 and theirs["crc_ok"] == theirs["received"]
    cmd = theirs["last"]
    assert (cmd["mode_pr"], cmd["mode_machine"]) == (0, 5)
    motors = cmd["motors"]
    assert [m["mode"] for m in motors] == [1] * 29 + [0] * 6
    np.testing.assert_allclose([m["q"] for m in motors[:29]], 0.1 * i, atol=1e-6)
    np.testing.assert_allclose([m["kp"] for m in motors[:29]], 40.0 + i, atol=1e-5)
    np.testing.assert_allclose([m["kd"] for m in motors[:29]], 1.0 + 0.1 * i, atol=1e-6)
    assert all(m["dq"] == 0 and m["tau"] == 0 for m in motors)
    assert all(m["kp"] == 0 and m["kd"] == 0 for m in motors[29:])
    print(f"\nrt/lowstate age at humi's 50 Hz reads, their SDK publishing at 500 Hz: median "
          f"{ours['lowstate_age_p50_ms']:.1f} ms, p99 {ours['lowstate_age_p99_ms']:.1f} ms",
          file=sys.stderr)


def test_a_robot_whose_motion_switcher_does_not_answer_is_one_line(tmp_path):
    peer = _peer_robot(12, 8.0, tmp_path / "theirs.json", "silent")
    start = time.monotonic()
    humi = _humi_link(12, 1.0, tmp_path / "humi.json")
    assert humi.returncode == 2 and time.monotonic() - start < 8
    assert humi.stderr.count("\n") == 1 and "no answer from the G1's motion switcher" in \
        humi.stderr and "--unitree-sim" in humi.stderr
    peer.wait(20)
    assert json.loads((tmp_path / "theirs.json").read_text())["received"] == 0


@pytest.mark.parametrize(("case", "line"), [
    ("nan", "rt/lowstate carries a non-finite value"),
    ("stop", "no rt/lowstate for"),
    ("machine", "mode_machine 3, not the G1 29-DoF's 5"),
])
def test_bad_state_from_the_robot_is_one_line_and_a_fault(tmp_path, case, line):
    """A NaN or a state that stops arriving is a fault on the state (the node then holds
    the last good posture; tests/test_unitree_peer's simulator test shows the hold); a G1
    that is not the 29-DoF is refused before any command."""
    peer = _peer_robot(13, 4.0, tmp_path / "theirs.json", case)
    humi = _humi_link(13, 2.5, tmp_path / "humi.json")
    peer.wait(20)
    if case == "machine":
        assert humi.returncode == 2 and line in humi.stderr
        assert json.loads((tmp_path / "theirs.json").read_text())["received"] == 0
        return
    assert humi.returncode == 0, humi.stderr[-2000:]
    faults = json.loads((tmp_path / "humi.json").read_text())["faults"]
    # A loaded machine may also delay a state past 0.1 s: that fault, and no other.
    assert any(line in why for _, why in faults)
    assert all(line in why or "no rt/lowstate for" in why for _, why in faults)
    # Good until 0.5 s after humi's first command (a stale state before that is the load).
    assert next(t for t, why in faults if line in why) > 0.3


def test_the_joint_order_is_unitrees():
    """humi's joint i is motor i of Unitree's g1_joint_index_dds.md (29-DoF table) and
    actuator i of their simulator's G1."""
    require_shared(UNITREE)
    from humi.robot.g1 import default_robot

    table = (UNITREE / "unitree_mujoco" / "unitree_robots" / "g1" /
             "g1_joint_index_dds.md").read_text().split("### 29DOF")[1].split("###")[0]
    rows = re.findall(r"^\|\s*(\d+)\s*\|\s*\**([A-Z_]+)\**\s*\|", table, re.M)
    names = [re.sub(r"^(L|R)_", lambda m: {"L": "left_", "R": "right_"}[m[1]],
                    n).lower().replace("leg_", "") + "_joint" for _, n in rows]
    assert [int(k) for k, _ in rows] == list(range(29))
    assert names == list(default_robot().joint_names)
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(UNITREE / "unitree_mujoco" / "unitree_robots" /
                                             "g1" / "g1_29dof.xml"))
    actuated = [model.joint(model.actuator_trnid[a, 0]).name for a in range(model.nu)]
    assert actuated == names


class TheirSimulator:
    """Unitree's MuJoCo simulator, headless (tests/peers/unitree_sim.py), hanging from its
    elastic band until :meth:`release`."""

    def __init__(self) -> None:
        theirs, _ = _pythons()
        if shutil.which("xvfb-run") is None:
            pytest.skip("xvfb-run is missing (apt-get install xvfb; .ci/run does)")
        self.proc = subprocess.Popen(
            # A small virtual screen: their passive viewer then renders a small window,
            # and on two CPU cores their physics keeps 0.93x real time (0.73x at
            # xvfb-run's default 1280x1024).
            ["xvfb-run", "-a", "-s", "-screen 0 160x120x24", str(theirs),
             str(PEER_DRIVERS / "unitree_sim.py"), str(SIMULATE)], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=_their_env(),
            start_new_session=True)
        while "ready" not in (line := self.proc.stdout.readline()):
            assert line, "their simulator ended before it was ready"
        self.wait_for_time(0.5)

    def ask(self, word: str) -> dict:
        self.proc.stdin.write(word + "\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def wait_for_time(self, t: float, timeout: float = 120) -> dict:
        deadline = time.monotonic() + timeout
        while (state := self.ask("state"))["t"] < t:
            assert time.monotonic() < deadline, f"their simulator stalled at {state['t']} s"
            time.sleep(0.1)
        return state

    def signal(self, sig: int) -> None:
        os.killpg(self.proc.pid, sig)

    def close(self) -> None:
        try:
            self.ask("quit")
            self.proc.wait(10)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)


@pytest.fixture
def their_simulator():
    sim = TheirSimulator()
    yield sim
    sim.close()


@ALONE
def test_one_named_joint_moves_alone_in_unitrees_simulator(their_simulator, tmp_path):
    """Hanging from the band, every motor held on PD where it was, the left elbow (motor 18)
    commanded 0.6 rad further: it moves there, and no other joint moves."""
    before = their_simulator.ask("state")
    humi = _humi_link(1, 3.0, tmp_path / "humi.json", "--simulator", "--joint", "18", "0.6")
    assert humi.returncode == 0, humi.stderr[-2000:]
    after = their_simulator.ask("state")
    moved = np.abs(np.subtract(after["qpos"], before["qpos"]))
    assert moved[18] > 0.4, moved
    assert np.delete(moved, 18).max() < 0.1, moved


@ALONE
def test_the_g1_stands_in_unitrees_simulator(their_simulator, tmp_path):
    """``humi deploy lowlevel --backend unitree --unitree-sim --tracker twist2`` keeps the G1
    standing for 20 s (their simulator's clock) after the band lets go; their simulator
    paused for 0.3 s (no rt/lowstate) is one line and a hold."""
    release = require_shared(TWIST2_RELEASE)
    humi = REPO / ".venv" / "bin" / "humi"
    node = subprocess.Popen(
        [str(humi), "deploy", "lowlevel", "--backend", "unitree", "--unitree-sim",
         "--network-interface", "lo", "--tracker", "twist2", "--policy", str(release),
         "--duration", "90", "--json", "--no-spin", "--port", "5811",
         "--log", str(tmp_path / "node.jsonl")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # The band lets go as the controller starts (a gantry lowered once the controller
        # runs): a policy left running on a robot hanging from the band swings its legs, and
        # Unitree's own velocity policy falls after a release 2 s later as TWIST2's does.
        while "listening on" not in (line := node.stderr.readline()):
            assert line, "the node ended before it ran"
        start = their_simulator.ask("release")["released"]
        heights = []
        while (state := their_simulator.ask("state"))["t"] < start + 20.0:
            heights.append(state["pelvis"][2])
            assert node.poll() is None, node.stderr.read()[-2000:]
            time.sleep(0.5)
        assert min(heights) > FALL_PELVIS_HEIGHT_M, heights  # the node's own "fell"
        their_simulator.signal(signal.SIGSTOP)
        time.sleep(0.3)
        their_simulator.signal(signal.SIGCONT)
        time.sleep(1.0)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            out, err = node.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            node.kill()  # never left commanding their simulator for the next test
            raise
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["mode"] == "hold" and "no rt/lowstate for" in summary["reason"]
    assert err.count("no rt/lowstate for") == 1, err[-2000:]
    print(f"\n50 Hz loop against their simulator: jitter p99 "
          f"{summary['all']['jitter_p99_ms']:.2f} ms, rt/lowstate age p50 "
          f"{summary['lowstate_age_p50_ms']:.1f} ms, p99 {summary['lowstate_age_p99_ms']:.1f} "
          f"ms; pelvis lowest {min(heights):.3f} m over 20 s", file=sys.stderr)
    assert summary["all"]["jitter_p99_ms"] < 40  # --no-spin, beside their simulator


VELOCITY_POLICY = (UNITREE / "unitree_rl_mjlab" / "deploy" / "robots" / "g1" / "config" /
                   "policy" / "velocity" / "v0")


def _humi_sim_walk(stand_s: float, walk_s: float, speed: float) -> dict:
    """Their policy in humi's SimulatedG1 (HuMI's training scene: grippers and GoPros)."""
    import contextlib

    from humi.deploy.sim import SimulatedG1
    from humi.deploy.unitree.velocity_policy import VelocityPolicy, VelocityPolicyFile
    from humi.robot.g1 import default_robot

    spec = VelocityPolicyFile.load(VELOCITY_POLICY)
    policy = VelocityPolicy(spec)
    with contextlib.redirect_stdout(sys.stderr):
        sim = SimulatedG1(list(default_robot().joint_names), spec.stiffness, spec.damping)
    assert sim.control_dt == pytest.approx(spec.step_dt)
    sim.reset(spec.default_joint_pos, np.array([0.0, 0.0, 0.78]), np.array([1.0, 0, 0, 0]))
    track = []
    for k in range(round((stand_s + walk_s) / spec.step_dt)):
        t = k * spec.step_dt
        state = sim.state()
        track.append((t, *state.base_pos))
        sim.step(policy.step(state, [speed if t >= stand_s else 0.0, 0.0, 0.0]))
    return _walk_summary(np.array(track), stand_s)


def _walk_summary(track: np.ndarray, stand_s: float) -> dict:
    """(t, x, y, z) rows: the lowest pelvis while standing and walking, the drift standing,
    the forward speed over the walk after its first 2 s."""
    stand, walk = track[track[:, 0] < stand_s], track[track[:, 0] >= stand_s + 2.0]
    return {"stand_z_min": float(stand[:, 3].min()),
            "stand_drift_m": float(np.linalg.norm(stand[-1, 1:3] - stand[0, 1:3])),
            "walk_z_min": float(walk[:, 3].min()),
            "speed": float((walk[-1, 1] - walk[0, 1]) / (walk[-1, 0] - walk[0, 0]))}


def test_unitrees_velocity_policy_stands_and_walks_in_humis_simulator():
    """Their mjlab-trained policy, its observation as their deploy code builds it, in humi's
    simulated G1: it stands 20 s on a zero command and walks forward at 0.5 m/s."""
    require_shared(VELOCITY_POLICY)
    out = _humi_sim_walk(20.0, 6.0, 0.5)
    print(f"\nUnitree's velocity policy in humi's SimulatedG1: {out}", file=sys.stderr)
    assert out["stand_z_min"] > 0.7 and out["stand_drift_m"] < 0.05
    assert out["walk_z_min"] > 0.7 and 0.3 < out["speed"] < 0.7


@ALONE
def test_unitrees_velocity_policy_in_their_simulator_through_humi(their_simulator):
    """The same policy through humi's unitree backend in their simulator: it stands after
    the band lets go. Its walk on a 0.5 m/s command is run and reported, not asserted: on two
    cores their simulator's Python threads fall behind at times, and the walking G1 then
    stumbles or falls (docs/deploy.md)."""
    require_shared(VELOCITY_POLICY)
    driver = subprocess.Popen(
        [str(REPO / ".venv" / "bin" / "python"), str(PEER_DRIVERS / "humi_velocity_policy.py"),
         str(VELOCITY_POLICY), "12", "8", "0.5"], stdout=subprocess.PIPE, text=True)
    assert "ready" in driver.stdout.readline()
    start = their_simulator.ask("release")["released"]  # as the controller starts
    track = []
    walking_at = None
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(driver.stdout, selectors.EVENT_READ)
    while driver.poll() is None:
        if sel.select(timeout=0) and walking_at is None:
            line = driver.stdout.readline()
            if "walking" in line:
                walking_at = their_simulator.ask("state")["t"]
        state = their_simulator.ask("state")
        track.append((state["t"], *state["pelvis"]))
        time.sleep(0.2)
    driver.wait(30)
    summary = json.loads(driver.stdout.read().strip().splitlines()[-1])
    # A state late by more than 0.1 s on a loaded 2-core machine: rare, never many.
    assert walking_at is not None and summary["faults"] <= 5, summary
    track = np.array([row for row in track if row[0] >= start])
    theirs = _walk_summary(track, walking_at)
    print(f"\nUnitree's velocity policy in their simulator through humi: {theirs}",
          file=sys.stderr)
    assert theirs["stand_z_min"] > 0.7 and theirs["stand_drift_m"] < 0.1

