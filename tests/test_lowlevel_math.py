"""Low-level controller building blocks against the paper's formulas and tables."""

import math

import numpy as np
import pytest
import torch

from humi.lowlevel.randomization import TABLE_DEFAULT_JOINT_OFFSET, DomainRandomization
from humi.lowlevel.rewards import (
    AdaptiveTolerance,
    adaptive_ee_position,
    adaptive_ee_rotation,
    adaptive_sigma,
    exp_tracking,
    joint_limit_violations,
    quat_error_angle,
)
from humi.lowlevel.schedules import Curriculum, iteration, linear_ramp
from humi.lowlevel.speed import advance, reference_at, reset_shift, sample_speed


def test_tracking_term_is_the_exponential_of_the_error_over_sigma_squared():
    e = torch.tensor([0.025])  # a mean squared error of (0.01 + 0.04) / 2
    assert float(exp_tracking(e, 0.3)) == pytest.approx(math.exp(-0.025 / 0.09))


def test_adaptive_sigma_interpolates_and_clips():
    v = torch.tensor([0.0, 0.05, 0.075, 0.1, 0.5])
    s = adaptive_sigma(v, 0.05, 0.1, 0.01, 0.1)
    assert torch.allclose(s, torch.tensor([0.01, 0.01, 0.055, 0.1, 0.1]))
    tol = AdaptiveTolerance()
    lo, hi = tol.sigma_theta
    assert lo == pytest.approx(math.radians(5)) and hi == pytest.approx(math.radians(20))


def test_adaptive_ee_position_by_hand():
    tol = AdaptiveTolerance()
    p_ref = torch.zeros(3, 2, 3)
    p = torch.zeros(3, 2, 3)
    p[:, 0, 0] = 0.02  # left 2 cm off, right exact
    v_ee = torch.zeros(3, 2, 3)
    v_ee[:, :, 0] = 0.075  # sigma = 0.055 m
    v_base = torch.tensor([[0.0, 0.0, 0.0], [0.019, 0.0, 0.0], [0.03, 0.0, 0.0]])
    r = adaptive_ee_position(p_ref, p, v_ee, v_base, tol)
    expected = 0.5 * (math.exp(-0.0004 / 0.055 ** 2) + 1.0)
    assert r[0] == pytest.approx(expected) and r[1] == pytest.approx(expected)
    assert r[2] == 0.0  # the reference base moves: gated off
    # The curriculum's lower bound: with sigma_min 0.1 both bounds are 0.1.
    slow = torch.zeros(3, 2, 3)
    r = adaptive_ee_position(p_ref, p, slow, v_base, tol, sigma_min=0.1)
    assert r[0] == pytest.approx(0.5 * (math.exp(-0.0004 / 0.01) + 1.0))


def test_adaptive_ee_rotation_by_hand():
    tol = AdaptiveTolerance()
    angle = math.radians(10)
    q_ref = torch.tensor([[[1.0, 0, 0, 0]]])
    q = torch.tensor([[[math.cos(angle / 2), 0, 0, math.sin(angle / 2)]]])
    assert float(quat_error_angle(q_ref, q)) == pytest.approx(angle, abs=1e-5)
    r = adaptive_ee_rotation(q_ref, q, torch.zeros(1, 1, 3), torch.zeros(1, 3), tol)
    assert float(r) == pytest.approx(math.exp(-angle ** 2 / math.radians(5) ** 2), rel=1e-4)


def test_joint_limit_violations_count_joints_on_or_outside_a_limit():
    q = torch.tensor([[-1.0, 0.0, 1.0]])
    lo, hi = torch.tensor([-1.0, -1.0, -1.0]), torch.tensor([1.0, 1.0, 1.0])
    assert float(joint_limit_violations(q, lo, hi)) == 2.0


@pytest.mark.parametrize(("step", "weight", "sigma_p_min", "speed_std"), [
    (0, 0.0, 0.1, 1e-4), (10_000, 0.0, 0.1, 1e-4), (12_500, 0.25, 0.055, 0.50005),
    (15_000, 0.5, 0.01, 1.0), (20_000, 0.5, 0.01, 1.0)])
def test_curriculum_values(step, weight, sigma_p_min, speed_std):
    c = Curriculum()
    assert c.ee_reward_weight(step) == pytest.approx(weight)
    assert c.sigma_p_min(step) == pytest.approx(sigma_p_min)
    assert c.speed_std(step) == pytest.approx(speed_std)


def test_iteration_counts_rollouts():
    assert iteration(24 * 10_000) == 10_000 and iteration(23) == 0
    assert linear_ramp(5, 0, 10, 0.0, 1.0) == 0.5


