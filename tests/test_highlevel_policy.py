"""The flow-matching policy on small generated datasets, with a tiny random ViT on CPU."""

import json

import numpy as np
import pytest
import torch

from humi.highlevel.actions import ActionConfig
from humi.highlevel.flow_policy import FlowMatchingPolicy, PolicyConfig, create_backbone
from humi.highlevel.inference import Policy, evaluate
from humi.highlevel.samples import PolicyDataset
from humi.highlevel.training import TrainConfig, lr_factor, split_episodes, train
from tests.conftest import run_main
from tests.highlevel_data import write_dataset

TINY = dict(img_size=32, patch_size=8, depth=2, embed_dim=32, num_heads=2)
ACTIONS = ActionConfig(horizon=8)


def tiny_policy(**overrides) -> PolicyConfig:
    settings = {"down_dims": (32, 64), "time_embed_dim": 32, **overrides}
    return PolicyConfig(backbone="vit_tiny_patch16_224", backbone_kwargs=TINY, image_size=32,
                        random_init=True, **settings)


def test_dataset_samples(tmp_path):
    write_dataset(tmp_path / "d.zarr", episodes=2, steps=30)
    ds = PolicyDataset(tmp_path / "d.zarr", ACTIONS)
    item = ds[5]
    assert item["images"].shape == (2, 32, 32, 3) and item["images"].dtype == np.uint8
    assert item["proprio"].shape == (3, 15) and item["actions"].shape == (8, ACTIONS.dim)
    assert np.abs(item["actions"]).max() <= 1.0 + 1e-6


def test_schedules_and_split():
    assert lr_factor(0, 10, 100) == pytest.approx(0.1)
    assert lr_factor(10, 10, 100) == pytest.approx(1.0)
    assert lr_factor(55, 10, 100) == pytest.approx(0.5)
    assert lr_factor(100, 10, 100) == pytest.approx(0.0, abs=1e-12)
    train_eps, val_eps = split_episodes(10, 0.1, seed=0)
    assert len(val_eps) == 1 and sorted(train_eps + val_eps) == list(range(10))
    assert split_episodes(1, 0.5, 0) == ([0], [])


