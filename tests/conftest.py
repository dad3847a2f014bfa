"""Shared fixtures. Tests that read ../shared/data skip with a clear message without it."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
MOCAP = SHARED / "data" / "mocap"


def require_shared(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not available: {path} is missing (clone beside ../shared)")
    return path


@pytest.fixture(scope="session")
def robot():
    from humi.robot import default_robot

    return default_robot()


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    return require_shared(MOCAP)


SAMPLE_WALK = REPO / "data" / "sample" / "cmu_12_01_walk.bvh"


def free_port_pair() -> int:
    """A loopback TCP port whose next port is free too (the robot's node binds both)."""
    import socket

    for _ in range(50):
        with socket.socket() as a:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
        if port >= 65534:
            continue
        with socket.socket() as b:
            try:
                b.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
        return port
    raise RuntimeError("no free port pair")


def run_cli(*args: str, timeout: float = 900):
    """``humi ARGS`` in a subprocess; asserts success and returns the CompletedProcess."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "humi.cli", *args], capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, f"humi {' '.join(args)} failed:\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="session")
def walk_motions(tmp_path_factory) -> Path:
    """The bundled CMU walk retargeted: a motion directory for the low-level tests."""
    out = tmp_path_factory.mktemp("motions")
    run_cli("retarget", str(SAMPLE_WALK), "--out", str(out / "walk.npz"), timeout=600)
    return out


@pytest.fixture(scope="session")
def lowlevel_chain(walk_motions, tmp_path_factory) -> dict[str, Path]:
    """The low-level chain on the CPU, through the CLI: a 2-iteration teacher, a 2-iteration
    student distilled from it, and the student exported to ONNX."""
    root = tmp_path_factory.mktemp("lowlevel")
    run_cli("train", "lowlevel", "--motions", str(walk_motions), "--num-envs", "16",
            "--max-iterations", "2", "--device", "cpu", "--out", str(root / "teacher"))
    teacher = sorted((root / "teacher").glob("model_*.pt"))[-1]
    run_cli("train", "lowlevel-student", "--teacher", str(teacher), "--motions",
            str(walk_motions), "--num-envs", "16", "--max-iterations", "2", "--device", "cpu",
            "--out", str(root / "student"))
    student = sorted((root / "student").glob("model_*.pt"))[-1]
    export = run_cli("export", "lowlevel", "--checkpoint", str(student), "--out",
                     str(root / "policy.onnx"))
    return {"motions": walk_motions, "teacher": teacher, "teacher_run": root / "teacher",
            "student": student, "student_run": root / "student",
            "policy": root / "policy.onnx", "export_stdout": export.stdout}
