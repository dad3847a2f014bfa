"""The interop commands' configuration: every default written once, here; ``humi export
openhlm``, ``humi export lerobot`` and ``humi serve-trackers`` generate their options from
these fields (:mod:`humi.cli.config_arguments`). Importing this module loads nothing beyond the
standard library.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from humi.errors import ConfigError
from humi.parsers import nonnegative_float, positive_float, rate_hz, tcp_port, unit_fraction
from humi.robot.keypoints import DEFAULT_INTERFACE, InterfaceName

__all__ = ["RPC_PORT", "LeRobotExportConfig", "OpenHLMExportConfig", "TrackerServerConfig"]

RPC_PORT = 4242
"""The public HuMI recorder's tracker RPC port."""


@dataclass
class OpenHLMExportConfig:
    delay: float = field(default=0.2, metadata={"parse": nonnegative_float})
    """Action = state this much later, s (their teleop_delay_sec)."""
    hand_threshold: float = field(default=0.7, metadata={"parse": unit_fraction})
    """Opening fraction above which the hand action is open (their hand_action_threshold)."""
    fps: float = field(default=30.0, metadata={"parse": rate_hz})
    """Steps per second: theirs is half the GoPro's 60 fps (downsample_stride 2), and their
    openpi converter takes 30 as given."""


@dataclass
class LeRobotExportConfig:
    repo_id: str = "humi/dataset"
    """The dataset's repo id, USER/NAME, recorded in it; nothing is pushed."""
    keypoints: InterfaceName | None = None
    """Which keypoints the action holds, for the humi layout (default ee_pelvis: the paper's
    interface, pelvis and grippers); the openhlm layout's actions are fixed by theirs."""
    layout: Literal["humi", "openhlm"] = "humi"
    """humi: humi's features at the dataset's rate (docs/formats.md); openhlm: the public
    HuMI pipeline's openpi features (34-D state and actions, 30 fps), as their
    convert_g1_data_to_lerobot_multi.py makes of humi export openhlm."""

    def __post_init__(self) -> None:
        if "/" not in self.repo_id.strip("/"):
            raise ConfigError(f"--repo-id {self.repo_id!r}: use USER/NAME")
        if self.layout == "openhlm" and self.keypoints is not None:
            raise ConfigError(f"--keypoints {self.keypoints} with --layout openhlm: their "
                              "layout's state and actions are fixed (34 numbers); leave "
                              "--keypoints out, or use --layout humi")

    @property
    def interface(self) -> InterfaceName:
        """The humi layout's keypoints."""
        return self.keypoints or DEFAULT_INTERFACE


@dataclass
class TrackerServerConfig:
    source: str
    """openvr[:MAP.json], bvh:FILE or replay:SESSION."""
    port: int = field(default=RPC_PORT, metadata={"parse": tcp_port})
    """The RPC's port."""
    bind: str = "127.0.0.1"
    """Interface to listen on (0.0.0.0 for every one: the RPC has no authentication)."""
    out: Path = Path("recordings_htc")
    """Where start/stop_recording write episode files."""
    calibration: Path | None = None
    """Raw-tracker sources: the calibrated session whose offsets apply."""
    duration: float | None = field(default=None, metadata={"parse": positive_float})
    """Stop after this many seconds (default: until Ctrl-C)."""
