r"""Human motion capture (BVH) as a keypoint :class:`~humi.capture.source.Source`.

It stands in for a demonstrator wearing trackers: the hips, hands and feet of a real human
skeleton become the five robot keypoint frames, unscaled, exactly as HuMI treats tracker
poses.

**Axes and units.** The three skeleton families of ``shared/data/mocap`` are Y-up with the
character facing +Z and its left on +X in the rest pose. The world is z-up with the
character facing +x and its left on +y, so :math:`p_w = M p_b` with :math:`M` the cyclic
permutation :math:`(x, y, z)_w = (z, x, y)_b`, and orientations conjugate,
:math:`R_w = M R_b M^\top`. Lengths are scaled to metres per family.

**Keypoint frames.** A joint's global rotation :math:`G_j(t)` is the identity in the rest
pose. Each keypoint frame gets a fixed rest alignment :math:`A_k` so that, in the rest
pose, it points like the robot frame would: the gripper's +x along the forearm
(elbow to wrist), the foot's +x along the horizontal heel-to-toe direction, z up
otherwise (:math:`A_k` is the shortest arc from +x to that direction; for a T-pose that is
a 90° yaw). Then :math:`q_k(t) = M\,G_j(t)\,M^\top A_k`. Positions are offset in that frame:
the gripper TCP lies ``hand_to_tcp`` ahead of the wrist, the sole ``ankle_height`` below
the ankle (and ``sole_forward`` ahead, like the robot's foot site).

**Calibration.** The floor is the low percentile of the lowest foot point (ankle, toe, toe
tip); the ankle height is its median above the floor while the foot is planted; the
standing pelvis height is the 90th percentile of the hips' height while both feet are
planted. The world is shifted so the floor is z = 0.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from humi.capture.bvh import BVHClip, read_bvh
from humi.capture.source import PoseFrame, Source, frames_of
from humi.errors import ConfigError, InputError
from humi.geometry import (
    matrix_to_quat,
    quat_between,
    quat_conjugate,
    quat_multiply,
    quat_rotate,
)
from humi.keypoints import KeypointTargets, pelvis_height_scale
from humi.parsers import positive_float
from humi.robot import KEYPOINT_NAMES

CMU_UNIT = 0.0254 / 0.45  # CMU ASF length unit: 1/0.45 inch, in metres (0.056444 m)


@dataclass(frozen=True)
class SkeletonMapping:
    """Which BVH joints stand for the keypoints, and the file's length unit."""

    family: str
    pelvis: str
    left_hand: str
    right_hand: str
    left_elbow: str
    right_elbow: str
    left_foot: str
    right_foot: str
    left_toe: str
    right_toe: str
    left_hip: str
    right_hip: str
    metres_per_unit: float
    skip_frames: int = 0
    """Leading frames to drop (family A starts with a synthetic T-pose)."""

    def joints(self) -> dict[str, str]:
        return {
            k: v
            for k, v in self.__dict__.items()
            if k not in ("family", "metres_per_unit", "skip_frames")
        }


SKELETON_FAMILIES: dict[str, SkeletonMapping] = {
    "A": SkeletonMapping(
        "A",
        "Hips",
        "LeftHand",
        "RightHand",
        "LeftForeArm",
        "RightForeArm",
        "LeftFoot",
        "RightFoot",
        "LeftToeBase",
        "RightToeBase",
        "LeftUpLeg",
        "RightUpLeg",
        CMU_UNIT,
        1,
    ),
    "B": SkeletonMapping(
        "B",
        "Hips",
        "LeftWrist",
        "RightWrist",
        "LeftElbow",
        "RightElbow",
        "LeftAnkle",
        "RightAnkle",
        "LeftToe",
        "RightToe",
        "LeftHip",
        "RightHip",
        CMU_UNIT,
        0,
    ),
    "C": SkeletonMapping(
        "C",
        "CC_Base_Hip",
        "CC_Base_L_Hand",
        "CC_Base_R_Hand",
        "CC_Base_L_Forearm",
        "CC_Base_R_Forearm",
        "CC_Base_L_Foot",
        "CC_Base_R_Foot",
        "CC_Base_L_ToeBase",
        "CC_Base_R_ToeBase",
        "CC_Base_L_Thigh",
        "CC_Base_R_Thigh",
        0.01,
        0,
    ),
}
"""cgspeed MotionBuilder (A), cgspeed 3dsMax (B), iClone CC3 (C): see ``data/mocap/README``."""

