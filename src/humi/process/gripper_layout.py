"""Which finger tags belong to which hand: the gripper layout, as configuration.

UMI numbers its grippers ``g = 0, 1, ...``; gripper ``g`` carries ``tags_per_gripper`` ArUco
ids from ``tags_per_gripper * g``, of which the first two are the finger tags (left finger
``6g``, right finger ``6g + 1``). Which gripper is on which hand is a choice of each
pipeline:

* ``umi`` (humi's default): gripper 0 is the **left** hand, gripper 1 the right;
* ``humi-openhlm``: the public HuMI pipeline (OpenHLM, ``src/HuMI4OpenHLM``,
  ``configs/htc/pose_mapping.yaml`` and ``generate_final.py``): the same tags, but gripper 0
  is the **right** hand.

Both use 16 mm tags (from the ArUco config) and UMI's depth gate, 0.072 ± 0.008 m. A
session stores its layout in ``session.json`` (``gripper_layout``), so every later step
reads the same one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

from humi.errors import HumiError, InputError, UnknownNameError

if TYPE_CHECKING:
    from humi.capture.session import Session

GRIPPER_ROLES = ("left_gripper", "right_gripper")


@dataclass(frozen=True)
class GripperLayout:
    name: str = "umi"
    """Preset name, or ``custom``."""
    grippers: dict[str, int] = field(
        default_factory=lambda: {"left_gripper": 0, "right_gripper": 1})
    """Gripper id of each hand's gripper."""
    tags_per_gripper: int = 6
    """ArUco ids reserved per gripper; the first two are its finger tags."""
    tag_size: float | None = None
    """Finger-tag side (m); None: the ArUco config's size for the id."""
    nominal_depth: float = 0.072
    """Finger tags' distance from the camera (m): the depth gate's centre."""
    depth_tolerance: float = 0.008
    """Half-width (m) of the depth gate."""

    def __post_init__(self) -> None:
        if set(self.grippers) != set(GRIPPER_ROLES):
            raise InputError(f"gripper layout {self.name!r}: needs a gripper id for each of "
                            f"{list(GRIPPER_ROLES)}, has {sorted(self.grippers)}")
        ids = list(self.grippers.values())
        if len(set(ids)) != len(ids) or min(ids) < 0:
            raise InputError(f"gripper layout {self.name!r}: gripper ids must be distinct and "
                            f">= 0, not {self.grippers}")
        if self.tags_per_gripper < 2 or not self.depth_tolerance > 0 or not (
                self.nominal_depth > 0):
            raise InputError(f"gripper layout {self.name!r}: needs tags_per_gripper >= 2 and a "
                            "positive depth gate")

    def gripper_id(self, role: str) -> int:
        return self.grippers[role]

    def finger_tags(self, role: str) -> tuple[int, int]:
        g = self.grippers[role] * self.tags_per_gripper
        return g, g + 1

    def role_of_gripper(self, gripper_id: int) -> str | None:
        return next((r for r, g in self.grippers.items() if g == gripper_id), None)

    def gripper_of_tag(self, tag_id: int) -> int | None:
        """The gripper whose finger tag ``tag_id`` is, or None for any other tag."""
        g, k = divmod(int(tag_id), self.tags_per_gripper)
        return g if k in (0, 1) else None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict | str) -> GripperLayout:
        """A layout from ``session.json`` (a dict, or a preset's name)."""
        if isinstance(data, str):
            return preset(data)
        try:
            return cls(**{**data, "grippers": {str(k): int(v)
                                               for k, v in data["grippers"].items()}})
        except (TypeError, KeyError, ValueError, AttributeError) as exc:
            raise InputError(f"not a gripper layout ({exc}): {data!r}") from None


PRESETS = {
    "umi": GripperLayout(),
    "humi-openhlm": GripperLayout("humi-openhlm", {"right_gripper": 0, "left_gripper": 1}),
}


def preset(name: str) -> GripperLayout:
    if name not in PRESETS:
        raise UnknownNameError("gripper layout", name, sorted(PRESETS))
    return replace(PRESETS[name])


def recorded_layout(session: Session) -> GripperLayout:
    """The gripper layout a session records (``session.json``'s ``gripper_layout``; UMI's
    when it records none); a bad one is an :class:`InputError` naming the file."""
    try:
        return GripperLayout.from_dict(session.meta.get("gripper_layout", "umi"))
    except HumiError as exc:
        raise InputError(f"{session.path / 'session.json'}: gripper_layout: {exc}") from None
