"""Bad input to every command, as a table: the input, the exit status, the words the one-line
error must hold, and the files that must come through untouched (or never appear).

Each case runs the CLI's ``main`` on the case's arguments (the console script's code path);
none may raise a traceback, or write a partial output. One subprocess run checks that the
console script itself ends a bad input with exit 2 and one line.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import shutil
import socket
import subprocess
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, SAMPLE_WALK

SAMPLE = REPO / "data" / "sample" / "session"


@dataclass
class Case:
    argv: list[str]
    words: tuple[str, ...]
    """Words the error line must hold (all of them)."""
    intact: list[Path] = field(default_factory=list)
    """Files whose bytes must not change."""
    absent: list[Path] = field(default_factory=list)
    """Paths that must not exist afterwards."""
    code: int = 2


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _session(tmp: Path, name: str = "s") -> Path:
    out = tmp / name
    shutil.copytree(SAMPLE, out)
    return out


def _edit_meta(session: Path, **changes) -> Path:
    meta = json.loads((session / "session.json").read_text())
    meta.update(changes)
    (session / "session.json").write_text(json.dumps(meta))
    return session


def _video(tmp: Path) -> Path:
    first = sorted((SAMPLE / "videos").rglob("*.MP4"))[0]
    return Path(shutil.copy(first, tmp / first.name))


def _keypoints(tmp: Path) -> Path:
    path = tmp / "k.npz"
    n = 5
    np.savez(path, time=np.arange(n) / 50.0, keypoints=np.array(
        ["pelvis", "left_gripper", "right_gripper", "left_foot", "right_foot"]),
        pos=np.zeros((n, 5, 3)), quat=np.tile([1.0, 0, 0, 0], (n, 5, 1)))
    return path


def _garbage(tmp: Path, name: str) -> Path:
    path = tmp / name
    path.write_bytes(b"not what it claims to be\n" * 4)
    return path


def _motion(tmp: Path, joints: int = 29, nan: bool = False) -> Path:
    """A motion file (mjlab's keys) with ``joints`` joints, optionally with NaNs."""
    out = tmp / "motions"
    out.mkdir(exist_ok=True)
    t, b = 20, 30
    joint_pos = np.zeros((t, joints), np.float32)
    if nan:
        joint_pos[7, 3] = np.nan
    quat = np.tile(np.array([1.0, 0, 0, 0], np.float32), (t, b, 1))
    np.savez(out / "m.npz", fps=np.array([50.0]), joint_pos=joint_pos,
             joint_vel=np.zeros_like(joint_pos), body_pos_w=np.zeros((t, b, 3), np.float32),
             body_quat_w=quat, body_lin_vel_w=np.zeros((t, b, 3), np.float32),
             body_ang_vel_w=np.zeros((t, b, 3), np.float32))
    return out


def _taken_port() -> tuple[socket.socket, int]:
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    return sock, sock.getsockname()[1]


def _dataset(tmp: Path) -> Path:
    from tests.highlevel_data import write_dataset

    write_dataset(tmp / "d.zarr", episodes=2, steps=20)
    return tmp / "d.zarr"


TINY_TRAIN = ["--backbone-kwargs", json.dumps({"img_size": 32, "patch_size": 8, "depth": 1,
                                                "embed_dim": 32, "num_heads": 2}),
              "--image-size", "32", "--down-dims", "32,64", "--batch-size", "4",
              "--num-workers", "0", "--device", "cpu", "--max-steps", "1"]


def output_is_input(tmp: Path) -> list[Case]:
    video, keys, ckpt = _video(tmp), _keypoints(tmp), _garbage(tmp, "student.pt")
    dataset = _dataset(tmp)
    return [
        Case(["telemetry", str(video), "--out", str(video)], ("is the input",), [video]),
        Case(["retarget", str(keys), "--out", str(keys)], ("is the input",), [keys]),
        Case(["export", "lowlevel", "--checkpoint", str(ckpt), "--out", str(ckpt)],
             ("is the input",), [ckpt]),
        *(Case(["export", kind, str(dataset), "--out", str(dataset / "data" / "x")],
               ("is inside the input",), [dataset / "zarr.json"],
               absent=[dataset / "data" / "x"]) for kind in ("lerobot", "openhlm")),
    ]


def unwritable_outputs(tmp: Path) -> list[Case]:
    keys, video, session = _keypoints(tmp), _video(tmp), _session(tmp)
    a_file = _garbage(tmp, "plain-file")
    (tmp / "dir.npz").mkdir()
    return [
        Case(["retarget", str(keys), "--out", str(a_file / "nowhere" / "m.npz")],
             ("cannot write", "is a file, not a directory"), [a_file]),
        Case(["retarget", str(keys), "--out", str(tmp / "dir.npz")], ("is a directory",)),
        Case(["retarget", str(keys), "--out", str(tmp / "m.npz"), "--report",
              str(a_file / "r.json")], ("cannot write", "not a directory"),
             absent=[tmp / "m.npz"]),
        Case(["telemetry", str(video), "--out", str(a_file / "imu.npz")],
             ("cannot write", "not a directory"), [a_file]),
        Case(["sync", "--video", str(video), "--trackers", str(session), "--role",
              "right_gripper", "--plot", str(a_file / "nowhere" / "s.png")],
             ("cannot write", "not a directory"), [a_file]),
        Case(["sync", "--video", str(video), "--trackers", str(session), "--role",
              "right_gripper", "--plot", str(session / "plots" / "s.png")],
             ("inside the input",), absent=[session / "plots"]),
        Case(["gripper-width", str(video), "--out", str(a_file / "w.npz")],
             ("cannot write", "not a directory"), [a_file]),
        Case(["process", str(session), "--out", str(a_file)], ("is a file",), [a_file]),
        Case(["make-sample", str(a_file)], ("is a file",), [a_file]),
        Case(["record", "--source", f"bvh:{SAMPLE_WALK}", "--out", str(a_file / "s"),
              "--duration", "1"], ("cannot write", "not a directory"), [a_file]),
        Case(["export", "lowlevel", "--checkpoint", str(_garbage(tmp, "s.pt")), "--out",
              str(a_file / "nowhere" / "p.onnx")], ("cannot write", "not a directory")),
        Case(["deploy", "lowlevel", "--policy", str(_garbage(tmp, "p.onnx")), "--log",
              str(a_file / "events.jsonl")], ("cannot write", "not a directory")),
    ]


def numbers_out_of_range(tmp: Path) -> list[Case]:
    keys, video = _keypoints(tmp), _video(tmp)
    train = ["train", "highlevel", "--dataset", str(tmp / "d.zarr"), "--out", str(tmp / "r")]
    return [
        Case(["retarget", str(keys), "--out", str(tmp / "m.npz"), "--fps", "1e7"], ("--fps",),
             absent=[tmp / "m.npz"]),
        Case(["retarget", str(keys), "--out", str(tmp / "m.npz"), "--fps", "nan"], ("--fps",)),
        Case(["preview", "--source", f"bvh:{SAMPLE_WALK}", "--port", "-1"], ("--port",)),
        Case(["preview", "--source", f"bvh:{SAMPLE_WALK}", "--port", "70000"], ("--port",)),
        Case(["deploy", "lowlevel", "--policy", "p.onnx", "--port", "-1"], ("--port",)),
        Case(["eval", "hierarchy", "--policy", "p.onnx", "--episodes", "d", "--blind-drift",
              "nan"], ("--blind-drift",)),
        Case([*train, "--image-size", "0"], ("--image-size",)),
        Case([*train, "--checkpoint-every", "0"], ("--checkpoint-every",)),
        Case([*train, "--lr", "-1"], ("--lr",)),
        Case([*train, "--max-steps", "-1"], ("--max-steps",)),
        Case([*train, "--workers", "-1"], ("--workers",)),
        Case(["eval", "highlevel", "--checkpoint", "c.pt", "--dataset", "d", "--windows", "0"],
             ("--windows",)),
        Case(["train", "lowlevel", "--motions", "m", "--num-envs", "0"], ("--num-envs",)),
        Case(["eval", "lowlevel", "--checkpoint", "c.pt", "--motions", "m", "--max-steps",
              "-3"], ("--max-steps",)),
        Case(["gripper-width", str(video), "--out", str(tmp / "w.npz"), "--gripper-id", "-1"],
             ("--gripper-id",)),
        Case(["gripper-width", str(video), "--out", str(tmp / "w.npz"), "--workers", "-2"],
             ("--workers",)),
        Case(["process", str(SAMPLE), "--out", str(tmp / "o"), "--min-feasible-fraction", "2"],
             ("--min-feasible-fraction",), absent=[tmp / "o"]),
    ]


def malformed_sessions(tmp: Path) -> list[Case]:
    roles = _edit_meta(_session(tmp, "roles"), roles=5)
    not_a_map = _session(tmp, "list")
    (not_a_map / "session.json").write_text("[1, 2]")
    events = _session(tmp, "events")
    with open(events / "episodes.jsonl", "a") as f:
        f.write('garbage line\n{"event": "start", "episode": 9, "time": 1.0}\n')
    backwards = _session(tmp, "backwards")
    with open(backwards / "episodes.jsonl", "a") as f:
        f.write('{"event": "start", "episode": 9, "time": 5.0}\n'
                '{"event": "stop", "episode": 9, "time": 4.0}\n')
    empty = _session(tmp, "empty")
    (empty / "trackers" / "pelvis.bin").write_bytes(b"")
    no_roles = _session(tmp, "no-roles")
    meta = json.loads((no_roles / "session.json").read_text())
    del meta["roles"]
    (no_roles / "session.json").write_text(json.dumps(meta))
    dtype = _edit_meta(_session(tmp, "dtype"), record_dtype=[["time", "<f4", []]])
    plain = _session(tmp, "plain")
    far = _session(tmp, "far")
    (far / "episodes.jsonl").write_text(
        '{"event": "start", "episode": 1, "time": 1797240620.15, "label": "walk"}\n'
        '{"event": "stop", "episode": 1, "time": 2797240620.15}\n')
    return [
        Case(["retarget", str(far), "--out", str(tmp / "r")], ("no complete, accepted",),
             [far / "session.json"], absent=[tmp / "r"]),
        Case(["process", str(far), "--out", str(tmp / "far-ds")],
             ("no episode was kept", "no dataset was written"), [far / "session.json"],
             absent=[tmp / "far-ds" / "highlevel.zarr", tmp / "far-ds" / "motions"]),
        *(Case([*cmd, str(no_roles)], ('no "roles"', "incomplete"), [no_roles / "session.json"])
          for cmd in (["session", "info"], ["calibrate"])),
        *(Case([*cmd, str(dtype)], ('"record_dtype"', "cannot be read"),
               [dtype / "session.json"]) for cmd in (["session", "info"], ["calibrate"])),
        Case(["calibrate", "robot", "--standing", "1:2"],
             ("--standing", "only for humi calibrate SESSION")),
        Case(["calibrate", str(plain), "--mount=0,0,0,0,0,0", "--seconds", "0.5"],
             ("--mount", "--seconds", "only for humi calibrate robot"),
             [plain / "session.json"]),
        *(Case([*cmd, str(roles), *rest], ('"roles"',), [roles / "session.json"])
          for cmd, rest in ((["session", "info"], []), (["calibrate"], []),
                            (["process"], ["--out", str(tmp / "o1")]))),
        Case(["record", "--source", f"replay:{roles}", "--out", str(tmp / "o2"), "--duration",
              "1"], ('"roles"',), absent=[tmp / "o2"]),
        Case(["session", "info", str(not_a_map)], ("not a session description",)),
        Case(["session", "info", str(events)], ("episodes.jsonl:", "not a JSON event")),
        Case(["process", str(backwards), "--out", str(tmp / "o3")], ("before it starts",),
             absent=[tmp / "o3"]),
        Case(["record", "--source", f"replay:{empty}", "--out", str(tmp / "o4"), "--duration",
              "1"], ("fewer than two samples", "pelvis"), absent=[tmp / "o4"]),
    ]


def bad_models_and_files(tmp: Path) -> list[Case]:
    dataset = _dataset(tmp)
    calibration = tmp / "c.json"
    calibration.write_text(json.dumps({"gripper_id": 0, "closed_raw": 0.08, "open_raw": 0.03}))
    train = ["train", "highlevel", "--dataset", str(dataset), *TINY_TRAIN]
    from tests.highlevel_data import write_dataset

    write_dataset(tmp / "empty.zarr", episodes=0, steps=20)
    empty = ["train", "highlevel", "--dataset", str(tmp / "empty.zarr"), *TINY_TRAIN]
    return [
        Case([*empty, "--out", str(tmp / "r0"), "--random-init"], ("no episode to train on",),
             absent=[tmp / "r0"]),
        Case([*train, "--out", str(tmp / "r1"), "--backbone", "no_such_net", "--random-init"],
             ("not a timm model",), absent=[tmp / "r1"]),
        Case([*train, "--out", str(tmp / "r2"), "--backbone", "vit_tiny_patch16_224",
              "--backbone-weights", str(_garbage(tmp, "w.pth"))], ("not weights for",),
             absent=[tmp / "r2"]),
        Case(["gripper-width", str(_video(tmp)), "--out", str(tmp / "w.npz"), "--calibration",
              str(calibration)], ("not above the closed",), [calibration],
             absent=[tmp / "w.npz"]),
    ]


def other_commands(tmp: Path) -> list[Case]:
    video, session, a_file = _video(tmp), _session(tmp), _garbage(tmp, "plain")
    keys = tmp / "keys"
    (keys / "allowed").mkdir(parents=True)
    allowed = keys / "allowed" / "workstation.key"
    allowed.write_text("a key a robot trusts\n")
    motions = tmp / "motions"
    motions.mkdir()
    kept = motions / "episode_0001.npz"
    kept.write_bytes(b"an earlier import\n")
    (tmp / "ik").mkdir()
    a_file.with_suffix(".npz").write_bytes(b"an earlier motion\n")
    nul = tmp / "prompts.txt"
    nul.write_bytes(b"pick up the ring\n" + b"\x00" * 4096 + b"\n")
    return [
        Case(["deploy", "keys", "--out", str(keys)], ("is not empty", "never overwrites"),
             [allowed]),
        Case(["record", "--source", f"bvh:{SAMPLE_WALK}", "--out", str(tmp / "p"),
              "--duration", "1", "--prompt-file", str(nul)],
             ("line 2", "control character"), [nul], absent=[tmp / "p"]),
        Case(["import", "humi-ik", str(tmp / "ik"), "--out", str(motions)], ("is not empty",),
             [kept]),
        Case(["gripper-calibrate", str(video), "--out", str(a_file / "nowhere" / "c.json")],
             ("cannot write", "not a directory"), [a_file]),
        Case(["session", "add-videos", str(session), str(tmp / "no-card")], ("not a folder",),
             [session / "session.json"]),
        Case(["deploy", "highlevel", "--oracle", str(tmp / "none.npz"), "--robot",
              "tcp://127.0.0.1:6000"], ("no such file",)),
        Case(["deploy", "highlevel", "--oracle", str(tmp / "none.npz"), "--robot",
              "tcp://127.0.0.1:70000"], ("70000",)),
        Case(["deploy", "keys", "--out", str(a_file)], ("is a file",), [a_file]),
        Case(["export", "lerobot", str(tmp / "dataset"), "--layout", "theirs", "--out",
              str(tmp / "lr")], ("--layout", "'theirs'", "openhlm"), absent=[tmp / "lr"]),
        Case(["session", "add-videos", str(session), str(tmp), "--camera-utc-offset",
              "+99:99"], ("--camera-utc-offset", "'+99:99'", "out of range"),
             [session / "session.json"]),
        Case(["session", "add-videos", str(session), str(tmp), "--camera-utc-offset",
              "Mars/Olympus"], ("'Mars/Olympus'", "IANA"), [session / "session.json"]),
        Case(["gripper-width", str(video), "--out", str(tmp / "w.npz"), "--gripper-id", "99"],
             ("gripper 99", "not in DICT_4X4_50", "--gripper-id"), absent=[tmp / "w.npz"]),
        Case(["gripper-width", str(video), "--out", str(tmp / "w.npz"), "--gripper-id", "3"],
             ("no finger tag of gripper 3", "--gripper-id"), absent=[tmp / "w.npz"]),
        Case(["gripper-width", str(video), "--out", str(tmp / "w.npz"), "--plot",
              "/proc/humi.png"], ("cannot write /proc/humi.png", "takes no new file"),
             absent=[tmp / "w.npz"]),
        Case(["eval", "sim2sim", "--policy", str(tmp / "p.onnx"), "--motions", str(tmp),
              "--video", "/proc/humi.mp4"], ("cannot write /proc/humi.mp4",)),
        # An existing file is replaced only with --force.
        Case(["telemetry", str(video), "--out", str(a_file)], ("exists", "--force"), [a_file]),
        Case(["gripper-width", str(video), "--out", str(tmp / "new.npz"), "--plot",
              str(a_file)], ("exists", "--force"), [a_file], absent=[tmp / "new.npz"]),
        Case(["retarget", str(SAMPLE_WALK), "--out", str(a_file.with_suffix(".npz"))],
             ("exists", "--force"), [a_file.with_suffix(".npz")]),
        Case(["export", "lowlevel", "--checkpoint", str(tmp / "s.pt"), "--out", str(a_file)],
             ("exists", "--force"), [a_file]),
    ]


def serving(tmp: Path) -> list[Case]:
    return [
        Case(["preview", "--source", f"bvh:{SAMPLE_WALK}", "--host", "999.1.1.1"],
             ("--host", "not an address")),
    ]


TABLES: dict[str, Callable[[Path], list[Case]]] = {
    "output is input": output_is_input, "unwritable outputs": unwritable_outputs,
    "numbers out of range": numbers_out_of_range, "malformed sessions": malformed_sessions,
    "bad models and files": bad_models_and_files, "other commands": other_commands,
    "serving": serving}


def _run(case: Case) -> subprocess.CompletedProcess:
    """``humi ARGV`` through the CLI's own ``main`` in this process (the same code path as the
    console script, without an interpreter start per case); what it printed on stderr."""
    from humi.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(case.argv)
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
        except Exception:  # a traceback is what the case must never produce
            traceback.print_exc(file=err)
            code = -1
    return subprocess.CompletedProcess(case.argv, code, "", err.getvalue())


def _check(case: Case, proc: subprocess.CompletedProcess, before: dict[Path, str]) -> None:
    what = f"humi {' '.join(case.argv)}"
    assert proc.returncode == case.code, f"{what}: exit {proc.returncode}\n{proc.stderr[-2000:]}"
    assert "Traceback" not in proc.stderr, f"{what}:\n{proc.stderr[-3000:]}"
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, f"{what}: expected one error line:\n{proc.stderr[-2000:]}"
    for word in case.words:
        assert word in errors[0], f"{what}: {word!r} not in {errors[0]!r}"
    for path, digest in before.items():
        assert _digest(path) == digest, f"{what} changed {path}"
    for path in case.absent:
        assert not path.exists(), f"{what} left {path}"


@pytest.mark.parametrize("table", list(TABLES))
def test_bad_input_gets_one_line_and_loses_nothing(table, tmp_path):
    for case in TABLES[table](tmp_path):
        before = {p: _digest(p) for p in case.intact}
        _check(case, _run(case), before)


def test_a_taken_port_is_refused_not_moved(tmp_path):
    """viser would move to the next free port; a user expects the one they asked for."""
    sock, port = _taken_port()
    with sock:
        for argv in (["preview", "--source", f"bvh:{SAMPLE_WALK}", "--port", str(port)],
                     ["demo", "--out", str(tmp_path / "o"), "--port", str(port)]):
            case = Case(argv, ("cannot serve", str(port)), absent=[tmp_path / "o"])
            _check(case, _run(case), {})


def test_a_torn_last_record_is_dropped_with_a_warning(tmp_path):
    session = _session(tmp_path)
    with open(session / "trackers" / "pelvis.bin", "ab") as f:
        f.write(b"\x01\x02\x03")
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "session", "info", str(session)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "pelvis.bin: the last 3 bytes are not a whole record" in proc.stderr


def test_training_and_sim2sim_refuse_motions_for_another_robot(lowlevel_chain, tmp_path):
    for path in ("a", "b", "c"):
        (tmp_path / path).mkdir()
    cases = [
        Case(["eval", "sim2sim", "--policy", str(lowlevel_chain["policy"]), "--motions",
              str(_motion(tmp_path / "a", joints=23))], ("23 joints per frame", "29")),
        Case(["eval", "sim2sim", "--policy", str(lowlevel_chain["policy"]), "--motions",
              str(_motion(tmp_path / "b", nan=True))], ("joint_pos is not finite from frame 7",)),
        Case(["train", "lowlevel", "--motions", str(_motion(tmp_path / "c", joints=23)),
              "--num-envs", "2", "--max-iterations", "1", "--device", "cpu", "--out",
              str(tmp_path / "run")], ("23 joints per frame",)),
        Case(["train", "lowlevel-student", "--teacher", str(_garbage(tmp_path, "t.pt")),
              "--motions", str(lowlevel_chain["motions"]), "--num-envs", "2",
              "--max-iterations", "1", "--device", "cpu", "--out", str(tmp_path / "s")],
             ("not a Humi-Tracking-G1 teacher checkpoint",)),
        # An existing run is never trained over (teacher without --resume, student at all).
        Case(["train", "lowlevel", "--motions", str(lowlevel_chain["motions"]), "--num-envs",
              "2", "--max-iterations", "1", "--device", "cpu", "--seed", "7", "--out",
              str(lowlevel_chain["teacher_run"])], ("is not empty", "--resume"),
             intact=[lowlevel_chain["teacher"]]),
        Case(["train", "lowlevel-student", "--teacher", str(lowlevel_chain["teacher"]),
              "--motions", str(lowlevel_chain["motions"]), "--num-envs", "2",
              "--max-iterations", "1", "--device", "cpu", "--out",
              str(lowlevel_chain["student_run"])], ("is not empty",),
             intact=[lowlevel_chain["student"]]),
        # The calibration never replaces the policy it reads.
        Case(["calibrate", "robot", "--policy", str(lowlevel_chain["policy"]), "--out",
              str(lowlevel_chain["policy"])], ("is the input",),
             intact=[lowlevel_chain["policy"]]),
    ]
    for case in cases:
        before = {path: _digest(path) for path in case.intact}
        _check(case, _run(case), before)


def test_the_console_script_ends_bad_input_with_one_line(tmp_path):
    keys = _keypoints(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "retarget", str(keys), "--out",
                           str(keys)], capture_output=True, text=True, timeout=120)
    case = Case([], ("is the input",))
    _check(case, proc, {})


