"""A dataset of several sessions (humi process S1 S2 ... --out DATASET): each session with its
own calibration and cameras, episodes numbered over the dataset, a session added later
computed alone, one taken out by --remove, and the bad input a lab meets."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from humi.capture.session import Session
from humi.datasets import HighLevelDataset, Motion
from humi.errors import HumiError
from humi.process.config import ProcessConfig
from humi.process.session_set import process_sessions, read_sessions
from humi.synthetic.config import SampleConfig
from humi.synthetic.sample_session import build_sample_session
from tests.conftest import REPO, run_cli, run_main

BVH = REPO / "data/sample/cmu_12_01_walk.bvh"
# One worker builds the lab's sessions and their dataset once, for every test here.
pytestmark = pytest.mark.xdist_group("session_set")
CONFIG = ProcessConfig(workers=1, progress=False)
"""One process per session: the suite's other worker has the other core."""


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Three one-episode days: the second with another prompt and its grippers' fingers 4 mm
    further apart (a rebuilt gripper, same cameras), the third added later."""
    root = tmp_path_factory.mktemp("lab")
    made = {}
    for name, config in (("day1", SampleConfig(episodes=1, seed=1, chapter_episode=0)),
                         ("day2", SampleConfig(episodes=1, seed=2, chapter_episode=0,
                                               prompt="stroll", closed_separation=0.034)),
                         ("day3", SampleConfig(episodes=1, seed=3, chapter_episode=0))):
        build_sample_session(root / name, BVH, config)
        made[name] = root / name
    return made


@pytest.fixture(scope="module")
def two_then_three(sessions, tmp_path_factory):
    out = tmp_path_factory.mktemp("dataset") / "lab"
    first = process_sessions([sessions["day1"], sessions["day2"]], out, CONFIG)
    zarr_before = HighLevelDataset(out / "highlevel.zarr").num_episodes
    second = process_sessions([sessions["day1"], sessions["day2"], sessions["day3"]], out,
                              CONFIG)
    return out, first, zarr_before, second


def test_two_sessions_merge_with_unique_episodes_and_a_third_is_computed_alone(two_then_three):
    out, first, zarr_before, second = two_then_three
    assert [s.name for s in first.sessions] == ["day1", "day2"] and zarr_before == 2
    assert [(e["episode"], e["session"], e["session_episode"]) for e in first.kept] == [
        (1, "day1", 1), (2, "day2", 1)]
    # Each session has its own calibration: the cameras share serials across the days, and
    # day 2's rebuilt gripper is reported, each day's widths calibrated on its own.
    assert any("camera C3441325107001" in n and "day1" in n and "day2" in n
               for n in first.notes)
    # Adding day 3: only it computes; the two others come from their caches.
    steps = {s.name: (s.result.computed_steps, s.result.computed_episodes)
             for s in second.sessions}
    assert steps["day1"] == (0, 0) and steps["day2"] == (0, 0) and steps["day3"][0] > 0
    ds = HighLevelDataset(out / "highlevel.zarr")
    assert ds.num_episodes == 3
    infos = [ds.episode_info(e) for e in range(3)]
    assert [(i["session"], i["session_episode"]) for i in infos] == [
        ("day1", 1), ("day2", 1), ("day3", 1)]
    assert [ds.prompt(e) for e in range(3)] == ["walk 1", "stroll 1", "walk 1"]
    # Each episode keeps its own demonstrator's keypoint convention.
    scales = {i["session"]: i["keypoints_convention"]["frame"] for i in infos}
    assert set(scales.values()) == {"robot"}
    sources = list(ds.group.attrs["sources"])
    assert len(set(sources)) == 3 and all("#1" in s for s in sources)
    motions = sorted(p.name for p in (out / "motions").glob("*.npz"))
    assert motions == ["day1_episode_0001.npz", "day2_episode_0001.npz",
                       "day3_episode_0001.npz"]
    assert Motion.load(out / "motions" / "day2_episode_0001.npz").prompt == "stroll 1"
    # The merged zarr holds what each session's own part holds.
    own = HighLevelDataset(out / "sessions" / "day2" / "highlevel.zarr")
    np.testing.assert_array_equal(ds.episode(1, "joint_pos"), own.episode(0, "joint_pos"))
    np.testing.assert_array_equal(ds.episode(1, "camera0_rgb"), own.episode(0, "camera0_rgb"))
    assert [s["name"] for s in read_sessions(out)] == ["day1", "day2", "day3"]
    page = (out / "report" / "index.html").read_text()
    assert "3 episode(s) kept" in page and all(f"<h2>day{i}</h2>" in page for i in (1, 2, 3))
    assert "sessions/day3/report/index.html" in page


def test_bad_input_on_a_dataset_of_sessions(two_then_three, sessions, tmp_path):
    out = two_then_three[0]
    before = sorted(p.name for p in (out / "motions").iterdir())
    # The same session twice.
    with pytest.raises(HumiError, match="given twice"):
        process_sessions([sessions["day1"], sessions["day1"]], tmp_path / "x", CONFIG)
    # A session left out without --remove: refused, nothing changes.
    with pytest.raises(HumiError, match=r"holds sessions \['day3'\] that are not given"):
        process_sessions([sessions["day1"], sessions["day2"]], out, CONFIG)
    with pytest.raises(HumiError, match="not a session of"):
        process_sessions([sessions["day1"]], out, CONFIG, remove=("day9",))
    assert sorted(p.name for p in (out / "motions").iterdir()) == before
    # A session that fails entirely (not calibrated): reported, the other merged.
    broken = tmp_path / "day4"
    shutil.copytree(sessions["day3"], broken)
    meta = json.loads((broken / "session.json").read_text())
    meta["calibration"] = {}
    (broken / "session.json").write_text(json.dumps(meta))
    other = tmp_path / "two"
    result = process_sessions([sessions["day1"], broken], other, CONFIG)
    assert [e["session"] for e in result.kept] == ["day1"]
    failed = next(s for s in result.sessions if s.name == "day4")
    assert "no tracker calibration" in failed.error
    assert "no tracker calibration" in (other / "report" / "index.html").read_text()


def test_remove_takes_a_session_out_by_command(two_then_three, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(two_then_three[0], out)
    sessions = {s["name"]: s["path"] for s in read_sessions(out)}
    proc = run_cli("process", sessions["day1"], sessions["day3"], "--out", str(out),
                   "--remove", "day2", "--workers", "1", "--no-progress")
    assert "removed day2" in proc.stdout
    assert "episode 2 (day3 episode 1) kept" in proc.stdout
    ds = HighLevelDataset(out / "highlevel.zarr")
    assert [ds.episode_info(e)["session"] for e in range(ds.num_episodes)] == ["day1", "day3"]
    assert not (out / "sessions" / "day2").exists()
    assert not (out / "motions" / "day2_episode_0001.npz").exists()
    assert Session.open(sessions["day2"]).episodes  # the session itself is untouched


TINY = ["--backbone", "vit_tiny_patch16_224", "--random-init", "--backbone-kwargs",
        '{"img_size": 32, "patch_size": 8, "depth": 1, "embed_dim": 32, "num_heads": 2}',
        "--image-size", "32", "--down-dims", "32,64,128", "--batch-size", "8",
        "--num-workers", "0", "--device", "cpu", "--epochs", "1", "--no-progress"]


def test_highlevel_training_over_two_datasets_reads_both(two_then_three, tmp_path):
    """Two sessions' datasets with different prompts train together: the episodes numbered
    through both, each prompt carried into the checkpoint, the normalisers fitted over both;
    a dataset whose image view differs is refused in one line."""
    import torch

    from humi.highlevel import ActionConfig
    from humi.highlevel.samples import PolicyDataset

    out = two_then_three[0]
    a, b = (str(out / "sessions" / d / "highlevel.zarr") for d in ("day1", "day2"))
    code, printed, err = run_main("train", "highlevel", "--dataset", a, b, "--out",
                               tmp_path / "run", "--max-steps", "2", "--val-fraction", "0", *TINY)
    assert code == 0 and "trained 2 steps" in printed, err
    state = torch.load(tmp_path / "run" / "checkpoints" / "latest.pt", weights_only=False)
    assert state["dataset"] == [a, b] and state["train_episodes"] == [0, 1]
    assert [(p["dataset"], p["prompt"]) for p in state["episode_prompts"]] == [
        (a, "walk 1"), (b, "stroll 1")]
    both = PolicyDataset([a, b], ActionConfig())
    one = PolicyDataset([a], ActionConfig())
    assert both.data.num_episodes == 2 and len(both) == len(one) + len(PolicyDataset(
        [b], ActionConfig()))
    np.testing.assert_allclose(state["action_norm"]["offset"], both.action_norm.state()["offset"])
    assert not np.allclose(state["action_norm"]["offset"], one.action_norm.state()["offset"])
    # A dataset processed with another image view: refused, naming what differs.
    import zarr

    odd = tmp_path / "odd.zarr"
    shutil.copytree(b, odd)
    group = zarr.open_group(str(odd), mode="r+")
    group.attrs["image"] = {**group.attrs["image"], "fov_deg": 1.0}
    code, _, err = run_main("train", "highlevel", "--dataset", a, odd, "--out", tmp_path / "run2",
                         "--max-steps", "1", *TINY)
    assert code == 2 and "its image" in err and "differs from" in err
    assert len(err.strip().splitlines()) == 1, err


def test_highlevel_training_under_torchrun_averages_and_writes_one_checkpoint(two_then_three,
                                                                             tmp_path):
    """Two processes on this machine (CPU, gloo): each trains on half the windows, the
    gradients are averaged (the weights end equal on both ranks: checked by the run), rank 0
    alone writes the one checkpoint."""
    import subprocess
    import sys

    out = two_then_three[0]
    torchrun = Path(sys.executable).parent / "torchrun"
    run = tmp_path / "ddp"
    proc = subprocess.run(
        [str(torchrun), "--nproc-per-node", "2", "--master-port", "29531", "-m", "humi.cli",
         "train", "highlevel", "--dataset", str(out / "highlevel.zarr"), "--out", str(run),
         "--max-steps", "2", "--val-fraction", "0", *TINY],
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranks = sorted(re.findall(r"rank (\d) of 2 \(weights equal on every rank\)", proc.stdout))
    assert ranks == ["0", "1"], proc.stdout
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["latest.pt"]


def test_lowlevel_training_over_two_motion_folders(two_then_three, tmp_path):
    out = two_then_three[0]
    a, b = (out / "sessions" / d / "motions" for d in ("day1", "day3"))
    code, _, err = run_main("train", "lowlevel", "--motions", a, b, "--out", tmp_path / "teacher",
                         "--num-envs", "2", "--max-iterations", "1", "--device", "cpu")
    assert code == 0, err
    links = sorted(p.name for p in (tmp_path / "teacher" / "motions").iterdir())
    assert links == ["00000_day1_episode_0001.npz", "00001_day3_episode_0001.npz"]
    assert list((tmp_path / "teacher").glob("model_*.pt"))
    with pytest.raises(HumiError, match="given twice"):
        from humi.datasets import MotionLibrary

        MotionLibrary([a, a])


def test_exports_of_a_dataset_of_sessions_keep_each_episodes_session(two_then_three, tmp_path):
    out = two_then_three[0]
    code, printed, err = run_main("export", "openhlm", out, "--out", tmp_path / "final_data")
    assert code == 0 and all(f"(day{i} episode 1)" in printed for i in (1, 2, 3)), err
    code, _, err = run_main("export", "lerobot", out, "--out", tmp_path / "lerobot")
    assert code == 0, err
    lines = (tmp_path / "lerobot" / "meta" / "humi_episodes.jsonl").read_text().splitlines()
    assert [(json.loads(x)["episode_index"], json.loads(x)["session"]) for x in lines] == [
        (0, "day1"), (1, "day2"), (2, "day3")]


def test_a_session_failing_later_keeps_its_episodes_in_the_dataset(two_then_three, sessions,
                                                                    tmp_path):
    """Day 2 cannot be processed any more (its calibration lost): the dataset keeps day 2's
    episodes from its last run, with a warning, rather than shrinking."""
    out = tmp_path / "copy"
    shutil.copytree(two_then_three[0], out)
    broken = tmp_path / "moved" / "day2"
    shutil.copytree(sessions["day2"], broken)
    meta = json.loads((broken / "session.json").read_text())
    meta["calibration"] = {}
    (broken / "session.json").write_text(json.dumps(meta))
    result = process_sessions([sessions["day1"], broken, sessions["day3"]], out, CONFIG)
    assert [e["session"] for e in result.kept] == ["day1", "day2", "day3"]
    assert any("day2" in n and "stay" in n for n in result.notes)
    assert HighLevelDataset(out / "highlevel.zarr").num_episodes == 3


def test_names_read_or_made_are_checked_and_a_run_that_fails_everywhere_changes_nothing(
        two_then_three, sessions, tmp_path):
    """Issue 36's rows: a sessions.json naming a session ``../../victim`` is refused before
    anything is deleted; two sessions whose folders end alike are refused whatever their
    order; a run in which every session fails exits non-zero and leaves sessions.json and
    the dataset as they were."""
    out = tmp_path / "copy"
    shutil.copytree(two_then_three[0], out)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("mine")
    listing = out / "sessions.json"
    good = listing.read_text()
    hostile = json.loads(good)
    hostile["sessions"][0]["name"] = "../../victim"
    listing.write_text(json.dumps(hostile))
    code, _, err = run_main("process", str(sessions["day2"]), str(sessions["day3"]), "--out",
                            str(out), "--remove", "../../victim")
    assert code == 2 and "is not a session name" in err and (victim / "keep.txt").exists()
    listing.write_text(good)
    for a, b in (("x", "y"), ("y", "x")):
        first, second = tmp_path / a / "lab" / "day1", tmp_path / b / "lab" / "day1"
        for folder in (first, second):
            if not folder.exists():
                shutil.copytree(sessions["day1"], folder)
        with pytest.raises(HumiError, match="cannot be told apart"):
            process_sessions([first, second], tmp_path / f"new-{a}", CONFIG)
    # A file, or a path that does not exist, is no session: refused, nothing recorded.
    (tmp_path / "notes.txt").write_text("x")
    for nothing in (tmp_path / "notes.txt", tmp_path / "missing"):
        with pytest.raises(HumiError, match="not a session"):
            process_sessions([sessions["day1"], nothing], out, CONFIG)
        assert listing.read_bytes() == good.encode()
    broken = []
    for name in ("day1", "day2", "day3"):
        folder = tmp_path / "broken" / name
        shutil.copytree(sessions[name], folder)
        meta = json.loads((folder / "session.json").read_text())
        meta["calibration"] = {}
        (folder / "session.json").write_text(json.dumps(meta))
        broken.append(folder)
    before = listing.read_bytes()
    with pytest.raises(HumiError, match="every session failed"):
        process_sessions(broken, out, CONFIG)
    assert listing.read_bytes() == before
    assert HighLevelDataset(out / "highlevel.zarr").num_episodes == 3
