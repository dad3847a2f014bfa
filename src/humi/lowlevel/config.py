"""The low-level commands' configurations: every default written once, here. The command
lines (``humi train lowlevel``, ``humi train lowlevel-student``, ``humi eval lowlevel``,
``humi eval sim2sim``, ``humi export lowlevel``) are generated from these fields
(:mod:`humi.cli.config_arguments`), their docstrings their help. Importing this module loads
neither torch nor mjlab.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from humi.lowlevel.student import StudentObservationConfig
from humi.parsers import host_list, positive_int


@dataclass(kw_only=True)
class RunConfig:
    """What both low-level trainings take."""

    motions: tuple[str, ...]
    """Motion files: a folder (humi process's DATASET/motions) or one .npz; several folders
    train on all their motions (they must share the rate and the joint order)."""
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

    def __post_init__(self) -> None:
        if isinstance(self.motions, str | Path):  # one folder or file, given as one path
            self.motions = (str(self.motions),)
        self.motions = tuple(str(m) for m in self.motions)

    def motion_source(self) -> str:
        """What the environment reads: the one folder or file given, or for several folders
        one folder of links to all their files (``out/motions``), checked as one library."""
        if len(self.motions) == 1:
            return self.motions[0]
        from humi.datasets import MotionLibrary

        return str(MotionLibrary(list(self.motions)).link_into(Path(self.out) / "motions"))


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
    """GPUs on each host: above 1, one worker per GPU through torchrunx (mjlab's launcher),
    rsl-rl's all-reduce."""
    hosts: tuple[str, ...] = field(default=("localhost",), metadata={"parse": host_list})
    """Hosts to train on, comma-separated (HOST[,HOST...]; torchrunx reaches them over SSH and
    runs --gpus workers on each; docs/lowlevel.md)."""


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


@dataclass
class LowLevelEvalConfig:
    checkpoint: Path
    """A teacher (`humi train lowlevel`) or student (`humi train lowlevel-student`)
    checkpoint."""
    motions: Path
    """Motion files: a folder (humi process's DATASET/motions) or one .npz."""
    device: str = "cpu"
    """Torch device for the simulation and the policy: cpu, cuda, cuda:N or auto."""
    max_steps: int | None = field(default=None, metadata={"parse": positive_int})
    """Stop after this many control steps (default: every motion to its end)."""
    json: bool = False
    """Print the result as JSON."""


@dataclass
class ExportConfig:
    checkpoint: Path
    """A `humi train lowlevel-student` checkpoint."""
    out: Path = Path("policy.onnx")
    """The ONNX file to write."""
