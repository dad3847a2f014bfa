r"""Put a gripper camera's video on the tracker clock from its gyro.

The camera's gyro (GPMF) and the gripper tracker see the same rigid motion, so their body
angular velocities agree up to the mount rotation :math:`R` and the clock mapping

.. math::

    t_T = t_V + \tau + d\, t_V, \qquad \omega_T(t_T) = R\, \omega_C(t_V)

(T the tracker, C the camera, V the video clock).

1. **Coarse** (the paper's step): both angular-speed magnitudes, resampled to one rate and
   normalised, are cross-correlated over ``±max_offset``; the lag of the best Pearson
   correlation (computed per lag over the overlap, by FFT) is the coarse offset. A second peak
   nearly as high (``ambiguity``) or a weak one is refused rather than guessed.
2. **Fine**: the tracker's rate over each sample interval,
   :math:`\log(q_i^{-1} q_{i+1}) / \Delta t`, is exactly the mean body rate over that interval,
   so it is compared with the camera gyro *averaged over the same interval* (a difference of
   the gyro's running integral). :math:`R` is the orthogonal Procrustes (Kabsch) fit of those
   vector pairs, and the offset the minimiser of their residual; the two are alternated. This
   removes the millisecond-level bias that magnitudes at 90 Hz leave.
3. **Drift**: on recordings longer than ``min_drift_span`` the offset is refined per window
   (same vector fit, mount fixed) and a line through the window offsets gives the offset at
   video time 0 and the drift :math:`d` (in ppm); the mount is refitted on the final mapping.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from humi.errors import HumiError
from humi.geometry import matrix_to_quat, quat_conjugate, quat_multiply, so3_log


@dataclass
class SyncConfig:
    rate: float = 200.0
    """Rate (Hz) both angular-speed magnitudes are resampled to for the coarse search."""
    max_offset: float = 60.0
    """Search window (s): the offset is sought in [-max_offset, max_offset]."""
    min_overlap: float = 5.0
    """Least overlap (s) of the two streams for a lag to count."""
    smoothing: float = 0.02
    """Boxcar (s) applied to both magnitudes before correlating."""
    min_motion: float = 0.05
    """Least RMS angular speed (rad/s) of either stream's variation: below, no sync."""
    min_correlation: float = 0.6
    max_relative_residual: float = 0.5
    """Largest RMS vector residual after the fit, relative to the tracker's RMS rate: a
    magnitude match whose vectors do not agree under one rotation is a false match."""
    max_ambiguity: float = 0.9
    """Largest ratio of the second correlation peak to the first."""
    peak_exclusion: float = 0.5
    """Half-width (s) around the best peak where the second peak is not sought."""
    max_gap: float = 0.1
    """Tracker samples further apart than this (s) are not differenced (dropouts)."""
    min_drift_span: float = 60.0
    """Shortest overlap (s) on which drift is estimated; shorter recordings get drift 0."""
    drift_window: float = 30.0
    """Window length (s) of the per-window offsets the drift is fitted to."""


@dataclass(frozen=True)
class SyncResult:
    offset_s: float
    """Tracker time minus video time at video time 0."""
    drift_ppm: float
    """Tracker clock rate relative to the video clock, parts per million."""
    confidence: float
    """In [0, 1]: correlation of the magnitudes at the peak times (1 - ambiguity)."""
    correlation: float
    ambiguity: float
    camera_to_tracker_quat: np.ndarray
    """wxyz rotation :math:`R` with :math:`\\omega_{tracker} = R\\,\\omega_{camera}`."""
    residual_rad_s: float
    """RMS of :math:`\\omega_{tracker} - R\\,\\bar\\omega_{camera}` after the fit."""
    coarse_offset_s: float
    lags: np.ndarray = field(repr=False)
    correlation_curve: np.ndarray = field(repr=False)
    window_centers: np.ndarray = field(repr=False)
    window_offsets: np.ndarray = field(repr=False)

    def video_to_tracker(self, video_time: np.ndarray | float) -> np.ndarray:
        """Map video presentation times to tracker times."""
        t = np.asarray(video_time, dtype=float)
        return t + self.offset_s + self.drift_ppm * 1e-6 * t

    def summary(self) -> dict:
        return {
            "offset_s": self.offset_s,
            "drift_ppm": self.drift_ppm,
            "confidence": self.confidence,
            "correlation": self.correlation,
            "ambiguity": self.ambiguity,
            "camera_to_tracker_quat": [float(x) for x in self.camera_to_tracker_quat],
            "residual_rad_s": self.residual_rad_s,
            "coarse_offset_s": self.coarse_offset_s,
        }


