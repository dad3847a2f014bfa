"""Runs TWIST2's own motion server code, ``deploy_real/server_motion_lib.py``'s
``build_mimic_obs`` on their ``MotionLib`` (``pose/pose/utils/motion_lib_pkl.py``), for every
control step of a motion ``.pkl``, as their server streams it (``control_dt`` 0.02, ``--steps
1``). Writes ``OUT.npz`` with ``mimic`` ``(steps, 35)``.

    python twist2_mimic.py TWIST2_ROOT MOTION.pkl OUT.npz STEPS PRECISION

Only their hardware boundary is replaced (their README): ``isaacgym`` is imported but unused
by ``build_mimic_obs`` (an empty module stands in), and ``build_mimic_obs`` puts its tensors
on ``cuda`` (its module sees a torch whose ``device`` is the CPU). With PRECISION ``float64``
their motion library's ``torch.float`` tensors are made double, so that the comparison is of
the arithmetic, not of float32 rounding (``float32``: as they run it).
"""

import sys
import types
from pathlib import Path

import numpy as np
import torch

root, motion_file, out, steps, precision = sys.argv[1:6]
sys.path[:0] = [str(Path(root) / "deploy_real"), str(Path(root) / "pose")]
sys.modules["isaacgym"] = types.ModuleType("isaacgym")


class _TorchOn(types.ModuleType):
    """torch, except ``device`` (always the CPU) and, optionally, ``float``."""

    def __init__(self, dtype: torch.dtype) -> None:
        super().__init__("torch")
        self.float = dtype

    def __getattr__(self, name: str):
        return getattr(torch, name)

    @staticmethod
    def device(*_args, **_kwargs) -> torch.device:
        return torch.device("cpu")


import pose.utils.motion_lib_pkl as motion_lib_pkl  # noqa: E402
import server_motion_lib  # noqa: E402

dtype = torch.float64 if precision == "float64" else torch.float32
motion_lib_pkl.torch = _TorchOn(dtype)
server_motion_lib.torch = _TorchOn(dtype)

lib = motion_lib_pkl.MotionLib(motion_file, device="cpu")
tar_steps = torch.tensor([1], dtype=torch.int)
rows = []
for t_step in range(int(steps)):
    mimic, *_ = server_motion_lib.build_mimic_obs(lib, t_step, 0.02, tar_steps)
    rows.append(mimic)
np.savez(out, mimic=np.asarray(rows, dtype=np.float64))