def test_missing_output_folders_are_made_and_removed_again_on_failure(tmp_path):
    """``mkdir -p`` for every output: a missing parent is made; a command that then fails
    leaves none of the folders it made."""
    from humi.cli import main

    keys, video = _keypoints(tmp_path), _video(tmp_path)
    assert main(["telemetry", str(video), "--out", str(tmp_path / "a" / "b" / "imu.npz")]) == 0
    assert (tmp_path / "a" / "b" / "imu.npz").is_file()
    assert main(["retarget", str(keys), "--out", str(tmp_path / "c" / "m.npz"), "--quiet",
                 "--no-collision"]) == 0
    assert (tmp_path / "c" / "m.npz").is_file()
    garbage = _garbage(tmp_path, "broken.npz")
    assert main(["retarget", str(garbage), "--out", str(tmp_path / "d" / "e" / "m.npz"),
                 "--quiet"]) == 2
    assert not (tmp_path / "d").exists()


def test_a_card_given_twice_adds_each_recording_once_and_a_present_one_writes_nothing(
        tmp_path):
    """``humi session add-videos S CARD CARD`` (the same card twice, or a copy of it beside
    it): each recording once, the copy's files skipped saying why; then the same card again:
    every recording is already there, exit 2, and session.json is not rewritten."""
    session = _session(tmp_path)
    card = tmp_path / "card"
    shutil.copytree(session / "videos" / "C3441325107001", card)
    shutil.copytree(card, tmp_path / "copy")
    shutil.rmtree(session / "videos")
    meta = json.loads((session / "session.json").read_text())
    meta["recordings"], meta["skipped_videos"] = [], []
    (session / "session.json").write_text(json.dumps(meta))
    base = ["session", "add-videos", str(session), "--role", "left_gripper"]
    twice = _run(Case([*base, str(card), str(card), str(tmp_path / "copy")], ()))
    assert twice.returncode == 0, twice.stderr
    from humi.capture.session import Session

    names = [r.name for r in Session.open(session).recordings]
    assert names == ["C3441325107001/GX010001", "C3441325107001/GX010002",
                     "C3441325107001/GX010003"]
    assert Session.open(session).recordings[1].chapters == (
        "C3441325107001/GX010002.MP4", "C3441325107001/GX020002.MP4")
    skipped = json.loads((session / "session.json").read_text())["skipped_videos"]
    assert len(skipped) == 4 and all("given twice" in s["reason"] for s in skipped)
    _check(Case([*base, str(card)], ("no recording was added",)), _run(
        Case([*base, str(card)], ())), {session / "session.json": _digest(
            session / "session.json")})


