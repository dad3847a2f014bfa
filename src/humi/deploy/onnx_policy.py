"""The exported low-level student on onnxruntime, with its deployment metadata."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from humi.errors import InputError
from humi.lowlevel.policy_metadata import read_onnx_metadata


def cpu_session(path: Path, threads: int = 1):
    """An onnxruntime session of ``path`` on the CPU, ``threads`` for the graph's operators
    and one between them (the robot's 50 Hz loop must not compete for cores); a file it
    cannot load is an :class:`InputError`."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise InputError(f"{path}: onnxruntime cannot load it ({exc})") from None


class OnnxPolicy:
    """``actions = policy(observation)`` for one robot, single-threaded (the 50 Hz loop
    must not compete with the rest of the robot computer for cores)."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        self.path = Path(path)
        self.metadata = read_onnx_metadata(self.path)
        self.session = cpu_session(self.path, threads)
        inputs = self.session.get_inputs()
        self.input_name = inputs[0].name
        self.obs_dim = int(self.metadata["observation"]["dim"])
        if int(inputs[0].shape[-1]) != self.obs_dim:
            raise InputError(f"{self.path}: the graph takes {inputs[0].shape[-1]} numbers, the "
                            f"metadata says {self.obs_dim}")
        self.num_actions = len(self.metadata["action_joint_names"])

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, np.float32).reshape(1, self.obs_dim)
        if not np.all(np.isfinite(obs)):
            raise InputError("non-finite observation; refusing to run the policy on it")
        return self.session.run(None, {self.input_name: obs})[0][0]
