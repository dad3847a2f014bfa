"""humi process end to end on the bundled sample session (three episodes, six recordings on
two GoPro cards, one recording in two chapters, tracker clock in Unix seconds)."""

import contextlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from humi.datasets import HighLevelDataset, Motion, MotionLibrary
from humi.keypoints import KeypointTargets
from humi.process.pipeline import ProcessConfig, process_session
from tests.conftest import (
    OPENPI_PYTHON,
    PEER,
    TWIST2_RELEASE,
    require_shared,
    run_main,
    run_ok,
    run_peer,
)
from tests.fixtures.sample import SAMPLE


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline")
    shutil.copytree(SAMPLE, root / "session")
    truth = json.loads((SAMPLE / "ground_truth.json").read_text())
    return root, truth


def test_every_episode_kept_with_synced_recordings(processed):
    _, result, truth = processed
    assert [e["episode"] for e in result.kept] == [1, 2, 3] and not result.rejected
    assert len(result.recordings) == 6
    assert truth["recordings"]["C3441325107001/GX010002"]["chapters"] == [
        "GX010002.MP4", "GX020002.MP4"]
    for rec in result.recordings:
        assert rec.error is None, rec.error
        # Unix-time offsets (1.8e9 s) to well under a millisecond, chapters joined.
        assert abs(rec.offset_s - truth["recordings"][rec.name]["offset_s"]) < 1e-3
        assert rec.offset_s > 1.7e9 and rec.prior is not None
    sources = {r.camera: r.prior["source"] for r in result.recordings}
    assert sources == {"C3441325107001": "gps", "C3441325107002": "timecode, zone unknown"}
    for e in result.kept:
        assert all(truth["recordings"][v]["episode"] == e["episode"]
                   for v in e["videos"].values())


def test_widths_are_calibrated_finger_openings(processed):
    out, result, truth = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    assert {c["camera"]: c["clip"] for c in result.gripper_calibrations} == {
        "C3441325107001": "C3441325107001/GX010001",
        "C3441325107002": "C3441325107002/GX010001"}
    fps = truth["config"]["fps"]
    for i, e in enumerate(result.kept):
        assert ds.episode_info(i)["width_calibrated"] == {"left_gripper": True,
                                                          "right_gripper": True}
        times = ds.episode(i, "timestamp")
        for role, name in e["videos"].items():
            gt = np.asarray(truth["recordings"][name]["width"])  # opening: 0 when closed
            frame = np.rint((times - truth["recordings"][name]["offset_s"]) * fps).astype(int)
            measured = ds.episode(i, f"{role}_width")[:, 0]
            assert np.median(np.abs(measured - gt[np.clip(frame, 0, len(gt) - 1)])) < 2e-3


def test_the_episode_prompts_reach_the_datasets(processed):
    """The session's per-episode label is the prompt of the high-level episode and of its
    motion file."""
    out, result, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    for i, e in enumerate(result.kept):
        assert ds.prompt(i) == e["label"] == f"walk {e['episode']}"
        assert Motion.load(out / "motions" / e["motion"]).prompt == e["label"]


def test_images_are_the_rectified_pinhole_view(processed):
    out, _, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    assert ds.group.attrs["image"]["model"] == "pinhole"
    assert ds.group.attrs["image"]["fov_deg"] == 90.0 and ds.group.attrs["tracker_calibrated"]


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


def test_the_high_and_low_level_datasets_hold_the_same_keypoints(processed):
    """The seam between the two datasets: one keypoint convention (the robot's, pelvis height
    scaled), so what the high level learns is what the student was trained to follow."""
    from humi.robot import KEYPOINT_NAMES

    out, result, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    convention = ds.group.attrs["keypoints_convention"]
    assert 0.7 < KeypointTargets.scale_of(convention) < 1.0
    for e, kept in enumerate(result.kept):
        motion = Motion.load(out / "motions" / kept["motion"])
        t = ds.episode(e, "timestamp")
        motion_t = t[0] + np.arange(len(motion.joint_pos)) / motion.fps
        inside = t <= motion_t[-1] + 1e-9  # the 50 Hz motion may end 10 ms before the 20 Hz
        t = t[inside]
        for k, name in enumerate(KEYPOINT_NAMES):
            high = ds.episode(e, f"{name}_pos")[inside]
            low = np.stack([np.interp(t, motion_t, motion.keypoint_pos_w[:, k, c])
                            for c in range(3)], axis=1)
            assert np.abs(high - low).max() < 0.01, (e, name)
        # The pelvis is the robot's height, which the solved robot's pelvis follows.
        pelvis = ds.episode(e, "pelvis_pos")[inside, 2]
        robot_pelvis = np.interp(t, motion_t, motion.body_pos_w[:, 0, 2])
        assert abs(pelvis.mean() - robot_pelvis.mean()) < 0.03, (pelvis.mean(),
                                                                 robot_pelvis.mean())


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
    assert page.count("sync_C344") == 6
    assert "C3441325107001/GX010002" in page and "GX020002.MP4" in page  # the chapters


