"""The robot's recent joint angles, sampled on the training grid.

The high-level policy trained on ``proprio_horizon`` joint-angle steps ``dt`` apart (3 at
20 Hz: :math:`q(t - 0.1), q(t - 0.05), q(t)`), each from the dataset's 20 Hz stream. In
deployment the robot's state arrives at 50 Hz; :class:`JointHistory` keeps every state it is
given (the high-level node feeds it each state message as it arrives) and answers
:meth:`JointHistory.sample` by linear interpolation between the two states around each
wanted time, so the steps are the training's spacing whatever the two rates. Before the first
state, or older than what is kept, the nearest state stands in.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from humi.errors import InputError


class JointHistory:
    """A time-ordered buffer of ``(time, joint_pos)`` covering at least ``keep_s`` seconds."""

    def __init__(self, keep_s: float = 1.0) -> None:
        self.keep_s = keep_s
        self._times: deque[float] = deque()
        self._joints: deque[np.ndarray] = deque()

    def __len__(self) -> int:
        return len(self._times)

    def add(self, time: float, joint_pos: np.ndarray) -> None:
        """Append one state; an older or repeated time than the last is ignored."""
        if self._times and time <= self._times[-1]:
            return
        self._times.append(float(time))
        self._joints.append(np.array(joint_pos, dtype=float))
        while len(self._times) > 2 and self._times[1] < time - self.keep_s:
            self._times.popleft()
            self._joints.popleft()

    def sample(self, t: float, steps: int, dt: float) -> np.ndarray:
        """``(steps, n)`` joint angles at ``t - (steps - 1) dt, ..., t``."""
        if not self._times:
            raise InputError("no robot state yet for the joint history")
        times = np.asarray(self._times)
        joints = np.stack(self._joints)
        wanted = t - np.arange(steps - 1, -1, -1) * dt
        out = np.empty((steps, joints.shape[1]))
        for j in range(joints.shape[1]):
            out[:, j] = np.interp(wanted, times, joints[:, j])
        return out