def tracker_angular_velocity(
    time: np.ndarray, quat: np.ndarray, valid: np.ndarray | None = None, max_gap: float = 0.1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Body angular velocity over each interval of successive valid tracker samples.

    :math:`\omega_i = \log(q_i^{-1} q_{i+1})^\vee / (t_{i+1} - t_i)`, the exact mean body rate
    over :math:`[t_i, t_{i+1}]` for a constant axis. Invalid samples are dropped first;
    intervals longer than ``max_gap`` (dropouts) or not increasing are skipped, never
    bridged. Returns the interval starts, ends and ``(M, 3)`` rates.
    """
    time = np.asarray(time, dtype=float)
    quat = np.asarray(quat, dtype=float)
    keep = np.ones(len(time), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    keep &= np.isfinite(time) & np.all(np.isfinite(quat), axis=1)
    t, q = time[keep], quat[keep]
    if len(t) < 2:
        return np.zeros(0), np.zeros(0), np.zeros((0, 3))
    dt = np.diff(t)
    use = (dt > 0) & (dt <= max_gap)
    delta = quat_multiply(quat_conjugate(q[:-1][use]), q[1:][use])
    omega = so3_log(delta) / dt[use][:, None]
    return t[:-1][use], t[1:][use], omega


def _magnitude_on_grid(
    starts: np.ndarray, ends: np.ndarray, speed: np.ndarray, rate: float, smoothing: float,
    max_gap: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Angular speed on a uniform grid from interval rates, NaN where nothing was measured."""
    mid = 0.5 * (starts + ends)
    t0 = float(starts[0])
    n = int(np.floor((ends[-1] - t0) * rate)) + 1
    grid = t0 + np.arange(n) / rate
    values = np.interp(grid, mid, speed)
    # Grid points farther than max_gap from any measurement are unknown, not interpolated.
    idx = np.clip(np.searchsorted(mid, grid), 1, len(mid) - 1)
    nearest = np.minimum(np.abs(grid - mid[idx - 1]), np.abs(mid[idx] - grid))
    known = nearest <= max_gap
    width = max(1, round(smoothing * rate))
    if width > 1:
        kernel = np.ones(width) / width
        filled = np.where(known, values, 0.0)
        weight = np.convolve(known.astype(float), kernel, "same")
        values = np.convolve(filled, kernel, "same") / np.maximum(weight, 1e-9)
    return t0, np.where(known, values, np.nan), known


def _masked_xcorr(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Pearson correlation of ``a[i]`` with ``b[i + k]`` over their common valid samples,
    for every lag ``k`` in ``[-(len(a)-1), len(b)-1]``; also the overlap counts."""
    ma, mb = np.isfinite(a), np.isfinite(b)
    a0, b0 = np.where(ma, a, 0.0), np.where(mb, b, 0.0)
    n = len(a) + len(b) - 1
    size = 1 << (n - 1).bit_length()

    def corr(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # sum_i x[i] y[i + k], lags -(len(a)-1) .. len(b)-1
        r = np.fft.irfft(np.conj(np.fft.rfft(x, size)) * np.fft.rfft(y, size), size)
        return np.concatenate([r[-(len(a) - 1):], r[: len(b)]]) if len(a) > 1 else r[: len(b)]

    fa, fb = ma.astype(float), mb.astype(float)
    count = corr(fa, fb)
    sa, sb = corr(a0, fb), corr(fa, b0)
    saa, sbb = corr(a0 * a0, fb), corr(fa, b0 * b0)
    sab = corr(a0, b0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = sab - sa * sb / count
        var = (saa - sa * sa / count) * (sbb - sb * sb / count)
        pearson = cov / np.sqrt(np.maximum(var, 1e-12))
    return np.nan_to_num(pearson), np.rint(count)


class _CameraIntegral:
    """Running integral of the camera gyro, for its mean over any time interval."""

    def __init__(self, time: np.ndarray, gyro: np.ndarray) -> None:
        self.time = time
        steps = 0.5 * (gyro[1:] + gyro[:-1]) * np.diff(time)[:, None]
        self.integral = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])

    def mean(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        out = np.empty((len(start), 3))
        for axis in range(3):
            ci = self.integral[:, axis]
            out[:, axis] = np.interp(end, self.time, ci) - np.interp(start, self.time, ci)
        return out / (end - start)[:, None]


def _kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation R minimising sum ||target - R source||^2."""
    h = source.T @ target
    u, _, vt = np.linalg.svd(h)
    sign = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, sign]) @ u.T