def test_backbone_weights_from_a_local_file_only(tmp_path):
    model = create_backbone("vit_tiny_patch16_224", None, 32, random_init=True, **TINY)
    torch.save(model.state_dict(), tmp_path / "w.pth")
    again = create_backbone("vit_tiny_patch16_224", str(tmp_path / "w.pth"), 32, **TINY)
    for a, b in zip(model.state_dict().values(), again.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(Exception, match="no such file"):
        create_backbone("vit_tiny_patch16_224", str(tmp_path / "missing.pth"), 32, **TINY)


def test_unet_shapes_for_the_paper_horizon():
    model = FlowMatchingPolicy(tiny_policy(action_dim=29, horizon=48))
    images, proprio = torch.rand(2, 2, 3, 32, 32), torch.randn(2, 3, 15)
    assert model.sample(images, proprio, steps=2).shape == (2, 48, 29)
    assert model.loss(images, proprio, torch.randn(2, 48, 29)).ndim == 0


TRAINED_GROUP = pytest.mark.xdist_group("highlevel_trained")
"""The tests of the one trained fixture run in one worker under pytest-xdist (it trains once
there, not once per worker)."""


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("hl")
    write_dataset(root / "d.zarr", episodes=2, steps=24, seed=1)
    config = TrainConfig(dataset=str(root / "d.zarr"), out=str(root / "run"), epochs=300,
                         batch_size=32, warmup_steps=50, val_fraction=0.0, num_workers=0,
                         device="cpu", checkpoint_every=1000, augment=False,
                         policy=tiny_policy(), actions=ACTIONS, lr=2e-3, backbone_lr=2e-4)
    return root, config, train(config, progress=False)


@TRAINED_GROUP
def test_training_drives_the_loss_down(trained):
    _, _, summary = trained
    losses = summary["epoch_losses"]
    assert losses[-1] < 0.1 * losses[0], losses  # measured 1.38 -> 0.03


@TRAINED_GROUP
def test_reproduces_held_in_chunks(trained):
    root, _, summary = trained
    policy = Policy.load(summary["checkpoint"], device="cpu")
    result = evaluate(policy, root / "d.zarr", episodes=[0, 1], max_windows=48)
    # The stated tolerance, for 600 steps on two 24-step episodes whose grippers move up to
    # 0.2 m within a chunk: every keypoint within 20 mm and 3 degrees (mean over the 0.4 s
    # chunk; measured 1-8 mm, 0.5 degrees), widths within 3 mm (measured 0.8 mm), and a
    # quarter of the error of holding the reference still.
    hold = _hold_still_error(root / "d.zarr")
    for name, m in result["keypoints"].items():
        assert m["position_mean_mm"] < 20.0, (name, m)
        assert m["rotation_mean_deg"] < 3.0, (name, m)
    for name in ("left_gripper", "right_gripper"):
        assert result["keypoints"][name]["position_mean_mm"] < 0.25 * hold[name], (name, hold)
    assert result["gripper_width_mean_mm"] < 3.0
    assert result["latency"]["mean_ms"] > 0


def _hold_still_error(path) -> dict:
    """Mean position error (mm) over the chunks of a policy that holds the reference."""
    data = PolicyDataset(path, ACTIONS).data
    errors = {k: [] for k in ACTIONS.keypoints}
    for i in range(len(data)):
        w = data[i]
        for k in ACTIONS.keypoints:
            errors[k].append(np.linalg.norm(w[f"{k}_pos"][1:] - w[f"{k}_pos"][0], axis=1))
    return {k: 1000 * float(np.mean(v)) for k, v in errors.items()}


@TRAINED_GROUP
def test_predict_returns_absolute_targets_with_times(trained):
    root, _, summary = trained
    policy = Policy.load(summary["checkpoint"], device="cpu")
    ds = PolicyDataset(root / "d.zarr", ACTIONS).data
    w = ds[10]
    ref_pos = np.stack([w[f"{k}_pos"][0] for k in ACTIONS.keypoints])
    ref_quat = np.stack([w[f"{k}_quat"][0] for k in ACTIONS.keypoints])
    chunk = policy.predict({"camera0_rgb": w["camera0_rgb"][0], "camera1_rgb":
                            w["camera1_rgb"][0], "joint_pos": w["joint_pos"], "time": 5.0,
                            "reference_pos": ref_pos, "reference_quat": ref_quat})
    assert np.allclose(chunk.time, 5.0 + np.arange(1, 9) / 20.0)
    assert chunk.pos.shape == (8, 3, 3) and chunk.widths.shape == (8, 2)
    assert np.abs(chunk.pos[0] - ref_pos).max() < 0.05  # the first step starts at the reference
    with pytest.raises(Exception, match="reference must be"):
        policy.predict({"camera0_rgb": w["camera0_rgb"][0], "camera1_rgb": w["camera1_rgb"][0],
                        "joint_pos": w["joint_pos"], "time": 0.0,
                        "reference_pos": ref_pos[:1], "reference_quat": ref_quat})


def test_bimodal_demonstrations_give_both_modes(tmp_path):
    write_dataset(tmp_path / "m.zarr", episodes=4, steps=24, modes=(0.4, -0.4))
    torch.manual_seed(0)
    config = TrainConfig(dataset=str(tmp_path / "m.zarr"), out=str(tmp_path / "run"),
                         epochs=120, batch_size=32, warmup_steps=50, val_fraction=0.0,
                         num_workers=0, device="cpu", checkpoint_every=1000, augment=False,
                         # Two modes need more room than the other tests' U-Net: (32, 64)
                         # learnt one mode and a blur here.
                         policy=tiny_policy(down_dims=(64, 128), time_embed_dim=64),
                         actions=ACTIONS, lr=2e-3, backbone_lr=2e-4)
    summary = train(config, progress=False)
    policy = Policy.load(summary["checkpoint"], device="cpu")
    w = PolicyDataset(tmp_path / "m.zarr", ACTIONS).data[0]
    obs = {"camera0_rgb": w["camera0_rgb"][0], "camera1_rgb": w["camera1_rgb"][0],
           "joint_pos": w["joint_pos"]}
    actions = policy.predict_actions([obs] * 64, torch.Generator().manual_seed(0))
    # Left gripper (keypoint 1) x displacement at the chunk's end: +0.16 m or -0.16 m.
    final = actions[:, -1, 9 + 0]
    up, down = (final > 0.08).mean(), (final < -0.08).mean()
    assert up > 0.15 and down > 0.15, final
    assert up + down > 0.8, final  # few samples between the modes (no averaging)


def test_cli_train_resume_and_eval(tmp_path, monkeypatch):
    import huggingface_hub.constants

    write_dataset(tmp_path / "d.zarr", episodes=3, steps=30)
    base = ["train", "highlevel", "--dataset", str(tmp_path / "d.zarr"), "--out",
            str(tmp_path / "run"), "--backbone", "vit_tiny_patch16_224", "--backbone-kwargs",
            json.dumps(TINY), "--image-size", "32", "--down-dims", "32,64", "--batch-size", "8",
            "--num-workers", "0", "--device", "cpu", "--epochs", "2"]
    # No weights here and no --random-init: one line saying how to supply them.
    with monkeypatch.context() as empty_cache:
        empty_cache.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hf"))
        code, _, err = run_main(*base)
    assert code == 2 and "--random-init" in err
    assert "Traceback" not in err and not (tmp_path / "run").exists()
    code, out, err = run_main(*base, "--random-init", "--max-steps", "3")
    assert code == 0, err
    assert "trained 3 steps" in out and "random weights" in err
    assert torch.load(tmp_path / "run/checkpoints/latest.pt",
                      weights_only=False)["backbone_origin"] == "random"
    # The run is not overwritten by a new one.
    code, _, err = run_main(*base, "--random-init")
    assert code == 2 and "is not empty" in err and "--resume" in err
    assert (tmp_path / "run" / "tensorboard").is_dir()
    code, out, err = run_main(*base, "--resume")
    assert code == 0, err
    assert "trained 15 steps" in out  # epoch 1 of 2 (12 batches) after the 3 steps
    code, out, err = run_main("eval", "highlevel", "--checkpoint",
                           str(tmp_path / "run/checkpoints/latest.pt"), "--dataset",
                           str(tmp_path / "d.zarr"), "--windows", "8", "--json", "--device",
                           "cpu")
    assert code == 0, err
    result = json.loads(out)
    assert set(result["keypoints"]) == {"pelvis", "left_gripper", "right_gripper"}
    code, _, err = run_main("eval", "highlevel", "--checkpoint", str(tmp_path / "nope.pt"),
                         "--dataset", str(tmp_path / "d.zarr"))
    assert code == 2 and "no such checkpoint" in err


@TRAINED_GROUP
def test_policy_source_publishes_chunks_referenced_to_the_previous_target(trained):
    """The deployment's high-level source: recorded frames and the robot's joints in, chunks
    on the robot's clock out, the second referenced to the first one's schedule."""
    from humi.deploy.controller import RobotState
    from humi.deploy.highlevel_node import PolicySource
    from humi.robot import default_robot
    from tests.highlevel_data import RecordedCameras

    root, _, summary = trained
    policy = Policy.load(summary["checkpoint"], device="cpu")
    source = PolicySource(policy, RecordedCameras(str(root / "d.zarr"), 0))
    robot = default_robot()
    q = robot.natural_qpos

    def state(t):
        return RobotState(time=t, joint_pos=q[7:], joint_vel=np.zeros(29),
                          imu_lin_vel=np.zeros(3), imu_ang_vel=np.zeros(3), base_pos=q[:3],
                          base_quat=q[3:7])

    first = source.chunk(100.0, state(100.0))
    assert np.allclose(first.time, 100.0 + np.arange(1, 9) / 20.0)
    second = source.chunk(100.2, state(100.2))
    target_pos, _ = first.at(100.2)
    np.testing.assert_allclose(second.reference_pos, target_pos[0], atol=1e-9)


@TRAINED_GROUP
def test_the_joint_history_is_sampled_at_20_hz_from_the_50_hz_state_stream(trained):
    """Deployment feeds the source every 50 Hz state as it arrives; the policy's three steps
    are then 0.05 s apart, as in training, not the same state three times."""
    from humi.deploy.controller import RobotState
    from humi.deploy.highlevel_node import PolicySource
    from tests.highlevel_data import RecordedCameras

    root, _, summary = trained
    source = PolicySource(Policy.load(summary["checkpoint"], device="cpu"),
                          RecordedCameras(str(root / "d.zarr"), 0))
    rate = np.linspace(0.1, 2.9, 29)  # each joint moves at its own speed, rad/s

    def state(t):
        return RobotState(time=t, joint_pos=rate * t, joint_vel=rate, imu_lin_vel=np.zeros(3),
                          imu_ang_vel=np.zeros(3), base_pos=np.array([0, 0, 0.78]),
                          base_quat=np.array([1.0, 0, 0, 0]))

    for k in range(100):  # two seconds of the robot's state stream
        source.observe(state(10.0 + k / 50.0))
    t = 10.0 + 99 / 50.0 - 0.013  # between two states, as a chunk's time usually is
    history = source.joint_history(t)
    assert history.shape == (3, 29)
    np.testing.assert_allclose(history, np.outer(t - np.array([0.1, 0.05, 0.0]), rate),
                               atol=1e-9)
    assert np.all(np.diff(history, axis=0) > 0)  # three different states
    chunk = source.chunk(t + 0.013, state(t + 0.013))
    assert np.all(np.isfinite(chunk.pos))


def test_the_joint_history_buffer():
    from humi.deploy.joint_history import JointHistory
    from humi.errors import HumiError

    history = JointHistory(keep_s=0.5)
    with pytest.raises(HumiError, match="no robot state"):
        history.sample(0.0, 3, 0.05)
    for k in range(200):
        history.add(k * 0.02, np.array([k * 0.02]))
    history.add(1.0, np.array([99.0]))  # out of order: ignored
    assert len(history) <= 0.5 / 0.02 + 3
    np.testing.assert_allclose(history.sample(3.9, 3, 0.05)[:, 0], [3.8, 3.85, 3.9])
    np.testing.assert_allclose(history.sample(99.0, 2, 0.05)[:, 0], [3.98, 3.98])  # newest
