"""Shared fixtures. Tests that read ../shared/data skip with a clear message without it."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One thread of math per worker (and per command a test starts): the workers already
    # fill the cores, and humi's test models are too small to gain from more; two workers
    # of two threads each on two cores slow every training down.
    for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_name, "1")

pytest_plugins = ["tests.fixtures.sample"]
"""Fixtures several modules read, in their own modules (the processed sample)."""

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


def wait_for(predicate, timeout: float) -> bool:
    """Poll ``predicate`` every 20 ms until it holds (True) or ``timeout`` s pass (False)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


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


def run_main(*argv) -> tuple[int, str, str]:
    """``humi ARGV`` through the CLI's main in this process (torch, timm, lerobot and mjlab
    imported once per test worker, not once per command): exit status, stdout, stderr."""
    import contextlib
    import io

    from humi.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exit_:  # argparse's usage errors end the process: status 2
            code = exit_.code if isinstance(exit_.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def run_ok(*argv) -> str:
    """``humi ARGV`` through :func:`run_main`; asserts success and returns what it printed."""
    code, out, err = run_main(*argv)
    assert code == 0, f"humi {' '.join(map(str, argv))} failed ({code}):\n{(out + err)[-3000:]}"
    return out


def run_cli(*args: str, timeout: float = 900):
    """``humi ARGS`` in a subprocess; asserts success and returns the CompletedProcess."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "humi.cli", *args], capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, f"humi {' '.join(args)} failed:\n{proc.stderr[-3000:]}"
    return proc


def built_once(tmp_path_factory, name: str, build):
    """``build(folder)`` run once for the whole test run, by whichever pytest-xdist worker
    asks first, into a folder all workers share; the others wait on a file lock and read
    what it returned (pytest-xdist's pattern for a session fixture that must run once: a
    worker that waits gives up no more than it would spend building the same thing itself).
    What ``build`` returns must pickle; what it writes is read only to its users. A build
    that fails is retried by the next worker that asks, so each reports the failure."""
    import pickle

    from filelock import FileLock

    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the run's folder, above each worker's own
    folder, done = base / name, base / f"{name}.pickle"
    with FileLock(str(base / f"{name}.lock")):
        if done.exists():
            return pickle.loads(done.read_bytes())
        shutil.rmtree(folder, ignore_errors=True)  # what a failed build left
        folder.mkdir()
        result = build(folder)
        done.write_bytes(pickle.dumps(result))
        return result


@pytest.fixture(scope="session")
def walk_motions(tmp_path_factory) -> Path:
    """The bundled CMU walk retargeted: a motion directory for the low-level tests (read
    only: built once for all workers)."""

    def build(out: Path) -> dict:
        run_cli("retarget", str(SAMPLE_WALK), "--out", str(out / "walk.npz"), timeout=600)
        return {"motions": out}

    return built_once(tmp_path_factory, "walk_motions", build)["motions"]


@pytest.fixture(scope="session")
def lowlevel_chain(walk_motions, tmp_path_factory) -> dict[str, Path]:
    """The low-level chain on the CPU, through the CLI's ``main`` in this process (mjlab is
    imported once, not once per command): a 2-iteration teacher, a 2-iteration student
    distilled from it, and the student exported to ONNX. Read only: built once for all
    workers."""

    def build(root: Path) -> dict:
        run_ok("train", "lowlevel", "--motions", str(walk_motions), "--num-envs", "16",
             "--max-iterations", "2", "--device", "cpu", "--out", str(root / "teacher"))
        teacher = sorted((root / "teacher").glob("model_*.pt"))[-1]
        run_ok("train", "lowlevel-student", "--teacher", str(teacher), "--motions",
             str(walk_motions), "--num-envs", "16", "--max-iterations", "2", "--device", "cpu",
             "--out", str(root / "student"))
        student = sorted((root / "student").glob("model_*.pt"))[-1]
        export = run_ok("export", "lowlevel", "--checkpoint", str(student), "--out",
                      str(root / "policy.onnx"))
        return {"motions": walk_motions, "teacher": teacher, "teacher_run": root / "teacher",
                "student": student, "student_run": root / "student",
                "policy": root / "policy.onnx", "export_stdout": export}

    return built_once(tmp_path_factory, "lowlevel_chain", build)


PEER = SHARED / "peers" / "openhlm"
"""The public HuMI pipeline's own code (OpenHLM's src/HuMI4OpenHLM and openpi4OpenHLM)."""
PEER_PYTHON = REPO / ".venv-openhlm" / "bin" / "python"
"""Their virtualenv, with their dependencies (``make .venv-openhlm/.installed``)."""
PEER_DRIVERS = Path(__file__).parent / "peers"
TWIST2 = SHARED / "peers" / "twist2"
"""TWIST2's released tracker and the code that drives it."""
TWIST2_RELEASE = TWIST2 / "assets" / "ckpts" / "twist2_1017_20k.onnx"
OPENPI_PYTHON = REPO / ".venv-openpi" / "bin" / "python"
"""The virtualenv of their openpi conversion (lerobot, torch): ``make .venv-openpi/.installed``."""


def _stand_in_stl(path: Path, half: tuple[float, float, float] = (0.04, 0.03, 0.05)) -> None:
    """A binary STL box (MuJoCo reads binary STL only), for a mesh with no public copy."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    body = b"".join(struct.pack("<12fH", 0, 0, 0, *corners[a], *corners[b], *corners[c], 0)
                    for a, b, c in faces)
    path.write_bytes(b"humi stand-in".ljust(80, b" ") + struct.pack("<I", len(faces)) + body)


@pytest.fixture(scope="session")
def peer(tmp_path_factory) -> Path:
    """A working folder for their code: their ``g1_description`` with mjlab's G1 meshes
    (the same Unitree files) and a stand-in for the two UMI gripper meshes, which have no
    public copy. Skips with a message where ../shared or their virtualenv is absent."""
    require_shared(PEER)
    if not PEER_PYTHON.exists():
        pytest.skip(f"their virtualenv is missing: {PEER_PYTHON} (make .venv-openhlm/.installed)")
    from humi.robot.g1 import mjlab_g1_xml_path

    work = tmp_path_factory.mktemp("openhlm")
    description = work / "g1_description"
    shutil.copytree(PEER / "src" / "HuMI4OpenHLM" / "g1_description", description)
    meshes = description / "meshes"
    meshes.mkdir(exist_ok=True)
    for stl in (mjlab_g1_xml_path().parent / "assets").glob("*.STL"):
        (meshes / stl.name).symlink_to(stl)
    for side in ("left", "right"):
        _stand_in_stl(meshes / f"{side}_umi_gripper.STL")
    return work


def run_peer(peer: Path, driver: str, *args: str, timeout: float = 180,
             python: Path = PEER_PYTHON) -> dict:
    """``driver`` (a file of tests/peers) in their virtualenv (``python``: the HuMI
    pipeline's, or ``OPENPI_PYTHON``), in their working folder: what it printed after
    ``RESULT``, as JSON."""
    if not python.exists():
        pytest.skip(f"their virtualenv is missing: {python} (make test builds it)")
    proc = subprocess.run([str(python), str(PEER_DRIVERS / driver), str(PEER), *args],
                          cwd=peer, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-4000:]
    results = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert results, proc.stdout[-4000:] + proc.stderr[-4000:]
    return json.loads(results[-1].removeprefix("RESULT "))