def synchronize(
    video_gyro_time: np.ndarray,
    video_gyro: np.ndarray,
    tracker_time: np.ndarray,
    tracker_quat: np.ndarray,
    tracker_valid: np.ndarray | None = None,
    config: SyncConfig | None = None,
) -> SyncResult:
    """Offset, drift and mount rotation between a camera gyro and its tracker (see above)."""
    cfg = config or SyncConfig()
    tc = np.asarray(video_gyro_time, dtype=float)
    wc = np.asarray(video_gyro, dtype=float)
    if len(tc) < 10 or wc.shape != (len(tc), 3):
        raise HumiError("camera gyro needs (N, 3) samples with N >= 10")
    starts, ends, wt = tracker_angular_velocity(tracker_time, tracker_quat, tracker_valid,
                                                cfg.max_gap)
    if len(starts) < 10:
        raise HumiError("the tracker stream has fewer than 10 valid sample pairs")

    # --- coarse: magnitudes ---------------------------------------------------------------
    cam_speed = np.linalg.norm(wc, axis=1)
    a_t0, a, _ = _magnitude_on_grid(tc[:-1], tc[1:], 0.5 * (cam_speed[:-1] + cam_speed[1:]),
                                    cfg.rate, cfg.smoothing, cfg.max_gap)
    b_t0, b, _ = _magnitude_on_grid(starts, ends, np.linalg.norm(wt, axis=1), cfg.rate,
                                    cfg.smoothing, cfg.max_gap)
    motion = (float(np.nanstd(a)), float(np.nanstd(b)))
    if min(motion) < cfg.min_motion:
        raise HumiError(
            f"motion too weak to sync: angular speed varies by {motion[0]:.2f} rad/s (camera) "
            f"and {motion[1]:.2f} rad/s (tracker), at least {cfg.min_motion:g} is needed; "
            "rotate the gripper briskly for a few seconds while both record"
        )
    a = (a - np.nanmean(a)) / np.nanstd(a)
    b = (b - np.nanmean(b)) / np.nanstd(b)
    pearson, count = _masked_xcorr(a, b)
    lags = (b_t0 - a_t0) + (np.arange(len(pearson)) - (len(a) - 1)) / cfg.rate
    usable = (np.abs(lags) <= cfg.max_offset) & (count >= cfg.min_overlap * cfg.rate)
    if not usable.any():
        raise HumiError(
            f"the streams never overlap by {cfg.min_overlap:g} s within ±{cfg.max_offset:g} s; "
            "widen the search window or check that the video belongs to this session"
        )
    curve = np.where(usable, pearson, -1.0)
    best = int(np.argmax(curve))
    peak = float(curve[best])
    far = usable & (np.abs(lags - lags[best]) > cfg.peak_exclusion)
    second = float(curve[far].max()) if far.any() else 0.0
    ambiguity = max(second, 0.0) / peak if peak > 0 else 1.0
    if peak < cfg.min_correlation:
        raise HumiError(
            f"no convincing match: best correlation {peak:.2f} < {cfg.min_correlation:g}; "
            "the video and tracker may not belong together"
        )
    if ambiguity > cfg.max_ambiguity:
        raise HumiError(
            f"ambiguous sync: a second peak at {lags[far][np.argmax(curve[far])]:+.3f} s reaches "
            f"{100 * ambiguity:.0f}% of the best at {lags[best]:+.3f} s; record a few seconds of "
            "irregular rotation"
        )
    coarse = float(lags[best])

    # --- fine: vectors, mount rotation, offset (and drift) ---------------------------------
    camera = _CameraIntegral(tc, wc)

    def pairs(offset: float, drift: float) -> tuple[np.ndarray, np.ndarray]:
        scale = 1.0 + drift * 1e-6
        vs, ve = (starts - offset) / scale, (ends - offset) / scale
        inside = (vs >= tc[0]) & (ve <= tc[-1])
        return camera.mean(vs[inside], ve[inside]), wt[inside]

    def cost(offset: float, drift: float, rot: np.ndarray) -> float:
        cam, trk = pairs(offset, drift)
        if len(cam) < 10:
            return np.inf
        return float(np.mean(np.sum((trk - cam @ rot.T) ** 2, axis=1)))

    rot = _kabsch(*pairs(coarse, 0.0))
    offset, drift = coarse, 0.0
    step = 2.0 / cfg.rate
    for _ in range(3):
        res = minimize_scalar(lambda x, r=rot: cost(x, 0.0, r), bounds=(offset - step,
                                                                        offset + step),
                              method="bounded", options={"xatol": 1e-6})
        offset = float(res.x)
        rot = _kabsch(*pairs(offset, 0.0))
        step = 2e-3

    video_span = (min(tc[-1], (ends[-1] - offset)) - max(tc[0], (starts[0] - offset)))
    centers, window_offsets = np.zeros(0), np.zeros(0)
    if video_span >= cfg.min_drift_span:
        edges = np.arange(max(tc[0], starts[0] - offset), min(tc[-1], ends[-1] - offset),
                          cfg.drift_window)
        c_list, o_list = [], []
        for lo in edges:
            hi = lo + cfg.drift_window
            sel = ((starts - offset) >= lo) & ((ends - offset) <= hi)
            if sel.sum() < cfg.drift_window * 20:
                continue
            s_w, e_w, w_w = starts[sel], ends[sel], wt[sel]

            def window_cost(x: float, s_w=s_w, e_w=e_w, w_w=w_w) -> float:
                cam = camera.mean(s_w - x, e_w - x)
                return float(np.mean(np.sum((w_w - cam @ rot.T) ** 2, axis=1)))

            if np.std(np.linalg.norm(w_w, axis=1)) < cfg.min_motion:
                continue  # no motion in this window: its offset would be noise
            r = minimize_scalar(window_cost, bounds=(offset - 0.05, offset + 0.05),
                                method="bounded", options={"xatol": 1e-6})
            c_list.append(0.5 * (lo + hi))
            o_list.append(float(r.x))
        if len(c_list) >= 2:
            centers, window_offsets = np.array(c_list), np.array(o_list)
            slope, intercept = np.polyfit(centers, window_offsets, 1)
            offset, drift = float(intercept), float(slope * 1e6)
            rot = _kabsch(*pairs(offset, drift))
    residual = float(np.sqrt(cost(offset, drift, rot)))
    scale = float(np.sqrt(np.mean(np.sum(wt**2, axis=1))))
    if residual > cfg.max_relative_residual * scale:
        raise HumiError(
            f"no consistent match: after alignment at {offset:+.3f} s the angular velocities "
            f"still differ by {residual:.2f} rad/s RMS ({100 * residual / scale:.0f}% of the "
            "motion); the true offset may lie outside the search window, or the video and "
            "tracker do not belong together"
        )
    return SyncResult(
        offset_s=offset,
        drift_ppm=drift,
        confidence=float(np.clip(peak * (1.0 - ambiguity), 0.0, 1.0)),
        correlation=peak,
        ambiguity=float(ambiguity),
        camera_to_tracker_quat=matrix_to_quat(rot),
        residual_rad_s=residual,
        coarse_offset_s=coarse,
        lags=lags[usable],
        correlation_curve=pearson[usable],
        window_centers=centers,
        window_offsets=window_offsets,
    )
