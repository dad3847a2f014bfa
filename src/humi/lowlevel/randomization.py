"""The domain randomisation of the low-level controller: the paper's table, in one place.

Ranges are (low, high) for uniform draws; mjlab's event terms are configured from these
values (the task configuration reads them from here, the tests check them against the
table). One deliberate deviation: the default-joint offset (:data:`TABLE_DEFAULT_JOINT_OFFSET`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

TABLE_DEFAULT_JOINT_OFFSET = (0.0, 0.5)
"""What the paper's table prints for the default joint positions: q0 + U[0.0, 0.5]. Applied
to every joint it collapses the robot within a few control steps (measured: zero-action
gripper-TCP error right after reset 0.38 m instead of 0.08 m, teacher episodes of 5 to 10
steps, no learning); read as a typo. The task uses BeyondMimic's +-0.01 rad instead."""


@dataclass(frozen=True)
class DomainRandomization:
    static_friction: tuple[float, float] = (0.3, 1.6)
    dynamic_friction: tuple[float, float] = (0.3, 1.2)
    restitution: tuple[float, float] = (0.3, 1.2)
    default_joint_offset: tuple[float, float] = (-0.01, 0.01)
    """Added to the default joint positions, rad: BeyondMimic's range, not the table's
    (:data:`TABLE_DEFAULT_JOINT_OFFSET`, see there why)."""
    torso_com_offset: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "x": (-0.025, 0.025), "y": (-0.05, 0.05), "z": (-0.05, 0.05)})
    end_effector_mass_scale: tuple[float, float] = (0.75, 1.25)
    push_interval_s: tuple[float, float] = (4.0, 6.0)
    push_velocity: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "x": (-0.5, 0.5), "y": (-0.5, 0.5), "yaw": (-0.78, 0.78)})
    reset_pose: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "x": (-0.05, 0.05), "y": (-0.05, 0.05), "z": (0.0, 0.05),
        "roll": (-0.1, 0.1), "pitch": (-0.1, 0.1), "yaw": (-0.2, 0.2)})
    reset_velocity: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "x": (-0.05, 0.05), "y": (-0.05, 0.05), "z": (-0.2, 0.2),
        "roll": (-0.52, 0.52), "pitch": (-0.52, 0.52), "yaw": (-0.78, 0.78)})
    reset_joint_position: tuple[float, float] = (-0.1, 0.1)
    reset_time_shift_s: tuple[float, float] = (-0.05, 0.05)
    speed_range: tuple[float, float] = (0.25, 1.25)
    speed_resample_s: float = 0.02
