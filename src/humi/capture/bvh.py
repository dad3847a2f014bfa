r"""BVH motion capture: parsing and forward kinematics.

A BVH file is a joint hierarchy (``OFFSET`` from the parent, ``CHANNELS``) followed by one
row of channel values per frame. Each joint's local transform is a translation
(``OFFSET`` plus any position channels; the root's ``OFFSET`` is *added*, as family C in
``shared/data/mocap`` needs) and a rotation composed in channel order about the moving axes:
channels ``Zrotation Yrotation Xrotation`` give :math:`R = R_z(\alpha) R_y(\beta) R_x(\gamma)`.
Forward kinematics chains them, :math:`T_j = T_{\mathrm{parent}(j)}\,T^{\mathrm{local}}_j`.

Results stay in the file's own axes and units; :mod:`humi.capture.mocap` converts them.
Any defect (truncated motion, a wrong channel count, a broken hierarchy) raises
:class:`~humi.errors.HumiError` with the line it happened on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.errors import InputError
from humi.geometry import quat_from_euler, quat_identity, quat_multiply, quat_rotate

_ROTATION_CHANNELS = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POSITION_CHANNELS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}


@dataclass(frozen=True)
class BVHJoint:
    name: str
    parent: int  # -1 for the root
    offset: np.ndarray  # (3,)
    channels: tuple[str, ...]
    channel_start: int  # column of the first channel in a motion row
    end_site: np.ndarray | None  # offset of the End Site child, if any


@dataclass(frozen=True)
class BVHClip:
    """A parsed BVH file: hierarchy, frame time and the raw ``(F, C)`` channel values."""

    path: Path
    joints: tuple[BVHJoint, ...]
    frame_time: float
    motion: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise InputError(f"{self.path.name}: no joint named {name!r}") from None

    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """Global joint positions ``(F, J, 3)`` and wxyz orientations ``(F, J, 4)``."""
        n = self.num_frames
        pos = np.zeros((n, len(self.joints), 3))
        quat = np.zeros((n, len(self.joints), 4))
        for j, joint in enumerate(self.joints):
            local_t = np.broadcast_to(joint.offset, (n, 3)).copy()
            axes = ""
            cols: list[int] = []
            for c, channel in enumerate(joint.channels):
                col = joint.channel_start + c
                if channel in _POSITION_CHANNELS:
                    local_t[:, _POSITION_CHANNELS[channel]] += self.motion[:, col]
                else:
                    axes += _ROTATION_CHANNELS[channel]
                    cols.append(col)
            local_q = (
                quat_from_euler(self.motion[:, cols], axes, degrees=True)
                if axes
                else quat_identity((n,))
            )
            if joint.parent < 0:
                pos[:, j] = local_t
                quat[:, j] = local_q
            else:
                pq = quat[:, joint.parent]
                pos[:, j] = pos[:, joint.parent] + quat_rotate(pq, local_t)
                quat[:, j] = quat_multiply(pq, local_q)
        return pos, quat

    def rest_positions(self) -> np.ndarray:
        """``(J, 3)`` joint positions with every channel at zero (the rest pose)."""
        out = np.zeros((len(self.joints), 3))
        for j, joint in enumerate(self.joints):
            out[j] = joint.offset + (out[joint.parent] if joint.parent >= 0 else 0.0)
        return out


class _Tokens:
    """Whitespace tokens with their line numbers, for error messages."""

    def __init__(self, lines: list[str], path: Path) -> None:
        self.items = [(tok, i + 1) for i, line in enumerate(lines) for tok in line.split()]
        self.pos = 0
        self.path = path

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise InputError(f"{self.path.name}: file ends while reading {what}")
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def expect(self, word: str) -> None:
        tok = self.next(repr(word))
        if tok != word:
            raise InputError(f"{self.path.name}:{self.line}: expected {word!r}, found {tok!r}")

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise InputError(
                f"{self.path.name}:{self.line}: expected a number for {what}, found {tok!r}"
            ) from None

    @property
    def line(self) -> int:
        return self.items[max(self.pos - 1, 0)][1] if self.items else 0


def read_bvh(path: str | Path) -> BVHClip:
    """Parse a BVH file (any line endings). Raises :class:`HumiError` on any defect."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    lines = text.splitlines()  # universal newlines: CRLF, LF and mixed files alike
    try:
        motion_line = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    except StopIteration:
        raise InputError(f"{path.name}: no MOTION section (truncated or not a BVH file)") from None
    tokens = _Tokens(lines[:motion_line], path)
    if tokens.next("the header") != "HIERARCHY":
        raise InputError(f"{path.name}: does not start with HIERARCHY (not a BVH file)")
    joints: list[BVHJoint] = []
    kind = tokens.next("the root")
    if kind != "ROOT":
        raise InputError(f"{path.name}:{tokens.line}: expected ROOT, found {kind!r}")
    channel_count = _parse_joint(tokens, joints, parent=-1, channel_start=0)
    if tokens.pos != len(tokens.items):
        raise InputError(f"{path.name}:{tokens.line}: unexpected {tokens.next('')!r} after ROOT")

    frames, frame_time, first_row = _parse_motion_header(lines, motion_line, path)
    rows = [line for line in lines[first_row:] if line.strip()]
    if len(rows) < frames:
        raise InputError(f"{path.name}: truncated: declares {frames} frames but holds {len(rows)}")
    motion = np.empty((frames, channel_count))
    for f, row in enumerate(rows[:frames]):
        values = row.split()
        if len(values) != channel_count:
            raise InputError(
                f"{path.name}: frame {f} has {len(values)} values, the hierarchy declares "
                f"{channel_count} channels (truncated or corrupt)"
            )
        try:
            motion[f] = [float(v) for v in values]
        except ValueError:
            raise InputError(f"{path.name}: frame {f} holds a non-number") from None
    if not np.all(np.isfinite(motion)):
        raise InputError(f"{path.name}: motion holds NaN or infinite values")
    return BVHClip(path, tuple(joints), frame_time, motion)


