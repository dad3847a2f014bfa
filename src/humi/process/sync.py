r"""Put a gripper camera's video on the tracker clock from its gyro.

The camera's gyro (GPMF) and the gripper tracker see the same rigid motion, so their body
angular velocities agree up to the mount rotation :math:`R` and the clock mapping

.. math::

    t_T = t_V + \tau + d\, t_V, \qquad \omega_T(t_T) = R\, \omega_C(t_V)

(T the tracker, C the camera, V the video clock).

**Clocks.** Tracker times are Unix seconds (``time.time()`` on the recording PC, about
1.7e9); the video clock starts at its first frame. Everything is computed relative to a
reference time :math:`t_\mathrm{ref}` (the first tracker second), so that no optimiser's
relative tolerance meets 1.7e9; only the returned offset is absolute.

1. **Coarse** (the paper's step): both angular-speed magnitudes, resampled to one rate and
   normalised, are cross-correlated over every lag at which the clip overlaps the tracker
   recording by at least ``min_overlap`` seconds and ``min_overlap_fraction`` of the clip
   (a clip lies somewhere inside a longer recording: the whole span is searched unless
   ``max_offset`` bounds it). The correlation's local peaks are the *candidates*.
2. **Choice**: the best candidate wins; a loose prior on the video's start
   (:class:`~humi.process.clock_prior.ClockPrior`, from GPS or the camera clock) ranks the
   candidates it admits first, so it can break a near tie but never sets the offset. A weak
   winner, or a runner-up nearly as strong (``max_ambiguity``) that the prior does not rule
   out, is refused naming both, rather than guessed.
3. **Fine**: the tracker's rate over each sample interval,
   :math:`\log(q_i^{-1} q_{i+1}) / \Delta t`, is exactly the mean body rate over that interval,
   so it is compared with the camera gyro *averaged over the same interval* (a difference of
   the gyro's running integral). :math:`R` is the orthogonal Procrustes (Kabsch) fit of those
   vector pairs, and the offset the minimiser of their residual; the two are alternated. This
   removes the millisecond-level bias that magnitudes at 90 Hz leave.
4. **Drift**: on recordings longer than ``min_drift_span`` the offset is refined per window
   (same vector fit, mount fixed) and a line through the window offsets gives the offset at
   video time 0 and the drift :math:`d` (in ppm); the mount is refitted on the final mapping.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from humi.errors import InputError
from humi.geometry import matrix_to_quat, quat_conjugate, quat_multiply, so3_log
from humi.process.clock_prior import ClockPrior, format_time


@dataclass
class SyncConfig:
    rate: float = 200.0
    """Rate (Hz) both angular-speed magnitudes are resampled to for the coarse search."""
    max_offset: float | None = None
    """Search window (s): the offset is sought within ``max_offset`` of the prior's start
    when there is a prior, else of 0 (two clocks that both start at zero). None: wherever
    the clip overlaps the tracker recording (its whole span)."""
    min_overlap: float = 5.0
    """Least overlap (s) of the two streams for a lag to count."""
    min_overlap_fraction: float = 0.5
    """...and least fraction of the clip (or of the tracker recording, if shorter) overlapping."""
    smoothing: float = 0.02
    """Boxcar (s) applied to both magnitudes before correlating."""
    min_motion: float = 0.05
    """Least RMS angular speed (rad/s) of either stream's variation: below, no sync."""
    min_correlation: float = 0.6
    """Least Pearson correlation of the magnitudes at the chosen lag."""
    max_relative_residual: float = 0.5
    """Largest RMS vector residual after the fit, relative to the tracker's RMS rate: a
    magnitude match whose vectors do not agree under one rotation is a false match."""
    max_ambiguity: float = 0.9
    """Largest ratio of the runner-up candidate's correlation to the winner's."""
    peak_exclusion: float = 0.5
    """Half-width (s) around a candidate where no other candidate is sought."""
    candidates: int = 5
    """How many correlation peaks are kept as candidates."""
    max_gap: float = 0.1
    """Tracker samples further apart than this (s) are not differenced (dropouts)."""
    min_drift_span: float = 60.0
    """Shortest overlap (s) on which drift is estimated; shorter recordings get drift 0."""
    drift_window: float = 30.0
    """Window length (s) of the per-window offsets the drift is fitted to."""


