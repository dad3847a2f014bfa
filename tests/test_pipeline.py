"""humi process end to end on the synthetic sample session."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from humi.datasets import HighLevelDataset, Motion
from humi.process.pipeline import ProcessConfig, process_session
from humi.process.sample import build_sample_session
from tests.conftest import REPO, SHARED, require_shared

# The sample's gripper orientations follow a real hand-held GoPro, which turns further than
# the walking mocap's hands: a little over half of the frames are beyond the robot's reach.
CONFIG = ProcessConfig(min_feasible_fraction=0.3)


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    gopro = require_shared(SHARED / "data/gopro/max-heromode.mp4")
    root = tmp_path_factory.mktemp("pipeline")
    truth = build_sample_session(root / "session", gopro, REPO / "data/sample/cmu_12_01_walk.bvh")
    return root, truth


def test_end_to_end(sample):
    root, truth = sample
    out = root / "dataset"
    result = process_session(root / "session", out, CONFIG)
    assert len(result.kept) == 1 and not result.rejected, result.rejected
    for video in result.videos:
        assert video.error is None
        assert abs(video.offset_s - truth["offset_s"][video.role]) < 1e-3
    ds = HighLevelDataset(out / "highlevel.zarr")
    assert ds.num_episodes == 1 and len(ds) > 100
    sample0 = ds[len(ds) // 2]
    assert sample0["camera0_rgb"].shape == (1, 224, 224, 3)
    assert sample0["left_gripper_width"].shape == (49, 1)
    # Widths on the tracker clock match the rendered ground truth.
    times = ds.episode(0, "timestamp")
    for role, key in (("left_gripper", "left_gripper_width"), ("right_gripper",
                                                               "right_gripper_width")):
        truth_w = np.asarray(truth["width"][role])
        frame = np.clip(np.rint((times - truth["offset_s"][role]) * 29.97).astype(int), 0,
                        len(truth_w) - 1)
        err = np.abs(ds.episode(0, key)[:, 0] - truth_w[frame])
        assert np.median(err) < 2e-3, role
    motion = Motion.load(out / "motions" / result.kept[0]["motion"])
    assert motion.fps == 50.0 and motion.body_pos_w.shape[1] == 30
    report = json.loads((out / "report" / "report.json").read_text())
    assert report["kept"][0]["episode"] == 1
    assert (out / "report" / "index.html").read_text().count("<tr>") >= 4


def test_rerun_uses_the_cache(sample):
    root, _ = sample
    out = root / "dataset_cache"
    first = process_session(root / "session", out, CONFIG)
    again = process_session(root / "session", out, CONFIG)  # bench/process.py times this
    assert first.computed_steps == 2 and again.cached_steps == 2 and again.computed_steps == 0
    assert again.kept == first.kept
    # A changed video is redone; the other one still comes from the cache.
    video = root / "session" / "videos" / "left_gripper.mp4"
    video.touch()
    changed = process_session(root / "session", out, CONFIG)
    assert changed.computed_steps == 1 and changed.cached_steps == 1
    assert len(changed.kept) == 1


def test_video_without_telemetry_rejects_with_the_reason(sample, tmp_path):
    import av

    root, _ = sample
    broken = tmp_path / "session"
    shutil.copytree(root / "session", broken)
    video = broken / "videos" / "right_gripper.mp4"
    stripped = tmp_path / "stripped.mp4"
    with av.open(str(video)) as src, av.open(str(stripped), "w") as dst:
        stream = dst.add_stream_from_template(src.streams.video[0])
        for packet in src.demux(src.streams.video[0]):
            if packet.dts is not None:
                packet.stream = stream
                dst.mux(packet)
    stripped.replace(video)
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "process", str(broken), "--out",
                           str(tmp_path / "dataset")], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "right_gripper.mp4: " in proc.stdout and "no GPMF telemetry track" in proc.stdout
    report = json.loads((tmp_path / "dataset" / "report" / "report.json").read_text())
    assert report["rejected"] and "no GPMF telemetry track" in report["rejected"][0]["reason"]