def test_speed_distribution_and_truncation():
    g = torch.Generator().manual_seed(0)
    wide = sample_speed(200_000, 1.0, g)
    assert wide.min() >= 0.25 and wide.max() <= 1.25
    # N(1, 1) truncated to [0.25, 1.25]: nearly flat, mean below 1 (more room below 1).
    a, b = (0.25 - 1.0), (1.25 - 1.0)
    phi = lambda x: math.exp(-x * x / 2) / math.sqrt(2 * math.pi)  # noqa: E731
    cdf = lambda x: 0.5 * (1 + math.erf(x / math.sqrt(2)))  # noqa: E731
    mean = 1.0 + (phi(a) - phi(b)) / (cdf(b) - cdf(a))
    assert float(wide.mean()) == pytest.approx(mean, abs=3e-3)
    # No pile-up at the bounds (a clamp would put ~30% there).
    assert float((wide < 0.26).float().mean()) < 0.02
    narrow = sample_speed(10_000, 1e-4, g)
    assert float(narrow.std()) == pytest.approx(1e-4, rel=0.05)
    assert torch.all(sample_speed(5, 0.0) == 1.0)


def test_fractional_phase_interpolation_and_velocity_scaling():
    fps = 50.0
    motion = {
        "joint_pos": torch.tensor([[0.0], [1.0], [2.0]]),
        "joint_vel": torch.tensor([[50.0], [50.0], [50.0]]),
        "body_pos_w": torch.tensor([[[0.0, 0, 0]], [[1.0, 0, 0]], [[2.0, 0, 0]]]),
        "body_quat_w": torch.tensor([[[1.0, 0, 0, 0]], [[math.cos(0.5), 0, 0, math.sin(0.5)]],
                                     [[math.cos(1.0), 0, 0, math.sin(1.0)]]]),
    }
    phase = torch.tensor([0.01, 0.03, 1.0])  # frames 0.5, 1.5 and beyond the end
    ref = reference_at(motion, phase, fps, speed=torch.tensor([0.5, 1.0, 1.25]))
    assert torch.allclose(ref["joint_pos"][:, 0], torch.tensor([0.5, 1.5, 2.0]))
    assert torch.allclose(ref["body_pos_w"][:, 0, 0], torch.tensor([0.5, 1.5, 2.0]))
    # Slerp halfway: rotations of 0.5 and 1.5 rad about z.
    angle = 2 * torch.atan2(ref["body_quat_w"][:, 0, 3], ref["body_quat_w"][:, 0, 0])
    assert torch.allclose(angle, torch.tensor([0.5, 1.5, 2.0]), atol=1e-5)
    assert torch.allclose(ref["joint_vel"][:, 0], torch.tensor([25.0, 50.0, 62.5]))
    assert torch.allclose(advance(phase, torch.tensor([0.5, 1.0, 1.25]), 0.02),
                          torch.tensor([0.02, 0.05, 1.025]))


def test_reset_shift_range():
    shifts = reset_shift(100_000, torch.Generator().manual_seed(1))
    assert shifts.min() >= -0.05 and shifts.max() <= 0.05
    assert float(shifts.min()) < -0.049 and float(shifts.max()) > 0.049
    assert abs(float(shifts.mean())) < 1e-3


def test_randomisation_ranges_are_the_table():
    dr = DomainRandomization()
    assert dr.static_friction == (0.3, 1.6) and dr.dynamic_friction == (0.3, 1.2)
    assert dr.restitution == (0.3, 1.2)
    # The table's q0 + U[0, 0.5] collapses the robot (see TABLE_DEFAULT_JOINT_OFFSET); the
    # task uses BeyondMimic's +-0.01 rad and keeps the table's value on record.
    assert TABLE_DEFAULT_JOINT_OFFSET == (0.0, 0.5) and dr.default_joint_offset == (-0.01, 0.01)
    assert dr.torso_com_offset == {"x": (-0.025, 0.025), "y": (-0.05, 0.05),
                                   "z": (-0.05, 0.05)}
    assert dr.end_effector_mass_scale == (0.75, 1.25)
    assert dr.push_interval_s == (4.0, 6.0)
    assert dr.push_velocity == {"x": (-0.5, 0.5), "y": (-0.5, 0.5), "yaw": (-0.78, 0.78)}
    assert dr.reset_pose["z"] == (0.0, 0.05) and dr.reset_pose["yaw"] == (-0.2, 0.2)
    assert dr.reset_velocity["roll"] == (-0.52, 0.52) and dr.reset_velocity["z"] == (-0.2, 0.2)
    assert dr.reset_joint_position == (-0.1, 0.1) and dr.reset_time_shift_s == (-0.05, 0.05)
    assert dr.speed_range == (0.25, 1.25) and dr.speed_resample_s == 0.02
    assert np.isclose(dr.reset_velocity["yaw"][1], 0.78)
