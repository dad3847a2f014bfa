"""humi process end to end on the bundled sample session (three episodes, six videos)."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from humi.datasets import HighLevelDataset, Motion, MotionLibrary
from humi.process.pipeline import ProcessConfig, process_session
from tests.conftest import REPO

SAMPLE = REPO / "data/sample/session"


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline")
    shutil.copytree(SAMPLE, root / "session")
    truth = json.loads((SAMPLE / "ground_truth.json").read_text())
    return root, truth


@pytest.fixture(scope="module")
def processed(sample):
    root, truth = sample
    out = root / "dataset"
    return out, process_session(root / "session", out, ProcessConfig(workers=2)), truth


def test_every_episode_kept_with_synced_videos(processed):
    _, result, truth = processed
    assert [e["episode"] for e in result.kept] == [1, 2, 3] and not result.rejected
    assert len(result.videos) == 6
    for video in result.videos:
        assert video.error is None
        assert abs(video.offset_s - truth["videos"][video.name]["offset_s"]) < 1e-3
    for e in result.kept:
        assert all(truth["videos"][v]["episode"] == e["episode"] for v in e["videos"].values())


def test_widths_match_the_ground_truth(processed):
    out, result, truth = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    fps = truth["config"]["fps"]
    for i, e in enumerate(result.kept):
        times = ds.episode(i, "timestamp")
        for role, name in e["videos"].items():
            gt = np.asarray(truth["videos"][name]["width"])
            frame = np.rint((times - truth["videos"][name]["offset_s"]) * fps).astype(int)
            measured = ds.episode(i, f"{role}_width")[:, 0]
            assert np.median(np.abs(measured - gt[np.clip(frame, 0, len(gt) - 1)])) < 2e-3


def test_dataset_round_trips(processed):
    out, result, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    assert ds.num_episodes == 3
    assert len(ds) == sum(e["steps"] for e in result.kept)
    window = ds[len(ds) // 2]
    assert window["camera0_rgb"].shape == (1, 224, 224, 3)
    assert window["camera0_rgb"].std() > 5  # real pictures, not an empty array
    assert window["left_gripper_width"].shape == (49, 1)
    assert np.isfinite(window["joint_pos"]).all()


def test_motion_files_load_in_mjlab(processed):
    import torch
    from mjlab.tasks.tracking.mdp.commands import MotionLoader

    out, result, _ = processed
    library = MotionLibrary(out / "motions")
    assert len(library) == 3
    for e in result.kept:
        motion = Motion.load(out / "motions" / e["motion"])
        assert motion.fps == 50.0
        loader = MotionLoader(str(out / "motions" / e["motion"]),
                              torch.arange(motion.body_pos_w.shape[1]))
        assert loader.time_step_total == len(motion.joint_pos)


def test_report_shows_plots_and_reasons(processed):
    out, _, _ = processed
    report = json.loads((out / "report" / "report.json").read_text())
    assert len(report["kept"]) == 3
    page = (out / "report" / "index.html").read_text()
    for e in report["kept"]:
        assert e["plot"] in page and (out / "report" / e["plot"]).stat().st_size > 10_000
    assert page.count("sync_GX") == 6


def test_rerun_uses_the_cache_and_a_changed_video_redoes_its_episode(sample, processed):
    root, _ = sample
    out, first, _ = processed
    again = process_session(root / "session", out, ProcessConfig(workers=2))
    assert again.computed_steps == 0 and again.cached_steps == 6
    assert again.kept == first.kept  # bench/process.py times it: 0.1% of the first run
    (root / "session" / "videos" / "GX020000_left_gripper.MP4").touch()
    changed = process_session(root / "session", out, ProcessConfig(workers=2))
    assert changed.computed_steps == 1 and changed.cached_steps == 5
    assert changed.computed_episodes == 1 and changed.cached_episodes == 2
    assert [e["episode"] for e in changed.kept] == [1, 2, 3]


def test_video_without_telemetry_rejects_only_its_episode(sample, tmp_path):
    import av

    root, _ = sample
    broken = tmp_path / "session"
    shutil.copytree(root / "session", broken)
    video = broken / "videos" / "GX020000_left_gripper.MP4"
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
    assert "episode 2 rejected" in proc.stdout and "no GPMF telemetry track" in proc.stdout
    report = json.loads((tmp_path / "dataset" / "report" / "report.json").read_text())
    assert [e["episode"] for e in report["kept"]] == [1, 3]
    (rejected,) = report["rejected"]
    assert rejected["episode"] == 2
    assert "GX020000_left_gripper.MP4" in rejected["reason"]
    assert "no GPMF telemetry track" in rejected["reason"]
    assert HighLevelDataset(tmp_path / "dataset" / "highlevel.zarr").num_episodes == 2


def test_demo_without_serving(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "humi.cli", "demo", "--no-serve", "--out",
                           str(tmp_path / "demo")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "episodes kept 3, rejected 0" in proc.stdout
    assert (tmp_path / "demo" / "report" / "index.html").exists()


def test_demo_serves_the_preview(tmp_path):
    import socket
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "humi.cli", "demo", "--out",
                             str(tmp_path / "demo"), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        for line in proc.stdout:
            if line.startswith("humi demo: the preview"):
                url = line.split(" at ")[1].split()[0]
                break
        assert url == f"http://127.0.0.1:{port}"
        with urllib.request.urlopen(url, timeout=30) as response:
            assert response.status == 200
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_the_high_level_policy_trains_on_the_processed_dataset(processed, tmp_path):
    from humi.highlevel import ActionConfig, PolicyConfig
    from humi.highlevel.train import TrainConfig, train

    out, _, _ = processed
    tiny = dict(img_size=32, patch_size=8, depth=1, embed_dim=32, num_heads=2)
    config = TrainConfig(dataset=str(out / "highlevel.zarr"), out=str(tmp_path / "run"),
                         epochs=1, batch_size=8, num_workers=0, device="cpu", max_steps=2,
                         policy=PolicyConfig(backbone="vit_tiny_patch16_224",
                                             backbone_kwargs=tiny, image_size=32,
                                             down_dims=(32, 64, 128)),
                         actions=ActionConfig())
    summary = train(config, progress=False)
    assert summary["steps"] == 2 and len(summary["val_episodes"]) == 0
    assert (tmp_path / "run" / "checkpoints" / "latest.pt").exists()