@dataclass(frozen=True)
class Candidate:
    """One peak of the magnitude correlation."""

    offset_s: float
    """Tracker time (absolute) minus video time."""
    correlation: float
    admitted: bool | None
    """Whether the prior admits it (None without a prior)."""


@dataclass(frozen=True)
class SyncResult:
    offset_s: float
    """Tracker time (Unix seconds) minus video time, at video time 0."""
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
    reference_time: float = 0.0
    """:math:`t_\\mathrm{ref}`: ``lags`` are relative to it (offset = reference + lag)."""
    candidates: tuple[Candidate, ...] = ()
    prior: ClockPrior | None = None
    note: str = ""
    """How the prior bore on the choice, if it did."""
    lags: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    correlation_curve: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    window_centers: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    window_offsets: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    def video_to_tracker(self, video_time: np.ndarray | float) -> np.ndarray:
        """Map video presentation times to tracker (Unix) times."""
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
            "candidates": [{"offset_s": c.offset_s, "correlation": c.correlation,
                            "admitted_by_prior": c.admitted} for c in self.candidates],
            "prior": None if self.prior is None else self.prior.summary(),
            "note": self.note,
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




@dataclass(frozen=True)
class _Streams:
    """Both inputs, tracker times relative to the reference time."""

    camera_time: np.ndarray
    camera_gyro: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    tracker_rate: np.ndarray
    reference: float


def _prepare(video_gyro_time: np.ndarray, video_gyro: np.ndarray, tracker_time: np.ndarray,
             tracker_quat: np.ndarray, tracker_valid: np.ndarray | None, cfg: SyncConfig
             ) -> _Streams:
    tc = np.asarray(video_gyro_time, dtype=float)
    wc = np.asarray(video_gyro, dtype=float)
    if len(tc) < 10 or wc.shape != (len(tc), 3):
        raise InputError("camera gyro needs (N, 3) samples with N >= 10")
    tracker_time = np.asarray(tracker_time, dtype=float)
    finite = tracker_time[np.isfinite(tracker_time)]
    reference = float(np.floor(finite[0])) if len(finite) else 0.0
    starts, ends, wt = tracker_angular_velocity(tracker_time - reference, tracker_quat,
                                                tracker_valid, cfg.max_gap)
    if len(starts) < 10:
        raise InputError("the tracker stream has fewer than 10 valid sample pairs")
    return _Streams(tc, wc, starts, ends, wt, reference)


