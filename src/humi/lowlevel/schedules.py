"""Training-step schedules of the low-level controller (the paper's curricula).

**What a "training step" is.** Every schedule here is a function of the **PPO iteration**
(one rollout of ``num_steps_per_env`` = 24 environment steps per environment, then the
update), not of the environment step. The paper places its curricula "over training steps
10,000 to 15,000" of a tracker trained for about 30,000 iterations (BeyondMimic's and mjlab's
setting): counted in iterations, the adaptive end-effector reward and the speed
augmentation arrive once whole-body tracking works, a third of the way in; counted in
environment steps (mjlab's ``common_step_counter``), they would ramp within the first 420
iterations (2% of training), before the robot can stand. mjlab's curriculum terms receive the
environment step counter; :func:`iteration` converts it.
"""

from __future__ import annotations

from dataclasses import dataclass


def iteration(env_step_counter: int, steps_per_env: int = 24) -> int:
    """The PPO iteration an environment step counter falls in."""
    return env_step_counter // steps_per_env


def linear_ramp(step: float, start: float, end: float, value_start: float,
                value_end: float) -> float:
    """``value_start`` until ``start``, linear to ``value_end`` at ``end``, held after."""
    if step <= start:
        return value_start
    if step >= end:
        return value_end
    return value_start + (step - start) / (end - start) * (value_end - value_start)


@dataclass(frozen=True)
class Curriculum:
    """The paper's schedules, over PPO iterations ``start`` to ``end``."""

    start: int = 10_000
    end: int = 15_000
    ee_weight: tuple[float, float] = (0.0, 0.5)
    """Weight of each adaptive end-effector reward."""
    ee_sigma_p_min: tuple[float, float] = (0.1, 0.01)
    """The adaptive position tolerance's lower bound, m (anneals to the paper's 0.01)."""
    speed_sigma: tuple[float, float] = (1e-4, 1.0)
    """Standard deviation of the variable-speed augmentation."""

    def ee_reward_weight(self, step: float) -> float:
        return linear_ramp(step, self.start, self.end, *self.ee_weight)

    def sigma_p_min(self, step: float) -> float:
        return linear_ramp(step, self.start, self.end, *self.ee_sigma_p_min)

    def speed_std(self, step: float) -> float:
        return linear_ramp(step, self.start, self.end, *self.speed_sigma)
