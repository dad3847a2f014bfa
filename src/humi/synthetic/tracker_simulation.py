"""Tracker streams made from real camera gyro, with a known mount, offset and drift.

Used by the tests and ``bench/sync.py`` to check the synchronisation against ground truth:
the camera's gyro is integrated to an orientation, rotated by the mount, sampled at the
tracker's rate with timing jitter, orientation noise and a dropout, on a clock shifted by a
known offset and drift.
"""

from __future__ import annotations

import numpy as np

from humi.geometry import (
    quat_conjugate,
    quat_identity,
    quat_make_continuous,
    quat_multiply,
    quat_rotate,
    quat_slerp,
    so3_exp,
)


def integrate_gyro(time: np.ndarray, gyro: np.ndarray) -> np.ndarray:
    r"""Orientations :math:`q_{n+1} = q_n \exp(\tfrac12(\omega_n + \omega_{n+1})\Delta t)` from
    body rates, starting at the identity."""
    steps = so3_exp(0.5 * (gyro[1:] + gyro[:-1]) * np.diff(time)[:, None])
    out = np.empty((len(time), 4))
    out[0] = quat_identity()
    for i, step in enumerate(steps):
        out[i + 1] = quat_multiply(out[i], step)
        out[i + 1] /= np.linalg.norm(out[i + 1])
    return out


def lengthen_gyro(
    time: np.ndarray, gyro: np.ndarray, seconds: float, seed: int = 0,
    chunk: tuple[float, float] = (1.0, 3.0),
) -> tuple[np.ndarray, np.ndarray]:
    """A longer gyro recording at the same rate from randomly chosen, randomly rotated chunks
    of a real one (rotation keeps each chunk a real motion; shuffling avoids periodicity)."""
    rng = np.random.default_rng(seed)
    rate = (len(time) - 1) / (time[-1] - time[0])
    total = round(seconds * rate)
    parts: list[np.ndarray] = []
    have = 0
    while have < total:
        length = int(rng.uniform(*chunk) * rate)
        start = int(rng.integers(0, len(gyro) - length))
        axis = rng.normal(size=3)
        rot = so3_exp(axis / np.linalg.norm(axis) * rng.uniform(0, np.pi))
        parts.append(quat_rotate(rot, gyro[start:start + length]))
        have += length
    out = np.concatenate(parts)[:total]
    return np.arange(total) / rate, out


def simulate_tracker(
    gyro_time: np.ndarray,
    gyro: np.ndarray,
    camera_to_tracker: np.ndarray,
    offset: float,
    drift_ppm: float = 0.0,
    rate: float = 90.0,
    jitter: float = 1e-3,
    noise: float = 2e-4,
    dropout: tuple[float, float] | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""``(time, quat, valid)`` of a tracker rigidly mounted with the camera.

    Tracker time :math:`t = (1 + d)\,v + \tau` for video time :math:`v`; the tracker's body
    rate is :math:`R\,\omega_{camera}` with ``camera_to_tracker`` = :math:`R` (wxyz).
    ``jitter`` (s) perturbs the sample times (the timestamps stay exact), ``noise`` (rad) the
    orientations; samples inside ``dropout`` = (start, duration) on the tracker clock are
    invalid with NaN poses.
    """
    rng = np.random.default_rng(seed)
    cam = quat_make_continuous(integrate_gyro(gyro_time, gyro))
    scale = 1.0 + drift_ppm * 1e-6
    t_first = gyro_time[0] * scale + offset
    t_last = gyro_time[-1] * scale + offset
    t = np.arange(t_first, t_last, 1.0 / rate)
    t = np.sort(t + rng.uniform(-jitter, jitter, len(t)))
    t = t[(t > t_first) & (t < t_last)]
    video = (t - offset) / scale
    hi = np.clip(np.searchsorted(gyro_time, video), 1, len(gyro_time) - 1)
    frac = (video - gyro_time[hi - 1]) / (gyro_time[hi] - gyro_time[hi - 1])
    q_cam = quat_slerp(cam[hi - 1], cam[hi], frac)
    # Body rates transform as w_T = R w_C when q_T = q_C * conj(R).
    q = quat_multiply(q_cam, quat_conjugate(np.asarray(camera_to_tracker, dtype=float)))
    q = quat_multiply(q, so3_exp(rng.normal(scale=noise, size=(len(t), 3))))
    valid = np.ones(len(t), dtype=bool)
    if dropout is not None:
        start, duration = dropout
        valid &= ~((t >= start) & (t < start + duration))
        q[~valid] = np.nan
    return t, q, valid


def surround_gyro(
    time: np.ndarray, gyro: np.ndarray, before: float, after: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, float]:
    """A recording that runs ``before`` seconds before a clip and ``after`` seconds after
    it (the rest made by :func:`lengthen_gyro` from the clip itself), as a tracker recording
    runs around each GoPro clip. Returns its times (from 0), rates and the clip's start."""
    rate = (len(time) - 1) / (time[-1] - time[0])
    head = lengthen_gyro(time, gyro, before, seed=seed)[1] if before > 0 else np.zeros((0, 3))
    tail = lengthen_gyro(time, gyro, after, seed=seed + 1)[1] if after > 0 else np.zeros((0, 3))
    rates = np.concatenate([head, gyro, tail])
    return np.arange(len(rates)) / rate, rates, len(head) / rate