def _correlation(s: _Streams, cfg: SyncConfig, prior: ClockPrior | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Lags (relative offsets) where the streams overlap enough, and the magnitudes' Pearson
    correlation at each."""
    cam_speed = np.linalg.norm(s.camera_gyro, axis=1)
    tc = s.camera_time
    a_t0, a, _ = _magnitude_on_grid(tc[:-1], tc[1:], 0.5 * (cam_speed[:-1] + cam_speed[1:]),
                                    cfg.rate, cfg.smoothing, cfg.max_gap)
    b_t0, b, _ = _magnitude_on_grid(s.starts, s.ends, np.linalg.norm(s.tracker_rate, axis=1),
                                    cfg.rate, cfg.smoothing, cfg.max_gap)
    motion = (float(np.nanstd(a)), float(np.nanstd(b)))
    if min(motion) < cfg.min_motion:
        raise InputError(
            f"motion too weak to sync: angular speed varies by {motion[0]:.2f} rad/s (camera) "
            f"and {motion[1]:.2f} rad/s (tracker), at least {cfg.min_motion:g} is needed; "
            "rotate the gripper briskly for a few seconds while both record"
        )
    a = (a - np.nanmean(a)) / np.nanstd(a)
    b = (b - np.nanmean(b)) / np.nanstd(b)
    pearson, count = _masked_xcorr(a, b)
    lags = (b_t0 - a_t0) + (np.arange(len(pearson)) - (len(a) - 1)) / cfg.rate
    least = max(cfg.min_overlap, cfg.min_overlap_fraction * min(
        np.isfinite(a).sum(), np.isfinite(b).sum()) / cfg.rate)
    usable = count >= least * cfg.rate
    if cfg.max_offset is not None:
        center = prior.start if prior is not None else 0.0
        usable &= np.abs(s.reference + lags - center) <= cfg.max_offset
    if not usable.any():
        window = ("anywhere in the tracker recording" if cfg.max_offset is None
                  else f"within ±{cfg.max_offset:g} s")
        raise InputError(
            f"the streams never overlap by {least:.1f} s {window}; check that the video "
            "belongs to this session (and that the recording ran while the camera did)"
        )
    return lags[usable], pearson[usable]


def _candidates(lags: np.ndarray, curve: np.ndarray, cfg: SyncConfig, reference: float,
                prior: ClockPrior | None) -> list[Candidate]:
    """The ``cfg.candidates`` highest peaks, at least ``peak_exclusion`` apart."""
    out: list[Candidate] = []
    left = curve.copy()
    for _ in range(cfg.candidates):
        best = int(np.argmax(left))
        if not np.isfinite(left[best]) or left[best] <= -1.0:
            break
        offset = reference + float(lags[best])
        out.append(Candidate(offset, float(left[best]),
                             None if prior is None else prior.admits(offset)))
        left[np.abs(lags - lags[best]) <= cfg.peak_exclusion] = -np.inf
    return out


def _choose(candidates: list[Candidate], cfg: SyncConfig, prior: ClockPrior | None
            ) -> tuple[Candidate, float, str]:
    """The winner, its ambiguity and a note on the prior; refuses weak or tied winners."""
    pool, note = candidates, ""
    if prior is not None:
        admitted = [c for c in candidates if c.admitted]
        if admitted and admitted[0].correlation >= cfg.min_correlation:
            if admitted[0] is not candidates[0]:
                note = (f"the {prior.source} prior ({format_time(prior.start)} "
                        f"±{prior.tolerance:g} s) ruled out a stronger peak at "
                        f"{format_time(candidates[0].offset_s)}")
            pool = admitted
        else:
            note = (f"the {prior.source} prior ({format_time(prior.start)} "
                    f"±{prior.tolerance:g} s) admits no convincing candidate; took the best "
                    "correlation")
    best = pool[0]
    if best.correlation < cfg.min_correlation:
        raise InputError(
            f"no convincing match: best correlation {best.correlation:.2f} < "
            f"{cfg.min_correlation:g}; the video and tracker may not belong together"
        )
    second = pool[1] if len(pool) > 1 else None
    ambiguity = max(second.correlation, 0.0) / best.correlation if second else 0.0
    if second is not None and ambiguity > cfg.max_ambiguity:
        raise InputError(
            f"ambiguous sync: two candidates are near-equal, video start at "
            f"{format_time(best.offset_s)} (correlation {best.correlation:.2f}) and at "
            f"{format_time(second.offset_s)} ({second.correlation:.2f}, "
            f"{100 * ambiguity:.0f}% of the best); record a few seconds of irregular rotation, "
            "or give the camera's UTC offset so that its clock can tell them apart"
        )
    return best, ambiguity, note


def _pairs(s: _Streams, camera: _CameraIntegral, offset: float, drift: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """Camera gyro averaged over each tracker interval, and the tracker rates, where the
    interval maps inside the video (``offset`` relative to the reference)."""
    scale = 1.0 + drift * 1e-6
    vs, ve = (s.starts - offset) / scale, (s.ends - offset) / scale
    inside = (vs >= s.camera_time[0]) & (ve <= s.camera_time[-1])
    return camera.mean(vs[inside], ve[inside]), s.tracker_rate[inside]


def _cost(s: _Streams, camera: _CameraIntegral, offset: float, drift: float,
          rot: np.ndarray) -> float:
    cam, trk = _pairs(s, camera, offset, drift)
    if len(cam) < 10:
        return np.inf
    return float(np.mean(np.sum((trk - cam @ rot.T) ** 2, axis=1)))


def _fine(s: _Streams, camera: _CameraIntegral, coarse: float, cfg: SyncConfig
          ) -> tuple[float, np.ndarray]:
    """Offset (relative) and mount rotation, alternating the offset search and Kabsch."""
    rot = _kabsch(*_pairs(s, camera, coarse, 0.0))
    offset, step = coarse, 2.0 / cfg.rate
    for _ in range(3):
        res = minimize_scalar(lambda x, r=rot: _cost(s, camera, x, 0.0, r),
                              bounds=(offset - step, offset + step), method="bounded",
                              options={"xatol": 1e-6})
        offset = float(res.x)
        rot = _kabsch(*_pairs(s, camera, offset, 0.0))
        step = 2e-3
    return offset, rot


def _drift(s: _Streams, camera: _CameraIntegral, offset: float, rot: np.ndarray,
           cfg: SyncConfig) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Offset at video time 0 and drift (ppm) from per-window offsets, on long overlaps;
    also the window centres (video time) and offsets (relative)."""
    tc = s.camera_time
    lo_all, hi_all = max(tc[0], s.starts[0] - offset), min(tc[-1], s.ends[-1] - offset)
    if hi_all - lo_all < cfg.min_drift_span:
        return offset, 0.0, np.zeros(0), np.zeros(0)
    centers, offsets = [], []
    for lo in np.arange(lo_all, hi_all, cfg.drift_window):
        hi = lo + cfg.drift_window
        sel = ((s.starts - offset) >= lo) & ((s.ends - offset) <= hi)
        if sel.sum() < cfg.drift_window * 20:
            continue
        s_w, e_w, w_w = s.starts[sel], s.ends[sel], s.tracker_rate[sel]
        if np.std(np.linalg.norm(w_w, axis=1)) < cfg.min_motion:
            continue  # no motion in this window: its offset would be noise

        def window_cost(x: float, s_w=s_w, e_w=e_w, w_w=w_w) -> float:
            cam = camera.mean(s_w - x, e_w - x)
            return float(np.mean(np.sum((w_w - cam @ rot.T) ** 2, axis=1)))

        r = minimize_scalar(window_cost, bounds=(offset - 0.05, offset + 0.05),
                            method="bounded", options={"xatol": 1e-6})
        centers.append(0.5 * (lo + hi))
        offsets.append(float(r.x))
    if len(centers) < 2:
        return offset, 0.0, np.zeros(0), np.zeros(0)
    slope, intercept = np.polyfit(centers, offsets, 1)
    return float(intercept), float(slope * 1e6), np.array(centers), np.array(offsets)


def synchronize(
    video_gyro_time: np.ndarray,
    video_gyro: np.ndarray,
    tracker_time: np.ndarray,
    tracker_quat: np.ndarray,
    tracker_valid: np.ndarray | None = None,
    config: SyncConfig | None = None,
    prior: ClockPrior | None = None,
) -> SyncResult:
    """Offset, drift and mount rotation between a camera gyro and its tracker (see above)."""
    cfg = config or SyncConfig()
    s = _prepare(video_gyro_time, video_gyro, tracker_time, tracker_quat, tracker_valid, cfg)
    lags, curve = _correlation(s, cfg, prior)
    candidates = _candidates(lags, curve, cfg, s.reference, prior)
    best, ambiguity, note = _choose(candidates, cfg, prior)
    coarse = best.offset_s - s.reference
    camera = _CameraIntegral(s.camera_time, s.camera_gyro)
    offset, rot = _fine(s, camera, coarse, cfg)
    offset, drift, centers, window_offsets = _drift(s, camera, offset, rot, cfg)
    if len(centers):
        rot = _kabsch(*_pairs(s, camera, offset, drift))
    residual = float(np.sqrt(_cost(s, camera, offset, drift, rot)))
    scale = float(np.sqrt(np.mean(np.sum(s.tracker_rate**2, axis=1))))
    if residual > cfg.max_relative_residual * scale:
        raise InputError(
            f"no consistent match: after alignment (video start at "
            f"{format_time(s.reference + offset)}) the angular velocities still differ by "
            f"{residual:.2f} rad/s RMS ({100 * residual / scale:.0f}% of the motion); the "
            "true offset may lie outside the search window, or the video and tracker do not "
            "belong together"
        )
    return SyncResult(
        offset_s=s.reference + offset,
        drift_ppm=drift,
        confidence=float(np.clip(best.correlation * (1.0 - ambiguity), 0.0, 1.0)),
        correlation=best.correlation,
        ambiguity=float(ambiguity),
        camera_to_tracker_quat=matrix_to_quat(rot),
        residual_rad_s=residual,
        coarse_offset_s=best.offset_s,
        reference_time=s.reference,
        candidates=tuple(candidates),
        prior=prior,
        note=note,
        lags=lags,
        correlation_curve=curve,
        window_centers=centers,
        window_offsets=s.reference + window_offsets,
    )
