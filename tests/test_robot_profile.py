"""The robot profile: ``humi deploy lowlevel`` runs on a computer that has only the base
install (numpy, scipy, mujoco, onnxruntime, pyzmq, msgpack), from the exported policy file
alone.

The node runs in a subprocess in which the training stack and every workstation-only
package cannot be imported (a meta-path finder refuses them, as a missing install would),
and the real high level drives it over ZeroMQ from this process's environment.
"""

import json
import subprocess
import sys
import textwrap
import time

import numpy as np

from tests.conftest import free_port_pair

UNAVAILABLE = ("torch", "rsl_rl", "mjlab", "warp", "mujoco_warp", "tensordict", "timm",
               "onnx", "cv2", "av", "zarr", "viser", "mink", "daqp", "matplotlib", "tqdm",
               "yaml", "py_gpmf_parser", "lerobot", "datasets", "openvr")
"""What the robot profile does not install (onnx is the exporter's; onnxruntime stays)."""

BLOCKER = textwrap.dedent(f"""
    import importlib.abc, sys

    class _NotInstalled(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {UNAVAILABLE!r}:
                raise ModuleNotFoundError(f"No module named {{name!r}} (robot profile)",
                                          name=name)
            return None

    sys.meta_path.insert(0, _NotInstalled())
""")


def _run_robot_side(code: str, *args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", BLOCKER + textwrap.dedent(code), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)


def test_the_blocker_refuses_what_the_robot_lacks():
    proc = _run_robot_side("""
        try:
            import torch
        except ModuleNotFoundError as exc:
            print(exc)
    """)
    out, err = proc.communicate(timeout=60)
    assert "robot profile" in out, err


def test_a_run_directory_is_read_without_the_training_stack(tmp_path):
    """humi.lowlevel.checkpoint imports neither torch nor rsl-rl: the latest checkpoint is the
    highest iteration (model_10 after model_9), and a reader names the stack it lacks."""
    for name in ("model_9.pt", "model_10.pt", "model_2.pt", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    proc = _run_robot_side(f"""
        from humi.lowlevel.checkpoint import latest_checkpoint, read_checkpoint
        print(latest_checkpoint({str(tmp_path)!r}).name)
        print(latest_checkpoint({str(tmp_path / "missing")!r}))
        try:
            read_checkpoint({str(tmp_path / "model_10.pt")!r})
        except ModuleNotFoundError as exc:
            print(exc.name)
    """)
    out, err = proc.communicate(timeout=60)
    assert out.split() == ["model_10.pt", "None", "torch"], err


def test_the_low_level_node_runs_from_the_policy_file_alone(lowlevel_chain, tmp_path):
    """The sim backend on the policy's own mesh-free robot model, the student in NumPy and
    onnxruntime, driven by the oracle high level: the node resumes and runs the chunks, and
    none of the unavailable modules was ever loaded."""
    port = free_port_pair()
    log = tmp_path / "ll.jsonl"
    motion = sorted(lowlevel_chain["motions"].glob("*.npz"))[0]
    # The start pose is read from the motion file with NumPy only (humi.datasets.Motion).
    node = _run_robot_side(f"""
        import json, sys
        from humi.cli import main
        code = main(["deploy", "lowlevel", "--policy", {str(lowlevel_chain['policy'])!r},
                     "--backend", "sim", "--start", {str(motion)!r}, "--port", "{port}",
                     "--duration", "8", "--log", {str(log)!r}, "--json"])
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in {UNAVAILABLE!r})
        print(json.dumps({{"loaded": loaded}}))
        sys.exit(code)
    """)
    high = None
    try:
        deadline = time.monotonic() + 120
        while not (log.exists() and log.stat().st_size) and time.monotonic() < deadline:
            if node.poll() is not None:
                break
            time.sleep(0.05)
        assert node.poll() is None, node.communicate()[1][-3000:]
        high = subprocess.Popen([sys.executable, "-m", "humi.cli", "deploy", "highlevel",
                                 "--oracle", str(motion), "--robot", f"tcp://127.0.0.1:{port}",
                                 "--duration", "5"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        out, err = node.communicate(timeout=180)
    finally:
        if node.poll() is None:
            node.kill()
        if high is not None:
            high.communicate(timeout=60)
    assert node.returncode == 0, err[-3000:]
    lines = out.strip().splitlines()
    summary, loaded = json.loads(lines[-2]), json.loads(lines[-1])["loaded"]
    assert loaded == [], f"the robot side imported {loaded}"
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert any(r["event"] == "resume" for r in records), "the hierarchy never started"
    running = sum(1 for r in records if r["event"] == "tick" and r["mode"] == "run")
    assert running > 50, f"only {running} ticks ran the student"
    # The smoke student (two iterations) falls within a second, and the node then refuses
    # the oracle's chunks as out of reach: no other refusal.
    refused = [r["reason"] for r in records if r["event"] == "rejected"]
    assert len(refused) == summary["rejected"]
    assert all("from the pelvis" in why for why in refused), refused[:5]


def test_a_workstation_command_on_the_robot_profile_names_its_extra(tmp_path):
    from tests.conftest import SAMPLE_WALK

    proc = _run_robot_side("""
        import sys
        from humi.cli import main
        sys.exit(main(sys.argv[1:]))
    """, "retarget", str(SAMPLE_WALK), "--out", str(tmp_path / "walk.npz"))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err[-2000:]
    assert "needs the 'capture' extra" in err and "pip install 'humi[capture]'" in err
    assert not (tmp_path / "walk.npz").exists()


def test_the_pelvis_tracker_calibrates_from_the_policy_file_alone(lowlevel_chain, tmp_path):
    """humi calibrate robot with --policy: the kinematics from the file's robot model (the
    sim backend stands in for the robot here), nothing of the training stack loaded."""
    out = tmp_path / "robot.json"
    proc = _run_robot_side("""
        import json, sys
        from humi.cli import main
        code = main(sys.argv[1:])
        print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in UNAVAILABLE)))
        sys.exit(code)
    """.replace("UNAVAILABLE", repr(UNAVAILABLE)), "calibrate", "robot", "--backend", "sim",
        "--policy", str(lowlevel_chain["policy"]), "--sim-tracker=-0.12,0.01,0.07,8,-5,3",
        "--mount=-0.12,0.01,0,0,0,3", "--out", str(out))
    stdout, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err[-3000:]
    assert json.loads(stdout.strip().splitlines()[-1]) == []
    calibration = json.loads(out.read_text())
    np.testing.assert_allclose(calibration["tracker_pos"], [-0.12, 0.01, 0.07], atol=1e-3)
