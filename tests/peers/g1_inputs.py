"""Runs the public HuMI pipeline's own training input transform, ``G1Inputs`` (and
``G1Outputs``) of ``openpi4OpenHLM/src/openpi/policies/g1_policy.py``, on frames of a LeRobot
dataset read by lerobot's ``LeRobotDataset``, as their openpi training feeds it: each
feature under ``observation/`` (the keys ``G1Inputs`` documents), images as lerobot returns
them (float32, channels first), the prompt, and a chunk of 10 actions, read as openpi's data
loader reads it (lerobot's ``delta_timestamps`` on the action key, one step apart at the
dataset's fps: one item, its images decoded once). Prints ``RESULT`` with,
per frame read, the state ``G1Inputs`` passes on, the image masks, the images' dtype and
shape, and the width of ``G1Outputs``' actions.

    python g1_inputs.py OPENHLM_ROOT DATASET_ROOT REPO_ID

Only what the copy in ../shared does not hold is supplied: openpi's ``transforms`` module
(``DataTransformFn``, the base class their transforms derive from, which only declares
``__call__``) and ``models.model.ModelType``, an enum. The transforms' bodies are theirs.
"""

import dataclasses
import enum
import json
import os
import sys
import types
from pathlib import Path

import numpy as np

root, dataset_root, repo_id = sys.argv[1:4]
os.environ["HF_HUB_OFFLINE"] = "1"

openpi = types.ModuleType("openpi")
transforms = types.ModuleType("openpi.transforms")


@dataclasses.dataclass(frozen=True)
class DataTransformFn:
    def __call__(self, data: dict) -> dict:
        raise NotImplementedError


transforms.DataTransformFn = DataTransformFn
models = types.ModuleType("openpi.models")
model = types.ModuleType("openpi.models.model")
model.ModelType = enum.Enum("ModelType", ["PI0", "PI0_FAST", "PI05"])
openpi.transforms, openpi.models, models.model = transforms, models, model
sys.modules.update({"openpi": openpi, "openpi.transforms": transforms,
                    "openpi.models": models, "openpi.models.model": model})
sys.path.insert(0, str(Path(root) / "src" / "openpi4OpenHLM" / "src" / "openpi" / "policies"))
import g1_policy  # noqa: E402
from lerobot.datasets.lerobot_dataset import (  # noqa: E402
    LeRobotDataset,
    LeRobotDatasetMetadata,
)

HORIZON = 10
fps = LeRobotDatasetMetadata(repo_id, root=dataset_root).fps
dataset = LeRobotDataset(repo_id, root=dataset_root, video_backend="pyav",
                         delta_timestamps={"actions": [k / fps for k in range(HORIZON)]})
inputs = g1_policy.G1Inputs(model_type=model.ModelType.PI05)
outputs = g1_policy.G1Outputs()
frames = []
for index in np.linspace(0, dataset.num_frames - HORIZON - 1, 4).astype(int):
    frame = dataset[int(index)]
    chunk = frame["actions"].numpy()  # (HORIZON, 34): this step's action and the next ones
    data = {f"observation/{name}": frame[name].numpy()
            for name in ("head_image_left", "left_wrist_image", "right_wrist_image", "state")}
    data |= {"actions": chunk, "prompt": frame["task"]}
    got = inputs(data)
    frames.append({
        "index": int(index), "state": np.asarray(got["state"]).tolist(),
        "chunk": chunk.tolist(),
        "actions_shape": list(np.asarray(got["actions"]).shape), "prompt": got["prompt"],
        "mask": {k: bool(v) for k, v in got["image_mask"].items()},
        "images": {k: [str(v.dtype), list(v.shape), int(v.max())]
                   for k, v in got["image"].items()},
        "output_width": int(outputs({"actions": np.pad(chunk, ((0, 0), (0, 2)))})
                            ["actions"].shape[1])})
print("RESULT", json.dumps({"frames": frames}), flush=True)