# Y-up BVH to z-up world: rows are the world axes in BVH coordinates.
_Y_UP_TO_Z_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def detect_mapping(clip: BVHClip) -> SkeletonMapping:
    """The skeleton family whose joints the clip has; a clear error when none fits."""
    names = set(clip.joint_names)
    for mapping in SKELETON_FAMILIES.values():
        if set(mapping.joints().values()) <= names:
            return mapping
    needed = "; ".join(
        f"{fam}: {', '.join(sorted(set(m.joints().values()) - names))}"
        for fam, m in SKELETON_FAMILIES.items()
    )
    raise InputError(
        f"{clip.path.name}: the skeleton lacks the hips, hands and feet joints of every known "
        f"family (missing per family: {needed}); pass an explicit mapping"
    )


LEG_LENGTH_M = 0.85
"""A typical adult's hip-to-ankle length in the rest pose (0.7 to 1.0 m)."""
UNITS = {"the family's unit": None, "metres": 1.0, "centimetres": 0.01, "millimetres": 0.001,
         "inches": 0.0254, "CMU units (1/0.45 in)": CMU_UNIT, "feet": 0.3048}
"""The length units BVH exporters write, tried in this order."""


def detect_unit(clip: BVHClip, mapping: SkeletonMapping) -> tuple[float, str]:
    """``(metres_per_unit, name)`` of a clip's lengths, from its skeleton: the unit that makes
    the rest pose's left hip-to-ankle length a human one (0.55 to 1.25 m), the family's own
    first, then the nearest to :data:`LEG_LENGTH_M`."""
    rest = clip.rest_positions()
    leg = float(np.linalg.norm(rest[clip.index(mapping.left_foot)]
                               - rest[clip.index(mapping.left_hip)]))
    if not leg > 0:
        raise ConfigError(f"{clip.path.name}: the rest pose has no leg length; pass --bvh-scale")
    found = []
    for name, unit in UNITS.items():
        own = unit is None
        unit = mapping.metres_per_unit if own else unit
        if 0.55 <= leg * unit <= 1.25:  # the family's own unit wins when it fits
            found.append((-1.0 if own else abs(np.log(leg * unit / LEG_LENGTH_M)), unit, name))
    if not found:
        tried = ", ".join(list(UNITS)[1:])
        raise ConfigError(f"{clip.path.name}: a leg {leg:.4g} units long is no human leg in "
                        f"{tried}; pass --bvh-scale METRES_PER_UNIT")
    _, unit, name = min(found)
    return unit, name


@dataclass
class MocapConfig:
    """How a human skeleton becomes the five keypoint frames."""

    mapping: SkeletonMapping | None = None
    """None: detected from the joint names."""
    up_axis: str = "y"
    """The BVH up axis: ``"y"`` (all three families) or ``"z"``."""
    metres_per_unit: float | None = field(default=None, metadata={"parse": positive_float})
    """BVH only: the file's length unit in metres (centimetres 0.01, inches 0.0254, CMU's
    0.0564); None: found from the skeleton's leg length (detect_unit)."""
    hand_to_tcp: float = field(default=0.18, metadata={"parse": positive_float})
    """BVH only: wrist joint to the gripper TCP, m (between the fingertips of a hand-held UMI
    gripper)."""
    sole_forward: float = 0.04
    """Sole point ahead of the ankle (the robot's foot site is 4 cm ahead of its ankle)."""
    ankle_height: float | None = None
    """Ankle above the sole; None: calibrated from planted feet."""
    floor_height: float | None = None
    """Floor height in the converted world before shifting; None: calibrated."""
    standing_pelvis_height: float | None = None
    """The demonstrator's standing pelvis height; None: calibrated."""
    planted_speed: float = 0.25
    """A foot slower than this (m/s) and near its lowest counts as planted."""


