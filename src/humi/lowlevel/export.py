"""``humi export lowlevel``: the distilled student as an ONNX file the robot runs.

The graph is rsl-rl's deterministic student (observation normaliser, MLP, mean action),
exported with torch's TorchScript-based exporter at opset 18 as mjlab does, with a batch
axis of 1 (the robot runs one). Its metadata holds, as mjlab's exporter records them,
``joint_names``, ``joint_stiffness``, ``joint_damping``, ``default_joint_pos`` and
``action_scale`` (comma-separated), and under ``humi`` the whole deployment description as
JSON (:func:`humi.lowlevel.distill.deployment_metadata`): the observation layout and
interface, the action joints, the gripper transmission, the keypoint offsets, and the robot
model (:func:`robot_model_entry`: the training scene as mesh-free MJCF). The file is all the
robot's computer needs: it reads neither mjlab nor its asset files
(:func:`humi.lowlevel.policy_metadata.robot_model`).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from humi.errors import InputError
from humi.lowlevel.checkpoint import load_student

__all__ = ["check_export", "export_lowlevel"]

MJLAB_KEYS = ("joint_names", "joint_stiffness", "joint_damping", "default_joint_pos",
              "action_scale")


def export_lowlevel(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the student of ``checkpoint`` to ``out`` (.onnx) with its metadata."""
    import onnx

    model, meta = load_student(checkpoint)
    meta = {**meta, "robot_model": robot_model_entry()}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    graph = model.as_onnx(verbose=False).to("cpu").eval()
    tmp = out.with_name(out.name + ".tmp")
    torch.onnx.export(graph, graph.get_dummy_inputs(), str(tmp), export_params=True,
                      opset_version=18, input_names=["obs"], output_names=["actions"],
                      dynamic_axes={}, dynamo=False)
    proto = onnx.load(str(tmp))
    for key, value in onnx_metadata_entries(meta).items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(proto, str(tmp))
    tmp.replace(out)
    return out


def robot_model_entry() -> dict:
    """The ``robot_model`` metadata: the training scene without meshes
    (:func:`humi.lowlevel.scene.mesh_free_scene_xml`), its robot name prefix and the control
    decimation."""
    from humi.lowlevel.scene import PREFIX, mesh_free_scene_xml

    xml, decimation = mesh_free_scene_xml()
    return {"mjcf": xml, "prefix": PREFIX, "decimation": decimation}


def onnx_metadata_entries(meta: dict) -> dict[str, str]:
    """mjlab's comma-separated keys (full precision here) and humi's JSON."""
    entries = {}
    for key in MJLAB_KEYS:
        value = meta[key]
        entries[key] = ",".join(v if isinstance(v, str) else repr(float(v)) for v in value)
    entries["humi"] = json.dumps(meta)
    return entries


def check_export(checkpoint: str | Path, onnx_path: str | Path, samples: int = 8,
                 seed: int = 0) -> float:
    """Largest difference between onnxruntime and the torch student on random observations
    (normal, scaled like the normaliser's inputs); raises above 1e-5."""
    import numpy as np
    import onnxruntime as ort
    from tensordict import TensorDict

    model, meta = load_student(checkpoint)
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        x = rng.normal(size=(1, meta["observation"]["dim"])).astype(np.float32)
        a = session.run(None, {session.get_inputs()[0].name: x})[0]
        with torch.no_grad():
            b = model(TensorDict({"student": torch.from_numpy(x)}, batch_size=[1])).numpy()
        worst = max(worst, float(np.abs(a - b).max()))
    if worst > 1e-5:
        raise InputError(f"{onnx_path}: onnxruntime differs from torch by {worst:.2e} (> 1e-5)")
    return worst
