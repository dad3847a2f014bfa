"""Runs TWIST2's own sim2sim low level, ``deploy_real/server_low_level_g1_sim.py``
(``RealTimePolicyController.run``: their G1 model at 1 kHz, their observation, their policy at
50 Hz, their PD), against a Redis server on 127.0.0.1:6379 (Debian's ``redis-server``) whose
``action_body_unitree_g1_with_hands`` a motion server would write; here it is set to a new
reference at every policy step, a sway about their standing one. Records, at each policy step,
the robot state their code read, the reference it got, the observation it built and the action
their ONNX policy returned; stops after STEPS policy steps. Writes ``OUT.npz``.

    python twist2_sim_obs.py TWIST2_ROOT OUT.npz STEPS

Only their display is replaced (their README: the passive viewer needs a screen): a headless
stand-in for ``mujoco.viewer.launch_passive``'s handle. The policy is theirs, wrapped to
record what goes in and out.
"""

import json
import os
import sys
from pathlib import Path

import numpy as np
import redis

root, out, steps = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
os.chdir(root / "deploy_real")
sys.path.insert(0, str(root / "deploy_real"))

import mujoco.viewer  # noqa: E402
from data_utils.params import DEFAULT_MIMIC_OBS_G1  # noqa: E402


class _Headless:
    """What their controller uses of the passive viewer, without a screen."""

    def __init__(self) -> None:
        self.opt = mujoco.MjvOption()
        self.cam = mujoco.MjvCamera()

    def sync(self) -> None:
        pass

    def close(self) -> None:
        pass


mujoco.viewer.launch_passive = lambda *args, **kwargs: _Headless()

import server_low_level_g1_sim as sim  # noqa: E402


def reference(k: int) -> list[float]:
    """Their standing reference, swaying: velocities, height, tilt and joints all move."""
    ref = DEFAULT_MIMIC_OBS_G1.copy()
    ref[:2] = [0.2 * np.sin(0.3 * k), 0.1 * np.cos(0.2 * k)]
    ref[2] = 0.78 + 0.02 * np.sin(0.1 * k)
    ref[3:6] = [0.02 * np.sin(0.25 * k), 0.03 * np.cos(0.15 * k), 0.1 * np.sin(0.2 * k)]
    ref[6:] += 0.05 * np.sin(0.1 * k + np.arange(29))
    return ref.tolist()


class StopRecordingError(Exception):
    pass


client = redis.Redis(host="localhost", port=6379, db=0)
client.set("action_body_unitree_g1_with_hands", json.dumps(reference(0)))
for key, n in (("action_hand_left", 7), ("action_hand_right", 7), ("action_neck", 2)):
    client.set(f"{key}_unitree_g1_with_hands", json.dumps([0.0] * n))

controller = sim.RealTimePolicyController(
    xml_file=str(root / "assets/g1/g1_sim2sim_29dof.xml"),
    policy_path=str(root / "assets/ckpts/twist2_1017_20k.onnx"), device="cpu",
    limit_fps=False, policy_frequency=50)
record: dict[str, list] = {k: [] for k in ("qpos", "qvel", "reference", "obs", "action")}
theirs = controller.policy


def recording_policy(obs_tensor):
    d = controller.data  # the state their loop just read (no physics step in between)
    k = len(record["obs"])
    record["qpos"].append(d.qpos.copy())
    record["qvel"].append(d.qvel.copy())
    record["reference"].append(json.loads(client.get("action_body_unitree_g1_with_hands")))
    record["obs"].append(obs_tensor.numpy()[0].copy())
    action = theirs(obs_tensor)
    record["action"].append(action.numpy().squeeze().copy())
    client.set("action_body_unitree_g1_with_hands", json.dumps(reference(k + 1)))
    if k + 1 >= steps:
        raise StopRecordingError
    return action


controller.policy = recording_policy
controller.run()  # their loop prints the StopRecordingError and closes
np.savez(out, **{k: np.asarray(v) for k, v in record.items()})
