"""The five keypoints and the interfaces (keypoint sets) the hierarchy can command.

Plain names, no model: what the protocol, the student's observation and the commands'
options share (importing this loads nothing beyond the standard library).
"""

from __future__ import annotations

from typing import Literal

__all__ = ["BLIND_KEYPOINTS", "DEFAULT_INTERFACE", "INTERFACES", "KEYPOINT_NAMES",
           "SIGHTED_KEYPOINTS", "InterfaceName"]

KEYPOINT_NAMES: tuple[str, ...] = (
    "pelvis",
    "left_gripper",
    "right_gripper",
    "left_foot",
    "right_foot",
)
"""The five keypoints in their canonical order (DESIGN §2)."""

SIGHTED_KEYPOINTS: tuple[str, ...] = ("left_gripper", "right_gripper")
BLIND_KEYPOINTS: tuple[str, ...] = ("pelvis", "left_foot", "right_foot")

InterfaceName = Literal["ee", "ee_pelvis", "ee_pelvis_feet"]
"""The name of an interface: a key of :data:`INTERFACES`."""

INTERFACES: dict[InterfaceName, tuple[str, ...]] = {
    "ee": ("left_gripper", "right_gripper"),
    "ee_pelvis": ("pelvis", "left_gripper", "right_gripper"),
    "ee_pelvis_feet": KEYPOINT_NAMES,
}
"""The keypoint sets the hierarchy can command (the paper's interfaces); ``ee_pelvis``, the
grippers and the base, is the paper's default."""

DEFAULT_INTERFACE: InterfaceName = "ee_pelvis"
"""The paper's interface, the grippers and the base: every stage's default (one place)."""