def test_rerun_uses_the_cache_and_a_changed_video_redoes_its_episode(processed, tmp_path):
    first = processed[1]
    root, out = tmp_path, tmp_path / "dataset"  # copies: the fixture's are read only
    shutil.copytree(processed[0].parent / "session", root / "session")
    shutil.copytree(processed[0], out)
    again = process_session(root / "session", out, ProcessConfig(workers=2))
    assert again.computed_steps == 0 and again.cached_steps == 6
    assert again.kept == first.kept  # bench/process.py times it: 0.1% of the first run
    (root / "session" / "videos" / "C3441325107001" / "GX020002.MP4").touch()
    changed = process_session(root / "session", out, ProcessConfig(workers=2))
    assert changed.computed_steps == 1 and changed.cached_steps == 5
    assert changed.computed_episodes == 1 and changed.cached_episodes == 2
    assert [e["episode"] for e in changed.kept] == [1, 2, 3]
    # A dataset an older humi wrote (another dataset schema) is rewritten, from the caches,
    # not reported as up to date.
    from humi.process import pipeline

    manifest = out / "cache" / "manifest.json"
    key = json.loads(manifest.read_text())["key"]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(pipeline, "DATASET_SCHEMA", "humi.dataset/1")
        older = process_session(root / "session", out, ProcessConfig(workers=2))
    assert json.loads(manifest.read_text())["key"] != key and older.computed_steps == 0
    assert process_session(root / "session", out, ProcessConfig(workers=2)).kept == changed.kept


def _strip_telemetry(video, tmp):
    import av

    stripped = tmp / "stripped.mp4"
    with av.open(str(video)) as src, av.open(str(stripped), "w") as dst:
        stream = dst.add_stream_from_template(src.streams.video[0])
        for packet in src.demux(src.streams.video[0]):
            if packet.dts is not None:
                packet.stream = stream
                dst.mux(packet)
    stripped.replace(video)