def _parse_joint(tokens: _Tokens, joints: list[BVHJoint], parent: int, channel_start: int) -> int:
    name = tokens.next("a joint name")
    tokens.expect("{")
    tokens.expect("OFFSET")
    offset = np.array([tokens.number(f"the OFFSET of {name}") for _ in range(3)])
    tokens.expect("CHANNELS")
    count = int(tokens.number(f"the channel count of {name}"))
    channels = tuple(tokens.next(f"the channels of {name}") for _ in range(count))
    for channel in channels:
        if channel not in _ROTATION_CHANNELS and channel not in _POSITION_CHANNELS:
            raise InputError(f"{tokens.path.name}:{tokens.line}: unknown channel {channel!r}")
    index = len(joints)
    joints.append(BVHJoint(name, parent, offset, channels, channel_start, None))
    next_channel = channel_start + count
    while True:
        tok = tokens.next(f"the body of joint {name}")
        if tok == "}":
            return next_channel
        if tok == "JOINT":
            next_channel = _parse_joint(tokens, joints, index, next_channel)
        elif tok == "End":
            tokens.expect("Site")
            tokens.expect("{")
            tokens.expect("OFFSET")
            end = np.array([tokens.number("an End Site OFFSET") for _ in range(3)])
            tokens.expect("}")
            j = joints[index]
            joints[index] = BVHJoint(j.name, j.parent, j.offset, j.channels, j.channel_start, end)
        else:
            raise InputError(f"{tokens.path.name}:{tokens.line}: unexpected {tok!r} in {name}")


def _parse_motion_header(lines: list[str], motion_line: int, path: Path) -> tuple[int, float, int]:
    header = [
        (i, line.strip())
        for i, line in enumerate(lines[motion_line + 1 :], motion_line + 1)
        if line.strip()
    ][:2]
    if (
        len(header) < 2
        or not header[0][1].startswith("Frames:")
        or not header[1][1].startswith("Frame Time:")
    ):
        raise InputError(f"{path.name}: MOTION lacks 'Frames:' and 'Frame Time:' lines")
    try:
        frames = int(header[0][1].split(":", 1)[1])
        frame_time = float(header[1][1].split(":", 1)[1])
    except ValueError:
        raise InputError(f"{path.name}: unreadable 'Frames:' or 'Frame Time:' line") from None
    if frames < 1 or not frame_time > 0:
        raise InputError(f"{path.name}: needs at least one frame and a positive frame time")
    return frames, frame_time, header[1][0] + 1
