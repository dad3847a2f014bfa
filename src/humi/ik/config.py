"""Configuration dataclasses of the whole-body IK: costs, limits, budgets."""

from __future__ import annotations

from dataclasses import dataclass, field

# Self-collision pairs that matter for manipulation near the body (issue 2): hands and
# forearms against torso, pelvis and thighs; hand against hand; knee against knee; foot
# against foot. Names are the collision geoms of mjlab's G1. Each entry is a pair of geom
# groups; every geom of the first is kept away from every geom of the second.
_ARM = ("{s}_hand_collision", "{s}_wrist_collision", "{s}_elbow_yaw_collision")
_BODY = ("torso_collision", "pelvis_collision", "left_thigh_collision", "right_thigh_collision")


def _arm(side: str) -> tuple[str, ...]:
    return tuple(name.format(s=side) for name in _ARM)


DEFAULT_COLLISION_PAIRS: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (_arm("left"), _BODY),
    (_arm("right"), _BODY),
    (
        ("left_hand_collision", "left_wrist_collision"),
        ("right_hand_collision", "right_wrist_collision"),
    ),
    (
        ("left_shin_collision", "left_linkage_brace_collision"),
        ("right_shin_collision", "right_linkage_brace_collision"),
    ),
    # The inner edge and centre line of each sole (capsules 1, 2, 4 on the left foot face
    # the right foot; 7, 6, 4 on the right foot face the left).
    (
        ("left_foot1_collision", "left_foot2_collision", "left_foot4_collision"),
        ("right_foot7_collision", "right_foot6_collision", "right_foot4_collision"),
    ),
)


@dataclass
class KeypointCost:
    """Weights of one keypoint's ``FrameTask``: cost per metre and per radian of error."""

    position: float = 1.0
    orientation: float = 0.5


def _default_keypoint_costs() -> dict[str, KeypointCost]:
    return {
        "pelvis": KeypointCost(1.0, 0.5),
        "left_gripper": KeypointCost(1.0, 0.5),
        "right_gripper": KeypointCost(1.0, 0.5),
        "left_foot": KeypointCost(1.0, 0.5),
        "right_foot": KeypointCost(1.0, 0.5),
    }


# IK-only joint ranges, tighter than the robot's: no knee or elbow past straight. On those
# two-link chains a joint that crosses straight lands on the mirrored (hyperextended) branch,
# where the target pulls it *into* its limit; it then sticks there while the target moves
# back into reach and snaps over a frame later. The G1 elbow is straight at about 1.47 rad.
DEFAULT_IK_JOINT_RANGES: dict[str, tuple[float | None, float | None]] = {
    "left_knee_joint": (0.05, None),
    "right_knee_joint": (0.05, None),
    "left_elbow_joint": (None, 1.42),
    "right_elbow_joint": (None, 1.42),
}


@dataclass
class CollisionConfig:
    """``mink.CollisionAvoidanceLimit`` on :data:`DEFAULT_COLLISION_PAIRS`."""

    enabled: bool = True
    margin: float = 0.02
    """Minimum distance kept between the geoms of a pair, metres."""
    solver_buffer: float = 0.002
    """Extra distance the QP constraint asks for beyond ``margin``: the constraint is
    linearised, and a hand sliding along the torso otherwise loses a millimetre or two."""
    detection_distance: float = 0.06
    """Pairs closer than this enter the QP as constraints."""
    gain: float = 0.5
    pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = DEFAULT_COLLISION_PAIRS


@dataclass
class StreamingConfig:
    """Live preview: warm-started from the previous frame, a fixed budget per frame."""

    iterations: int = 2


@dataclass
class BatchConfig:
    """Offline: iterate every frame to a tolerance."""

    max_iterations: int = 30
    first_frame_iterations: int = 200
    position_tolerance: float = 5e-4
    """Stop iterating once every keypoint is this close (metres) ..."""
    orientation_tolerance: float = 5e-3
    """... and this well aligned (radians), or once a step gains less than ``min_improvement``."""
    min_improvement: float = 1e-4
    separation_iterations: int = 10
    """Iterations a frame may spend restoring the collision margin before it may stop."""


@dataclass
class FeasibilityConfig:
    """When a frame counts as unreachable for the robot."""

    max_position_error: float = 0.03
    max_orientation_error_deg: float = 15.0
    joint_limit_tolerance: float = 1e-3
    """A joint within this many radians of a limit counts as at its limit."""
    collision_report_distance: float = 0.1
    """Self-collision distances are measured up to this bound (farther reads as this)."""


@dataclass
class IKConfig:
    """Everything the whole-body IK needs besides the robot model."""

    keypoint_costs: dict[str, KeypointCost] = field(default_factory=_default_keypoint_costs)
    posture_cost: float = 3e-3
    """Pull toward the natural posture, per radian (small: it only resolves redundancy)."""
    lm_damping: float = 1e-3
    """Levenberg-Marquardt damping of the frame tasks: keeps steps sane near singularities."""
    solver: str = "daqp"
    limit_gain: float = 0.95
    max_joint_velocity: float = 15.0
    """Joint speed bound between successive frames, rad/s (``inf`` off): keeps the solved
    trajectory time-consistent where the IK would otherwise switch branches in one frame."""
    max_base_linear_velocity: float = 3.0
    """Pelvis speed bound between successive frames, m/s."""
    max_base_angular_velocity: float = 6.0
    """Pelvis angular speed bound between successive frames, rad/s."""
    joint_ranges: dict[str, tuple[float | None, float | None]] = field(
        default_factory=lambda: dict(DEFAULT_IK_JOINT_RANGES)
    )
    """IK-only tightening of joint ranges, (lower, upper) with None for the robot's own."""
    max_joint_step: float = 0.2
    """Largest change of any joint in one iteration, radians: a trust region that keeps the
    linearised collision constraints valid (a bigger step can tunnel one geom through another)."""
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    streaming: StreamingConfig = field(default_factory=StreamingConfig)
    batch: BatchConfig = field(default_factory=BatchConfig)
    feasibility: FeasibilityConfig = field(default_factory=FeasibilityConfig)
