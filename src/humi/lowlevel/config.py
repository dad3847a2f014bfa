"""The low-level trainings' configurations: every default written once, here. The command
line (``humi train lowlevel``, ``humi train lowlevel-student``) is generated from these
fields (:mod:`humi.config_arguments`), their docstrings its help. Importing this module
loads neither torch nor mjlab.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from humi.cliutil import positive_int
from humi.lowlevel.student import StudentObservationConfig


@dataclass(kw_only=True)
class RunConfig:
    """What both low-level trainings take."""

    motions: str
    """Motion files: a folder (humi process's DATASET/motions) or one .npz."""
    out: str
    """The run folder: TensorBoard logs and model_<iteration>.pt checkpoints."""
    num_envs: int = field(default=4096, metadata={"parse": positive_int})
    """Parallel environments (4096 on a GPU; a handful for a CPU smoke run)."""
    max_iterations: int = field(metadata={"parse": positive_int})
    """Learning iterations (rsl-rl's: 24 steps per environment each)."""
    device: str = "auto"
    """auto, cpu, cuda, cuda:1, ..."""
    seed: int = 42
    """Seed of the environments and the runner."""
    save_interval: int = field(default=500, metadata={"parse": positive_int})
    """Iterations between checkpoints."""


@dataclass(kw_only=True)
class LowLevelTrainConfig(RunConfig):
    """``humi train lowlevel``: PPO on Humi-Tracking-G1 (the teacher)."""

    out: str = "runs/lowlevel"
    """The run folder: TensorBoard logs and model_<iteration>.pt checkpoints."""
    max_iterations: int = field(default=30_000, metadata={"parse": positive_int})
    """Learning iterations (rsl-rl's: 24 steps per environment each)."""
    resume: bool = False
    """Continue the run folder's latest checkpoint (curricula included)."""
    gpus: int = field(default=1, metadata={"parse": positive_int})
    """GPUs on this host: above 1, one worker per GPU through torchrunx (mjlab's launcher),
    rsl-rl's all-reduce."""


@dataclass(kw_only=True)
class StudentTrainConfig(RunConfig):
    """``humi train lowlevel-student``: DAgger from a teacher checkpoint."""

    teacher: str
    """A `humi train lowlevel` checkpoint (model_<iteration>.pt)."""
    out: str = "runs/lowlevel_student"
    """The run folder: TensorBoard logs and model_<iteration>.pt checkpoints."""
    max_iterations: int = field(default=5_000, metadata={"parse": positive_int})
    """Learning iterations (rsl-rl's: 24 steps per environment each)."""
    student: StudentObservationConfig = field(default_factory=StudentObservationConfig)
    """The student's observation (the command line sets its interface and blind mode)."""
    hidden_dims: tuple[int, ...] = (1024, 512, 256)
    """The student's MLP, wider than the teacher's (its observation is five times longer)."""
    learning_rate: float = 1e-3
    """Adam's step size."""
    action_noise_std: float = 0.1
    """Std of the student's exploration noise in the rollouts (DAgger's visited states)."""