MOCAP_CALIBRATED = ("mapping", "up_axis", "sole_forward", "ankle_height", "floor_height",
                    "standing_pelvis_height", "planted_speed")
"""MocapConfig fields found from the recording (or fixed by the skeleton), not options."""


@dataclass(frozen=True)
class StandingCalibration:
    """What the standing calibration found, in metres."""

    floor_height: float
    ankle_height: float
    standing_pelvis_height: float
    reference_frame: int
    """The standing frame where the keypoint frames are aligned to the body (see above)."""


@dataclass
class BVHSource(Source):
    """A BVH clip as a keypoint source (see the module docstring for the conversion)."""

    path: str | Path
    config: MocapConfig = field(default_factory=MocapConfig)

    def __post_init__(self) -> None:
        self.clip = read_bvh(self.path)
        self.mapping = self.config.mapping or detect_mapping(self.clip)
        for role, joint in self.mapping.joints().items():
            if joint not in self.clip.joint_names:
                raise InputError(f"{self.clip.path.name}: mapped {role} joint {joint!r} not found")
        if self.clip.num_frames <= self.mapping.skip_frames:
            raise InputError(f"{self.clip.path.name}: no frames left after skipping the T-pose")
        self.rate = self.clip.fps
        self._targets, self.calibration = self._convert()

    def targets(self) -> KeypointTargets:
        """The whole clip as the demonstrator's keypoint targets, floor at z = 0."""
        return self._targets

    def robot_targets(self, robot_standing_pelvis_height: float | None = None
                      ) -> KeypointTargets:
        """The whole clip in the robot's keypoint convention: the pelvis height scaled by the
        robot's (the G1 model's by default) over the performer's standing pelvis height."""
        return self._targets.in_robot_convention(pelvis_height_scale(
            self.calibration.standing_pelvis_height, robot_standing_pelvis_height))

    def frames(self) -> Iterator[PoseFrame]:
        return frames_of(self._targets)

    def _convert(self) -> tuple[KeypointTargets, StandingCalibration]:
        cfg, mp, clip = self.config, self.mapping, self.clip
        if cfg.up_axis == "y":
            axes = _Y_UP_TO_Z_UP
        elif cfg.up_axis == "z":
            axes = np.eye(3)
        else:
            raise InputError(f"up axis must be 'y' or 'z', not {cfg.up_axis!r}")
        axes_q = matrix_to_quat(axes)
        scale = cfg.metres_per_unit or detect_unit(clip, mp)[0]
        self.metres_per_unit = scale
        bvh_pos, bvh_quat = clip.forward_kinematics()
        bvh_pos, bvh_quat = bvh_pos[mp.skip_frames :], bvh_quat[mp.skip_frames :]
        time = np.arange(len(bvh_pos)) * clip.frame_time
        pos = scale * np.einsum("ij,fkj->fki", axes, bvh_pos)
        quat = quat_multiply(quat_multiply(axes_q, bvh_quat), quat_conjugate(axes_q))

        def jid(role: str) -> int:
            return clip.index(getattr(mp, role))

        toe_tip = {}
        for side in ("left", "right"):
            toe = clip.joints[jid(f"{side}_toe")]
            tip = pos[:, jid(f"{side}_toe")]
            if toe.end_site is not None:
                tip = tip + quat_rotate(quat[:, jid(f"{side}_toe")], scale * axes @ toe.end_site)
            toe_tip[side] = tip
        calib = self._calibrate(time, pos, jid, toe_tip)

        ref = calib.reference_frame
        lateral = pos[ref, jid("left_hip")] - pos[ref, jid("right_hip")]
        lateral[2] = 0.0
        if np.linalg.norm(lateral) < 1e-6:
            raise InputError(f"{clip.path.name}: hip joints coincide; cannot find the facing")
        # Upright frame facing away from the body at the reference frame: y to the left.
        pelvis_frame = quat_between([0.0, 1.0, 0.0], lateral)
        out_pos = np.empty((len(time), len(KEYPOINT_NAMES), 3))
        out_quat = np.empty((len(time), len(KEYPOINT_NAMES), 4))

        def aligned(joint: int, frame_at_ref: np.ndarray) -> np.ndarray:
            # A_k = G_j(ref)^-1 F_k(ref), so q_k(t) = G_j(t) A_k equals F_k at the reference.
            return quat_multiply(
                quat[:, joint], quat_multiply(quat_conjugate(quat[ref, joint]), frame_at_ref)
            )

        out_pos[:, 0] = pos[:, jid("pelvis")]
        out_quat[:, 0] = aligned(jid("pelvis"), pelvis_frame)
        forward = quat_rotate(pelvis_frame, [1.0, 0.0, 0.0])
        for k, side in ((1, "left"), (2, "right")):
            hand = jid(f"{side}_hand")
            forearm = pos[ref, hand] - pos[ref, jid(f"{side}_elbow")]
            frame = quat_multiply(quat_between(forward, forearm), pelvis_frame)
            out_quat[:, k] = aligned(hand, frame)
            out_pos[:, k] = pos[:, hand] + quat_rotate(out_quat[:, k], [cfg.hand_to_tcp, 0, 0])
        for k, side in ((3, "left"), (4, "right")):
            foot = jid(f"{side}_foot")
            heel_to_toe = pos[ref, jid(f"{side}_toe")] - pos[ref, foot]
            heel_to_toe[2] = 0.0
            frame = quat_multiply(quat_between(forward, heel_to_toe), pelvis_frame)
            out_quat[:, k] = aligned(foot, frame)
            sole = [cfg.sole_forward, 0.0, -calib.ankle_height]
            out_pos[:, k] = pos[:, foot] + quat_rotate(out_quat[:, k], sole)
        out_pos[..., 2] -= calib.floor_height
        return KeypointTargets.create(time, out_pos, out_quat), calib

    def _calibrate(
        self, time: np.ndarray, pos: np.ndarray, jid, toe_tip: dict[str, np.ndarray]
    ) -> StandingCalibration:
        cfg = self.config
        lowest = np.minimum.reduce(
            [
                np.minimum(
                    pos[:, jid(f"{s}_foot"), 2],
                    np.minimum(pos[:, jid(f"{s}_toe"), 2], toe_tip[s][:, 2]),
                )
                for s in ("left", "right")
            ]
        )
        floor = (
            cfg.floor_height if cfg.floor_height is not None else float(np.percentile(lowest, 2.0))
        )
        planted = {}
        ankle_heights = []
        for side in ("left", "right"):
            ankle = pos[:, jid(f"{side}_foot")]
            height = ankle[:, 2] - floor
            speed = (
                np.linalg.norm(np.gradient(ankle, time, axis=0), axis=1)
                if len(time) > 1
                else np.zeros(len(time))
            )
            near = height < np.percentile(height, 10.0) + 0.03
            planted[side] = near & (speed < cfg.planted_speed)
            if not planted[side].any():
                planted[side] = near
            ankle_heights.append(height[planted[side]])
        ankle_height = (
            cfg.ankle_height
            if cfg.ankle_height is not None
            else float(np.median(np.concatenate(ankle_heights)))
        )
        both = planted["left"] & planted["right"]
        pelvis_height = pos[:, jid("pelvis"), 2] - floor
        if cfg.standing_pelvis_height is not None:
            standing = cfg.standing_pelvis_height
        else:
            standing = float(
                np.percentile(pelvis_height[both] if both.any() else pelvis_height, 90.0)
            )
        # The reference frame for the keypoint frames' alignment: both feet planted and the
        # pelvis nearest the standing height, i.e. the demonstrator standing upright.
        candidates = np.flatnonzero(both) if both.any() else np.arange(len(time))
        reference = int(candidates[np.argmin(np.abs(pelvis_height[candidates] - standing))])
        if not standing > 0.2:
            raise InputError(
                f"{self.clip.path.name}: implausible standing pelvis height {standing:.3f} m "
                "(wrong unit or up axis?)"
            )
        return StandingCalibration(floor, ankle_height, standing, reference)