def test_bad_clips_reject_only_their_episodes(sample, tmp_path):
    """A chapter without telemetry and a truncated clip: episodes 2 and 3 go, 1 stays."""
    root, _ = sample
    broken = tmp_path / "session"
    shutil.copytree(root / "session", broken)
    _strip_telemetry(broken / "videos" / "C3441325107001" / "GX020002.MP4", tmp_path)
    truncated = broken / "videos" / "C3441325107002" / "GX010003.MP4"
    truncated.write_bytes(truncated.read_bytes()[: truncated.stat().st_size // 2])
    code, printed, err = run_main("process", broken, "--out", tmp_path / "dataset")
    assert code == 0, err
    assert "episode 2 rejected" in printed and "no GPMF telemetry track" in printed
    report = json.loads((tmp_path / "dataset" / "report" / "report.json").read_text())
    assert [e["episode"] for e in report["kept"]] == [1]
    reasons = {e["episode"]: e["reason"] for e in report["rejected"]}
    assert "GX020002.MP4" in reasons[2] and "no GPMF telemetry track" in reasons[2]
    assert "GX010003.MP4" in reasons[3] and "truncated" in reasons[3]
    assert HighLevelDataset(tmp_path / "dataset" / "highlevel.zarr").num_episodes == 1
    # The same broken session again into the good dataset: nothing kept, nothing lost.
    good = tmp_path / "dataset"
    motions = sorted(p.name for p in (good / "motions").iterdir())
    (broken / "trackers" / "left_gripper.bin").write_bytes(b"")
    code, _, err = run_main("process", broken, "--out", good)
    assert code == 2 and "no episode was kept" in err
    assert "left as they were" in err
    assert sorted(p.name for p in (good / "motions").iterdir()) == motions
    assert HighLevelDataset(good / "highlevel.zarr").num_episodes == 1


def test_an_uncalibrated_session_needs_a_flag_and_is_marked(sample, tmp_path):
    root, _ = sample
    session = tmp_path / "session"
    shutil.copytree(root / "session", session)
    meta = json.loads((session / "session.json").read_text())
    meta["calibration"] = {}
    (session / "session.json").write_text(json.dumps(meta))
    code, _, err = run_main("process", session, "--out", tmp_path / "a")
    assert code == 2 and "humi calibrate" in err
    assert "--uncalibrated" in err and not (tmp_path / "a" / "motions").exists()
    result = process_session(session, tmp_path / "b", ProcessConfig(
        workers=2, uncalibrated=True, gripper_calibration=False, min_feasible_fraction=0.0))
    assert result.kept and not result.tracker_calibrated
    ds = HighLevelDataset(tmp_path / "b" / "highlevel.zarr")
    assert ds.group.attrs["tracker_calibrated"] is False
    assert ds.episode_info(0)["width_calibrated"] == {"left_gripper": False,
                                                      "right_gripper": False}
    page = (tmp_path / "b" / "report" / "index.html").read_text()
    assert "uncalibrated" in page and "widths are raw tag separations" in page


def test_the_readme_demo_runs_in_an_empty_folder_then_serves_from_its_cache(tmp_path):
    """The README's first command, as a newcomer runs it: ``humi demo --no-serve`` in an empty
    working directory with no ``--out`` processes the sample into ``demo_out/dataset`` (made
    with its parent) and stops after the report. Run again without ``--no-serve`` it takes
    every step from the cache and serves the preview."""
    import socket
    import urllib.request

    fresh = tmp_path / "fresh"
    fresh.mkdir()
    first = subprocess.run([sys.executable, "-m", "humi.cli", "demo", "--no-serve"],
                           cwd=fresh, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    assert "episodes kept 3, rejected 0; video steps 6 computed, 0 from the cache" in \
        first.stdout, first.stdout
    assert (fresh / "demo_out" / "dataset" / "report" / "index.html").exists()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "humi.cli", "demo", "--port", str(port)],
                            cwd=fresh, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines = []
    try:
        url = None
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("humi demo: the preview"):
                url = line.split(" at ")[1].split()[0]
                break
        assert url == f"http://127.0.0.1:{port}", "".join(lines)
        with urllib.request.urlopen(url, timeout=30) as response:
            assert response.status == 200
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert any("episodes kept 3, rejected 0; video steps 0 computed, 6 from the cache"
               in line for line in lines), "".join(lines)


@pytest.fixture(scope="module")
def tiny_highlevel(processed, tmp_path_factory):
    """A high-level policy trained for two steps on the processed sample (a tiny randomly
    initialised ViT: no DINOv2 weights here) and its training summary. Its tests share an
    xdist group, so one worker trains it."""
    from humi.highlevel import ActionConfig, PolicyConfig
    from humi.highlevel.training import TrainConfig, train

    out, _, _ = processed
    run = tmp_path_factory.mktemp("highlevel") / "run"
    tiny = dict(img_size=32, patch_size=8, depth=1, embed_dim=32, num_heads=2)
    config = TrainConfig(dataset=str(out / "highlevel.zarr"), out=str(run),
                         epochs=1, batch_size=8, num_workers=0, device="cpu", max_steps=2,
                         policy=PolicyConfig(backbone="vit_tiny_patch16_224", random_init=True,
                                             backbone_kwargs=tiny, image_size=32,
                                             down_dims=(32, 64, 128)),
                         actions=ActionConfig())
    return run / "checkpoints" / "latest.pt", train(config, progress=False)


@pytest.mark.xdist_group("tiny_highlevel")
def test_the_high_level_policy_trains_on_the_processed_dataset(tiny_highlevel):
    checkpoint, summary = tiny_highlevel
    assert summary["steps"] == 2 and len(summary["val_episodes"]) == 0
    assert checkpoint.exists()


@pytest.mark.xdist_group("tiny_highlevel")
def test_the_learned_hierarchy_runs_closed_loop_in_simulation(processed, tiny_highlevel,
                                                              lowlevel_chain):
    """humi process -> train highlevel -> eval hierarchy --highlevel: the learned policy on
    wrist cameras rendered from the simulated robot (offscreen Mesa) commands the student
    through the real low-level node, in lock step."""
    out, result, _ = processed
    episode = out / "motions" / result.kept[0]["motion"]
    report = json.loads(run_ok(
        "eval", "hierarchy", "--policy", lowlevel_chain["policy"], "--highlevel",
        tiny_highlevel[0], "--episodes", episode, "--max-seconds", "2", "--reference", "target",
        "--device", "cpu", "--json"))
    assert report["highlevel"] == str(tiny_highlevel[0]) and report["episodes"] == 1
    (run,) = report["runs"]
    assert run["reference"] == "target" and run["chunks_published"] == 10
    (ep,) = run["episodes"]
    assert ep["chunks_published"] == 10 and ep["chunk_ms_mean"] > 0
    for key in ("success", "run_fraction", "fell_at_s", "hold_at_s", "pelvis_drift_mm",
                "command_tracking_mean_mm", "rejected_messages"):
        assert key in ep
    # An untrained policy's chunks may be refused by the node's reach check; what ran or was
    # refused is reported, and a refused resume is no success.
    assert 0.0 <= ep["run_fraction"] <= 1.0
    if ep["run_fraction"] == 0.0:
        assert not ep["success"] and ep["rejected_messages"] > 0


@pytest.mark.xdist_group("tiny_highlevel")
def test_the_learned_high_level_drives_the_released_tracker(processed, tiny_highlevel):
    """The same closed loop with TWIST2's released tracker as the low level (``--tracker
    twist2`` on the policy's own interface, ee_pelvis): the learned chunks reach the node and
    the tracker, both blind modes are reported, and the robot does not fall in the second."""
    require_shared(TWIST2_RELEASE)
    out, result, _ = processed
    episode = out / "motions" / result.kept[0]["motion"]
    report = json.loads(run_ok(
        "eval", "hierarchy", "--tracker", "twist2", "--policy", TWIST2_RELEASE, "--interface",
        "ee_pelvis", "--highlevel", tiny_highlevel[0], "--episodes", episode, "--max-seconds",
        "1", "--reference", "target", "--device", "cpu", "--json"))
    assert report["lowlevel"] == "twist2" and report["highlevel"] == str(tiny_highlevel[0])
    assert [r["blind"] for r in report["runs"]] == ["relative", "absolute"]
    for run in report["runs"]:
        (ep,) = run["episodes"]
        assert ep["chunks_published"] == 5 and ep["fell_at_s"] is None


@pytest.mark.xdist_group("tiny_highlevel")
def test_the_seams_agree_from_process_to_deployment(processed, tiny_highlevel, lowlevel_chain):
    """The contract at each seam, on the real pieces: the policy deployed gets the keypoint
    convention, the camera view and the joint-history spacing it was trained on."""
    from humi.camera import PinholeView
    from humi.deploy.controller import LowLevelController, RobotState
    from humi.deploy.hierarchy_eval import policy_source
    from humi.deploy.onnx_policy import OnnxPolicy
    from humi.deploy.sim import WRIST_CAMERAS, SimulatedG1
    from humi.highlevel.inference import Policy

    out, result, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    policy = Policy.load(tiny_highlevel[0], device="cpu")
    # Keypoints: the checkpoint carries the dataset's convention (the robot's, pelvis scaled,
    # which the motion files share: test_the_high_and_low_level_datasets_...), and the
    # deployment passes its chunks on unconverted.
    assert policy.keypoints_convention == ds.group.attrs["keypoints_convention"]
    # Images: the view the dataset was rectified to.
    image = ds.group.attrs["image"]
    assert policy.image_view == PinholeView(image["size"], image["fov_deg"])
    onnx = OnnxPolicy(lowlevel_chain["policy"])
    controller = LowLevelController(onnx)
    sim = SimulatedG1(onnx.metadata["joint_names"], onnx.metadata["joint_stiffness"],
                      onnx.metadata["joint_damping"])
    source = policy_source(policy, sim, controller)
    seen_obs = []
    predict = policy.predict
    policy.predict = lambda obs: (seen_obs.append(obs), predict(obs))[1]
    # The robot's 50 Hz state stream, moving as the episode's robot motion does (the sim
    # posed from each state, so the cameras render the moving robot), fed to the source as
    # the high-level node feeds it; a chunk every 0.2 s.
    motion = Motion.load(out / "motions" / result.kept[0]["motion"])
    states = []
    for i in range(50):
        state = RobotState(time=100.0 + i / motion.fps, joint_pos=motion.joint_pos[i],
                           joint_vel=motion.joint_vel[i], imu_lin_vel=np.zeros(3),
                           imu_ang_vel=np.zeros(3), base_pos=motion.body_pos_w[i, 0],
                           base_quat=motion.body_quat_w[i, 0])
        states.append(state)
        sim.set_pose(state)
        source.observe(state)
        if i % 10 == 0:
            source.chunk(state.time, state)
    assert len(seen_obs) == 5
    times = np.array([s.time for s in states])
    joints = np.stack([s.joint_pos for s in states])
    frame = ds.episode(0, "camera0_rgb")[0]
    for name in WRIST_CAMERAS:
        assert sim.model.camera(name).fovy[0] == image["fov_deg"]
    dt = 1.0 / ds.fps  # the training's history spacing
    for obs in seen_obs:
        for key in ("camera0_rgb", "camera1_rgb"):
            assert obs[key].shape == frame.shape and obs[key].dtype == frame.dtype
        # History: three steps 0.05 s apart from the 50 Hz stream, not one state repeated.
        history = obs["joint_pos"]
        assert history.shape == (policy.policy_config.proprio_horizon, 29)
        wanted = obs["time"] - np.arange(len(history) - 1, -1, -1) * dt
        expected = np.stack([np.interp(wanted, times, joints[:, j]) for j in range(29)], 1)
        np.testing.assert_allclose(history, expected, atol=1e-9)
        if obs["time"] >= times[0] + 0.1:
            assert np.abs(np.diff(history, axis=0)).max() > 1e-4


def test_export_lerobot_reads_back_through_lerobot(processed, tmp_path):
    """humi export lerobot: written by lerobot's LeRobotDataset and read back with
    LeRobotDataset(repo_id, root=DIR): frames, episodes, tasks, state, action and images
    against the zarr."""
    pytest.importorskip("lerobot", reason="lerobot (humi[lerobot], Python 3.12) is missing")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from humi.interop.lerobot_export import action_names, state_names
    from humi.robot import INTERFACES, KEYPOINT_NAMES

    out, _, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    target = tmp_path / "lerobot"
    run_ok("export", "lerobot", out, "--out", target, "--repo-id", "humi/sample")
    assert not (tmp_path / "lerobot.partial").exists()
    assert not [p for p in target.rglob("*") if p.is_dir() and not any(p.iterdir())]
    lr = LeRobotDataset("humi/sample", root=target, video_backend="pyav")
    lengths = [len(ds.episode(e, "timestamp")) for e in range(ds.num_episodes)]
    assert lr.num_episodes == ds.num_episodes and lr.num_frames == sum(lengths)
    assert lr.fps == 20 and lr.meta.robot_type == "unitree_g1"
    assert set(lr.meta.tasks.index) == {ds.prompt(e) for e in range(ds.num_episodes)}
    joint_names = list(ds.group.attrs["joint_names"])
    assert lr.meta.features["observation.state"]["names"] == state_names(joint_names)
    assert lr.meta.features["action"]["names"] == action_names(INTERFACES["ee_pelvis"])
    start = 0
    for e, n in enumerate(lengths):
        for t in (0, n // 2, n - 1):
            frame = lr[start + t]
            assert int(frame["episode_index"]) == e and int(frame["frame_index"]) == t
            assert frame["task"] == ds.prompt(e)
            state = frame["observation.state"].numpy()
            np.testing.assert_allclose(state[:29], ds.episode(e, "joint_pos")[t], atol=1e-5)
            pelvis = 31 + 7 * KEYPOINT_NAMES.index("pelvis")
            np.testing.assert_allclose(state[pelvis:pelvis + 3],
                                       ds.episode(e, "pelvis_pos")[t], atol=1e-4)
            nxt = min(t + 1, n - 1)  # the action is the next step's target
            action = frame["action"].numpy()
            np.testing.assert_allclose(action[7:10], ds.episode(e, "left_gripper_pos")[nxt],
                                       atol=1e-4)
            np.testing.assert_allclose(action[-2:], [
                ds.episode(e, "left_gripper_width")[nxt, 0],
                ds.episode(e, "right_gripper_width")[nxt, 0]], atol=1e-6)
            for name, key in (("observation.images.left_wrist", "camera0_rgb"),
                              ("observation.images.right_wrist", "camera1_rgb")):
                image = (frame[name].permute(1, 2, 0).numpy() * 255.0)
                stored = ds.episode(e, key)[t].astype(float)
                assert image.shape == stored.shape
                assert np.abs(image - stored).mean() < 12, (name, e, t)  # lossy video
        start += n
    # A second export into the same folder is refused before any work.
    code, _, err = run_main("export", "lerobot", out, "--out", target)
    assert code == 2 and "not empty" in err


def test_a_damaged_dataset_is_refused_by_both_exports_leaving_nothing(processed, tmp_path):
    """A zarr with a truncated image chunk: ``humi export lerobot`` and ``humi export
    openhlm`` end with one line naming the dataset and the array, and leave no partial
    output (and no folder they made)."""
    out, _, _ = processed
    damaged = tmp_path / "dataset"
    shutil.copytree(out, damaged, ignore=shutil.ignore_patterns("cache", "report"))
    chunks = sorted((p for p in (damaged / "highlevel.zarr" / "data" / "camera0_rgb").rglob("*")
                     if p.is_file() and p.name != "zarr.json"), key=lambda p: p.stat().st_size)
    chunk = chunks[-1]
    chunk.write_bytes(chunk.read_bytes()[: chunk.stat().st_size // 3])
    for command in (["export", "lerobot", str(damaged), "--out", str(tmp_path / "new" / "lr")],
                    ["export", "openhlm", str(damaged), "--out", str(tmp_path / "new" / "oh")]):
        code, _, err = run_main(*command)  # in this process: lerobot and torch imported once
        assert code == 2 and "Traceback" not in err, err[-2000:]
        errors = [line for line in err.splitlines() if "error:" in line]
        assert len(errors) == 1 and "data/camera0_rgb" in errors[0], err[-2000:]
        assert "cannot be read" in errors[0] and str(damaged) in errors[0]
        assert not (tmp_path / "new").exists(), command
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dataset"]


def test_export_openhlm_writes_their_final_data(processed, tmp_path):
    """humi export openhlm: their final_data episodes (generate_final.py's layout, at their
    30 Hz), read back against the dataset: the durations are the episodes', the body is the
    IK's motion, the hands are fractions of the calibrated range, every step's image is the
    dataset's latest frame at or before it. A second export into the same folder is refused.
    (tests/test_openhlm_peer.py runs their generate_final on the same demonstrations.)"""
    import av

    from humi.datasets.motion import Motion

    out, _, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    final = tmp_path / "final_data"
    printed = run_ok("export", "openhlm", out, "--out", final)
    assert "at 30 Hz" in printed and "images repeated" in printed
    episodes = sorted(final.glob("episode_*"))
    assert [p.name for p in episodes] == [f"episode_{e:04d}" for e in range(ds.num_episodes)]
    for e, directory in enumerate(episodes):
        doc = json.loads((directory / "data.json").read_text())
        t = ds.episode(e, "timestamp")
        info = ds.episode_info(e)
        motion = Motion.load(out / "motions" / f"episode_{e + 1:04d}.npz")
        span = min(t[-1] - t[0], motion.time[-1])
        steps = int(np.floor(span * 30 + 1e-6)) + 1 - 6  # the 0.2 s action delay
        assert doc["text"] == {"goal": ds.prompt(e), "desc": ds.prompt(e)}
        assert len(doc["data"]) == steps and doc["info"]["video"]["fps"] == 30
        assert abs((len(doc["data"]) - 1) / 30 - (span - 0.2)) < 1 / 30  # steps at 30 Hz
        first, last = doc["data"][0], doc["data"][-1]
        np.testing.assert_allclose(first["state_body"][3:], motion.joint_pos[0], atol=1e-6)
        np.testing.assert_allclose(first["state_body"][3:], ds.episode(e, "joint_pos")[0],
                                   atol=1e-4)
        low, high = info["width_range"]["left_gripper"]
        assert first["state_hand_left"] == pytest.approx(
            np.clip(ds.episode(e, "left_gripper_width")[0, 0] / (high - low), 0, 1))
        assert last["action_hand_right"] in (0.0, 1.0)
        rows = np.searchsorted(t, t[0] + np.arange(steps) / 30 + 1e-6, side="right") - 1
        for name, key in (("wrist_rgb_left", "camera0_rgb"), ("wrist_rgb_right",
                                                             "camera1_rgb")):
            assert first[name] == {"video_path": f"videos/{name}.mp4", "frame_index": 0}
            with av.open(str(directory / "videos" / f"{name}.mp4")) as container:
                frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
            assert len(frames) == steps == doc["info"]["video"]["cameras"][name]["frames"]
            stored = ds.episode(e, key)[rows]
            error = np.abs(np.stack(frames).astype(float) - stored.astype(float)).mean()
            assert error < 12, (name, error)  # mp4v is lossy; a wrong frame is far off
    before = (episodes[0] / "data.json").read_bytes()
    code, _, err = run_main("export", "openhlm", out, "--out", final)
    assert code == 2 and "is not empty" in err
    assert (episodes[0] / "data.json").read_bytes() == before
    # A delay longer than the episodes: one line, and no folder left (nor its parent).
    from humi.cli import main

    with contextlib.redirect_stderr(err := io.StringIO()):
        code = main(["export", "openhlm", str(out), "--out", str(tmp_path / "new" / "x"),
                     "--delay", "1000"])
    assert code == 2 and "lower --delay" in err.getvalue()
    assert not (tmp_path / "new").exists()


def test_export_openhlm_equals_their_generate_final(processed, peer, tmp_path):
    """Their own ``generate_final.py`` (in their virtualenv) on the same demonstrations as
    ``humi export openhlm``: their dataset plan built from humi's data at the GoPro's 60 Hz
    (the IK's joints and pelvis, the calibrated widths and their range), their stride, delay,
    hand fractions, thresholds and yaw rate. The two final_data folders agree: the same
    steps and durations, every state and action to 1e-6, the same hand actions, frame
    indices, rates, counts and prompts."""
    import pickle

    import cv2
    from scipy.spatial.transform import Rotation

    from humi.geometry import wxyz_to_xyzw
    from humi.interop.openhlm_export import HANDS, resample_episode

    out, _, _ = processed
    ds = HighLevelDataset(out / "highlevel.zarr")
    theirs = tmp_path / "theirs"
    plan, ranges, longest = [], {}, 0
    for e in range(ds.num_episodes):
        motion = Motion.load(out / "motions" / f"episode_{e + 1:04d}.npz")
        steps = resample_episode(ds.episode(e, "timestamp"), motion.time, motion.joint_pos,
                                 motion.body_quat_w[:, 0],
                                 {hand: ds.episode(e, f"{role}_width")[:, 0]
                                  for hand, role in HANDS.items()}, fps=60.0)
        n = len(steps.times)
        longest = max(longest, n)
        for hand, role in HANDS.items():
            ranges.setdefault(hand, ds.episode_info(e)["width_range"][role])
            assert ranges[hand] == ds.episode_info(e)["width_range"][role]
        root = np.concatenate([np.zeros((n, 3)), Rotation.from_quat(
            wxyz_to_xyzw(steps.pelvis_quat)).as_rotvec()], axis=1)

        def gripper(gid, width, tcp=None, n=n):
            tcp = np.zeros((n, 6)) if tcp is None else tcp
            return {"gripper_id": gid, "tcp_pose": tcp, "gripper_width": width,
                    "demo_start_pose": tcp[0], "demo_end_pose": tcp[-1]}

        plan.append({
            "episode_timestamps": steps.times,
            "grippers": [gripper(0, steps.widths["right"]), gripper(1, steps.widths["left"]),
                         gripper(2, None, root)],
            "cameras": [{"gripper_id": gid, "video_path": str(theirs / "video.mp4"),
                         "video_start_end": (0, n)} for gid in (0, 1)],
            "joint_pos": steps.joint_pos.astype(np.float64), "prompt": ds.prompt(e)})
    theirs.mkdir()
    (theirs / "dataset_plan.pkl").write_bytes(pickle.dumps(plan))
    for gid, hand in ((0, "right"), (1, "left")):
        folder = theirs / "demos" / f"gripper_calibration_{gid}"
        folder.mkdir(parents=True)
        (folder / "gripper_range.json").write_text(json.dumps(
            {"gripper_id": gid, "min_width": ranges[hand][0], "max_width": ranges[hand][1]}))
    writer = cv2.VideoWriter(str(theirs / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 60.0,
                             (64, 64))
    for k in range(longest):
        writer.write(np.full((64, 64, 3), k % 256, np.uint8))
    writer.release()
    run_peer(peer, "generate_final.py", str(theirs), timeout=600)
    ours = tmp_path / "ours"
    run_ok("export", "openhlm", out, "--out", ours)
    for e in range(ds.num_episodes):
        a = json.loads((ours / f"episode_{e:04d}" / "data.json").read_text())
        b = json.loads((theirs / "final_data" / f"episode_{e:04d}" / "data.json").read_text())
        assert a["text"] == b["text"] == {"goal": ds.prompt(e), "desc": ds.prompt(e)}
        assert a["info"]["video"]["fps"] == b["info"]["video"]["fps"] == 30
        assert a["info"]["wrist_image"]["fps"] == b["info"]["wrist_image"]["fps"]
        assert len(a["data"]) == len(b["data"]) > 0
        for name in ("wrist_rgb_left", "wrist_rgb_right"):
            assert (a["info"]["video"]["cameras"][name]["frames"]
                    == b["info"]["video"]["cameras"][name]["frames"] == len(b["data"]))
        for x, y in zip(a["data"], b["data"], strict=True):
            assert x["idx"] == y["idx"]
            assert x["wrist_rgb_left"] == y["wrist_rgb_left"]
            for key in ("state_body", "action_body"):
                np.testing.assert_allclose(x[key], y[key], atol=1e-6, err_msg=key)
            for key in ("state_hand_left", "state_hand_right"):
                assert x[key] == pytest.approx(y[key], abs=1e-6), key
            for key in ("action_hand_left", "action_hand_right"):
                assert x[key] == y[key], key
    opened = [x["action_hand_left"] for e in range(ds.num_episodes) for x in json.loads(
        (ours / f"episode_{e:04d}" / "data.json").read_text())["data"]]
    assert 0 < sum(opened) < len(opened), "the sample's hands open and close"


def test_exported_joints_put_their_hand_sites_on_humis_tcps(processed, peer, robot, tmp_path):
    """The exported wrist-yaw joints are humi's (0: humi's G1 turns its gripper with that
    motor) and that is faithful: their own G1 model (``g1_29dof_rev_1_0.xml``) at the
    exported 29 joints puts its ``hand_site``s where humi's G1 puts its gripper TCPs."""
    import mujoco

    from humi.interop.humi_ik import realised_keypoints
    from humi.robot import KEYPOINT_NAMES

    out, _, _ = processed
    ours = tmp_path / "ours"
    run_ok("export", "openhlm", out, "--out", ours)
    theirs = mujoco.MjModel.from_xml_path(str(peer / "g1_description" /
                                              "g1_29dof_rev_1_0.xml"))
    data = mujoco.MjData(theirs)
    steps = json.loads((ours / "episode_0000" / "data.json").read_text())["data"]
    joints = np.array([x["state_body"][3:] for x in steps])
    assert np.abs(joints[:, [21, 28]]).max() < 1e-9  # humi's wrist yaw, as humi's IK holds it
    qpos = np.concatenate([np.tile([0.0, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0], (len(joints), 1)),
                           joints], axis=1)
    humi = realised_keypoints(robot, qpos, np.arange(len(joints)) / 30.0)
    gaps = []
    for t in range(0, len(joints), 10):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(theirs, data)
        for side in ("left", "right"):
            k = KEYPOINT_NAMES.index(f"{side}_gripper")
            gaps.append(np.linalg.norm(data.site(f"{side}_hand_site").xpos - humi.pos[t, k]))
    assert max(gaps) < 1e-4, max(gaps)


def test_export_lerobot_openhlm_layout_equals_their_converter(processed, tmp_path):
    """``humi export lerobot --layout openhlm`` against their own openpi conversion
    (``convert_g1_data_to_lerobot_multi.py``, in its virtualenv, with the released lerobot)
    run on ``humi export openhlm`` of the same dataset, both read back with lerobot's
    reader: the same features (names, dtypes, shapes), fps, robot type, episodes, frames,
    tasks, every state and action value; the wrist images equal up to the loss of the
    openhlm export's mp4v video, which theirs went through; the head image black in both.
    Then their training's input transform (``G1Inputs``) reads humi's: the 34 values, the
    black head image masked out, the wrist images as uint8."""
    from concurrent.futures import ThreadPoolExecutor

    pytest.importorskip("lerobot", reason="lerobot (humi[lerobot], Python 3.12) is missing")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    require_shared(PEER)
    out, _, _ = processed
    parent = tmp_path / "final"
    parent.mkdir()
    run_ok("export", "openhlm", out, "--out", parent / "humi")
    with ThreadPoolExecutor(1) as pool:  # their conversion and ours side by side
        theirs = pool.submit(run_peer, tmp_path, "openpi_convert.py", str(parent), "humi",
                             "humi/theirs", str(tmp_path / "home"), timeout=600,
                             python=OPENPI_PYTHON)
        ours_dir = tmp_path / "ours"
        printed = run_ok("export", "lerobot", out, "--layout", "openhlm", "--out", ours_dir,
                         "--repo-id", "humi/ours")
        theirs_dir = theirs.result()["root"]
    assert "(openhlm layout)" in printed and "at 30 Hz" in printed
    ours = LeRobotDataset("humi/ours", root=ours_dir, video_backend="pyav")
    theirs = LeRobotDataset("humi/theirs", root=theirs_dir, video_backend="pyav")
    assert ours.meta.features == theirs.meta.features
    assert ours.meta.features["state"]["shape"] == ours.meta.features["actions"]["shape"] == (34,)
    assert ours.fps == theirs.fps == 30 and ours.meta.robot_type == theirs.meta.robot_type
    assert ours.num_episodes == theirs.num_episodes == HighLevelDataset(
        out / "highlevel.zarr").num_episodes
    assert ours.num_frames == theirs.num_frames > 0
    assert list(ours.meta.tasks.index) == list(theirs.meta.tasks.index)
    a, b = ours.hf_dataset.with_format("numpy"), theirs.hf_dataset.with_format("numpy")
    for column in ("state", "actions", "episode_index", "frame_index", "task_index",
                   "timestamp"):
        np.testing.assert_array_equal(np.stack(a[column]), np.stack(b[column]), err_msg=column)
    hands = np.stack(a["actions"])[:, [7, 15]]
    assert set(np.unique(hands)) <= {0.0, 1.0} and 0 < hands.mean() < 1
    for i in np.linspace(0, ours.num_frames - 1, 5).astype(int):
        x, y = ours[int(i)], theirs[int(i)]
        assert float(x["head_image_left"].abs().max()) == 0
        assert float(y["head_image_left"].abs().max()) == 0
        for name in ("left_wrist_image", "right_wrist_image"):
            assert x[name].shape == y[name].shape == (3, 224, 224)
            assert float((x[name] - y[name]).abs().mean()) < 4 / 255, (name, i)  # mp4v's loss
    assert not [p for p in Path(ours_dir).rglob("*") if p.is_dir() and not any(p.iterdir())]
    # Their training's input transform (G1Inputs, G1Outputs of g1_policy.py) reads ours.
    read = run_peer(tmp_path, "g1_inputs.py", str(ours_dir), "humi/ours", timeout=300,
                    python=OPENPI_PYTHON)["frames"]
    states, actions = np.stack(a["state"]), np.stack(a["actions"])
    episode_of = np.stack(a["episode_index"])
    for frame in read:
        i = frame["index"]
        np.testing.assert_array_equal(np.float32(frame["state"]), states[i])
        # The chunk: this step's action and the next nine, the episode's last repeated past
        # its end (lerobot's padding).
        last = np.flatnonzero(episode_of == episode_of[i]).max()
        np.testing.assert_array_equal(np.float32(frame["chunk"]),
                                      actions[np.minimum(np.arange(i, i + 10), last)])
        assert frame["actions_shape"] == [10, 34] and frame["output_width"] == 34
        assert frame["mask"] == {"base_0_rgb": False, "left_wrist_0_rgb": True,
                                 "right_wrist_0_rgb": True}  # the black head masked out
        for name, (dtype, shape, top) in frame["images"].items():
            assert dtype == "uint8" and shape == [224, 224, 3], name
            assert (top == 0) == (name == "base_0_rgb"), name


def test_their_offline_ik_into_humi_import(processed, peer, robot, tmp_path):
    """Their offline IK (``offline_ik.py``, their default config) on a recording of a G1
    walking, turning and reaching, then ``humi import humi-ik`` of what it wrote: humi's
    re-solved gripper TCPs lie within 5 mm (95th percentile) of the hand points their IK
    realised (``realized_target`` in their files), and the motion files carry the same fields
    as ``humi process``'s, keypoint poses included."""
    import numpy as np

    from humi.interop.humi_ik import realised_keypoints
    from humi.robot import KEYPOINT_NAMES
    from tests.test_interop import T0, _motion, _poses, _qpos_of, _write_recording

    recordings, solved = tmp_path / "recordings", tmp_path / "ik"
    recordings.mkdir()
    q = _motion(robot, 2.0)
    _write_recording(recordings, T0, _poses(robot, q)[0], "reach for the cup")
    run_peer(peer, "offline_ik.py", str(recordings), str(solved), timeout=600)
    files = sorted(solved.glob("recording_*.json"))
    assert len(files) == 1
    theirs = json.loads(files[0].read_text())["episode"]
    motions = tmp_path / "motions"
    run_ok("import", "humi-ik", solved, "--out", motions)
    motion = Motion.load(motions / "episode_0001.npz")
    with np.load(motions / "episode_0001.npz") as ours, \
            np.load(processed[0] / "motions" / "episode_0001.npz") as processed_motion:
        # Every field humi process writes but the widths, which their IK files do not hold.
        assert set(processed_motion.files) - {"gripper_width"} == set(ours.files)
    assert motion.keypoint_valid.all()
    achieved = realised_keypoints(robot, _qpos_of(robot, motion), motion.time).pos
    their_time = np.array([f["timestamp"] for f in theirs]) - theirs[0]["timestamp"]
    for side, role in (("left_gripper", "left_hand"), ("right_gripper", "right_hand")):
        k = KEYPOINT_NAMES.index(side)
        hand = np.array([f["realized_target"][f"{role}_pose"]["position"] for f in theirs])
        at = np.stack([np.interp(motion.time, their_time, hand[:, i]) for i in range(3)], 1)
        error = np.linalg.norm(achieved[:, k] - at, axis=1)
        assert np.percentile(error, 95) < 0.005, (side, np.percentile(error, 95))


def test_process_updates_only_its_own_dataset(processed, tmp_path):
    """Issue 36's rows: ``humi process`` into an ordinary folder holding the user's own
    ``motions/`` and ``report/``, or into another session's dataset, is refused with one line
    before any work, every file left byte for byte; its own dataset moved together with its
    session is still its own (the rerun test), and --force is the way to write anyway."""
    session = tmp_path / "other"
    shutil.copytree(SAMPLE, session)
    mine = tmp_path / "mine"
    (mine / "motions").mkdir(parents=True)
    (mine / "report").mkdir()
    (mine / "motions" / "notes.txt").write_text("my notes")
    (mine / "report" / "index.html").write_text("<p>my page</p>")
    theirs = tmp_path / "theirs"
    shutil.copytree(processed[0], theirs)

    def snapshot(folder):
        return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*"))
                if p.is_file()}


    untouched = snapshot(mine)
    for out, words in ((mine, "not a dataset humi process wrote"),
                       (theirs, "holds the dataset of")):
        before = snapshot(out)
        code, _, err = run_main("process", str(session), "--out", str(out))
        assert code == 2 and err.count("\n") == 1 and words in err and "--force" in err, err
        assert snapshot(out) == before
    # Two sessions into the user's folder: refused the same way.
    code, _, err = run_main("process", str(session), str(processed[0].parent / "session"),
                            "--out", str(mine))
    assert code == 2 and "not a dataset humi process wrote" in err, err
    assert snapshot(mine) == untouched