def test_session_info_counts_finite_poses_and_names_missing_videos(tmp_path):
    """A stream of NaN positions flagged valid is not "100% valid"; a recording whose files
    are gone is named as missing, not listed as present."""
    from humi.capture.session import RECORD

    session = _session(tmp_path)
    stream = session / "trackers" / "left_foot.bin"
    records = np.frombuffer(stream.read_bytes(), dtype=RECORD).copy()
    records["pos"][: len(records) // 2] = np.nan
    stream.write_bytes(records.tobytes())
    gone = session / "videos" / "C3441325107002" / "GX010003.MP4"
    gone.unlink()
    proc = _run(Case(["session", "info", str(session)], ()))
    assert proc.returncode == 0, proc.stderr
    from humi.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["session", "info", str(session)]) == 0
    line = next(x for x in out.getvalue().splitlines() if x.strip().startswith("left_foot"))
    assert " 50.0% valid" in line and "flagged valid 100.0%" in line, line
    assert "MISSING C3441325107002/GX010003.MP4" in out.getvalue()
    with contextlib.redirect_stdout(out := io.StringIO()):
        main(["session", "info", str(session), "--json"])
    info = json.loads(out.getvalue())
    assert info["roles"]["pelvis"]["valid_fraction"] == 1.0
    assert [r["missing_files"] for r in info["recordings"] if r["missing_files"]] == [
        ["C3441325107002/GX010003.MP4"]]
