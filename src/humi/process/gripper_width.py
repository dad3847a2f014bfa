r"""Gripper width from the two ArUco finger tags seen by the gripper's own GoPro (as UMI).

Per frame: detect (OpenCV ``aruco.ArucoDetector``, corners refined to subpixel) the finger
tags of gripper ``g`` (ids ``6g`` left, ``6g + 1`` right); undistort their corners through the
fisheye model; pose each tag with ``solvePnP`` (``SOLVEPNP_IPPE_SQUARE``) on the normalised
corners; keep a tag only if its depth is within ``nominal_depth ± depth_tolerance`` (a
reflection or another gripper's tag fails the gate); width
:math:`w = x_\mathrm{right} - x_\mathrm{left}`, or :math:`2|x|` from one tag. A per-gripper
calibration (closed and open raw widths, ``humi gripper-calibrate``) maps raw widths linearly
onto the physical range and clips to it, as UMI does. Gaps up to ``max_gap`` seconds are
linearly interpolated and flagged; longer gaps stay invalid.

**Speed.** Detection runs on a region of interest only: around the tags found in the previous
frame, else the image region where finger tags can appear at all (the projection of a 3D box
of tag positions allowed by the depth gate), else the full frame. Frames are decoded and
measured in parallel: the video is split into contiguous segments, one worker process each,
each seeking to its segment; a worker holds one frame at a time, so memory stays flat.

**Thumbnails.** The same decode can keep chosen frames, resized for a dataset
(:class:`Thumbnails`): they go straight into a ``.npy`` file opened as a memory map, so a
long video never sits in memory and a video is decoded once for widths and images.
"""

from __future__ import annotations

import itertools
import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from humi.bundled import umi_file
from humi.camera import (
    ArucoConfig,
    FisheyeIntrinsics,
    PinholeRectifier,
    PinholeView,
)
from humi.errors import ConfigError, HumiError, InputError
from humi.io import save_npz_atomic
from humi.parsers import nonnegative_float, nonnegative_int, positive_float
from humi.process.gripper_layout import GripperLayout
from humi.schema import SchemaError, check_schema

SCHEMA = "humi.gripper_width/1"
CALIBRATION_SCHEMA = "humi.gripper_calibration/1"


@dataclass
class GripperWidthConfig:
    gripper_id: int = field(default=0, metadata={"parse": nonnegative_int})
    """Finger tags ``tags_per_gripper * gripper_id`` (left) and ``+ 1`` (right)."""
    tags_per_gripper: int = 6
    tag_size: float | None = None
    """Finger-tag side (m); None: the ArUco config's size for each id."""
    nominal_depth: float = 0.072
    depth_tolerance: float = 0.008
    max_gap: float = 0.1
    """Longest gap (s) that is interpolated; longer gaps stay invalid."""
    search_box: tuple[tuple[float, float], tuple[float, float]] = ((-0.08, 0.08), (-0.02, 0.1))
    """x and y ranges (m, camera frame) where finger tags can be; z comes from the depth gate."""
    roi_margin: float = 1.0
    """The tracked region of interest extends this many tag sizes beyond the tags."""
    use_roi: bool = True
    min_segment_frames: int = 600
    """Fewest frames per parallel segment: a spawned worker costs about a second to start,
    and on a small machine two 2.7K decoders share memory bandwidth (measured here: two
    segments in parallel run 1.15x one), so short videos are read by one process with
    frame-threaded decoding."""
    detect_tag_pixels: float = 60.0
    """In a tracked region, tags bigger than this (px) are detected on a copy reduced by a
    whole factor towards it, corners refined at full resolution."""
    workers: int = field(default=0, metadata={"parse": nonnegative_int})
    """Decode/detect worker processes (0: all cores)."""

    @property
    def tag_ids(self) -> tuple[int, int]:
        return (self.tags_per_gripper * self.gripper_id,
                self.tags_per_gripper * self.gripper_id + 1)

    @classmethod
    def for_role(cls, layout: GripperLayout, role: str, **settings) -> GripperWidthConfig:
        """The width settings of one hand's gripper under a layout."""
        return cls(gripper_id=layout.gripper_id(role), tags_per_gripper=layout.tags_per_gripper,
                   tag_size=layout.tag_size, nominal_depth=layout.nominal_depth,
                   depth_tolerance=layout.depth_tolerance, **settings)


@dataclass(frozen=True)
class GripperCalibration:
    """Raw tag separations with the gripper closed and fully open, and the widths they mean."""

    gripper_id: int
    closed_raw: float
    open_raw: float
    closed_width: float = field(default=0.0, metadata={"parse": nonnegative_float})
    """Physical opening when closed, m."""
    open_width: float | None = field(default=None, metadata={"parse": positive_float})
    """Physical opening when fully open, m; None: open_raw - closed_raw (fingers touch when
    closed, and the tags move with the fingertips)."""

    def __post_init__(self) -> None:
        numbers = [self.closed_raw, self.open_raw, self.closed_width]
        if self.open_width is not None:
            numbers.append(self.open_width)
        if not all(isinstance(x, int | float) and np.isfinite(x) for x in numbers):
            raise InputError(f"gripper calibration: non-finite or non-numeric values {numbers}")
        if not self.open_raw > self.closed_raw:
            raise InputError(f"gripper calibration: the open separation {self.open_raw:.4f} m is "
                            f"not above the closed one {self.closed_raw:.4f} m")
        if self.closed_width < 0 or (self.open_width is not None
                                     and not self.open_width > self.closed_width):
            raise InputError(f"gripper calibration: widths closed {self.closed_width} m, open "
                            f"{self.open_width} m (open must exceed closed, closed >= 0)")

    @property
    def width_range(self) -> tuple[float, float]:
        """The widths :meth:`apply` gives, [closed, open] in metres: what the public HuMI
        pipeline's ``gripper_range.json`` holds (``min_width``, ``max_width``)."""
        open_width = self.open_width if self.open_width is not None else (
            self.open_raw - self.closed_raw)
        return float(self.closed_width), float(open_width)

    def apply(self, raw: np.ndarray) -> np.ndarray:
        open_width = self.width_range[1]
        span = self.open_raw - self.closed_raw
        if not span > 0:
            raise InputError("gripper calibration has open_raw <= closed_raw")
        gain = (open_width - self.closed_width) / span
        width = self.closed_width + (raw - self.closed_raw) * gain
        return np.clip(width, self.closed_width, open_width)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps({"schema": CALIBRATION_SCHEMA,
                                          **asdict(self)}, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> GripperCalibration:
        try:
            data = json.loads(Path(path).read_text())
            if isinstance(data, dict):  # a hand-written one may carry no schema
                check_schema(data.pop("schema", CALIBRATION_SCHEMA), CALIBRATION_SCHEMA, path,
                             "a gripper calibration",
                             "measure it anew with humi gripper-calibrate")
            return cls(**data)
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except (json.JSONDecodeError, TypeError, AttributeError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: not a gripper calibration ({exc})") from None
        except SchemaError:
            raise
        except HumiError as exc:
            raise InputError(f"{path}: {exc}") from None


@dataclass
class GripperWidths:
    time: np.ndarray
    """(F,) video presentation times, s."""
    width: np.ndarray
    """(F,) metres (calibrated when a calibration was given), NaN where invalid."""
    valid: np.ndarray
    interpolated: np.ndarray
    raw_width: np.ndarray
    """(F,) measured tag separation before calibration and interpolation, NaN if none."""
    tags_seen: np.ndarray
    """(F,) 0, 1 or 2 finger tags inside the depth gate."""
    frames_per_second: float = 0.0
    messages: list[str] = field(default_factory=list)

    @property
    def valid_fraction(self) -> float:
        return float(np.mean(self.valid)) if len(self.valid) else 0.0

    def save(self, path: str | Path) -> None:
        save_npz_atomic(path, schema=np.array(SCHEMA), time=self.time, width=self.width,
                        valid=self.valid, interpolated=self.interpolated,
                        raw_width=self.raw_width, tags_seen=self.tags_seen)


@dataclass(frozen=True)
class Thumbnails:
    """Frames to keep while measuring: ``frame_indices`` (sorted, unique, in presentation
    order) as the policy's pinhole view (:class:`~humi.camera.PinholeRectifier`)
    into the ``.npy`` file ``path``: frame ``frame_indices[i]`` goes to row ``rows[i]``
    (default ``i``). With ``preallocated`` the file already exists (several chapters of one
    recording fill one file); otherwise it is created with one row per frame."""

    frame_indices: np.ndarray
    path: Path
    view: PinholeView = field(default_factory=PinholeView)
    rows: np.ndarray | None = None
    preallocated: bool = False

    @property
    def size(self) -> int:
        return self.view.size

    def row_of(self, i: int) -> int:
        return int(self.rows[i]) if self.rows is not None else int(i)

    def create(self) -> None:
        if self.preallocated:
            return
        allocate_thumbnails(self.path, len(self.frame_indices), self.view.size)


def allocate_thumbnails(path: Path, rows: int, size: int) -> None:
    """A ``(rows, size, size, 3)`` uint8 ``.npy`` file to be filled through memory maps."""
    out = np.lib.format.open_memmap(path, mode="w+", dtype=np.uint8,
                                    shape=(rows, size, size, 3))
    out.flush()
    del out


# ------------------------------------------------------------------------------ per frame


def tag_x_depth(intrinsics: FisheyeIntrinsics, side: float, corners: np.ndarray
                ) -> tuple[float, float] | None:
    """Camera-frame x and depth (m) of a square tag's centre from its four pixel corners
    (undistorted through the fisheye model, then ``SOLVEPNP_IPPE_SQUARE``)."""
    import cv2

    obj = 0.5 * side * np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]],
                                dtype=np.float64)
    norm = intrinsics.undistort(corners).reshape(-1, 1, 2)
    ok, _, tvec = cv2.solvePnP(obj, norm, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return None
    return float(tvec[0, 0]), float(tvec[2, 0])


class FingerTagMeter:
    """Measures the raw width in single grayscale frames (stateful: it tracks the ROI)."""

    def __init__(self, intrinsics: FisheyeIntrinsics, aruco: ArucoConfig,
                 config: GripperWidthConfig) -> None:
        import cv2

        self.intrinsics = intrinsics
        self.config = config
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self.detector = cv2.aruco.ArucoDetector(aruco.dictionary_object(), params)
        self.ids = config.tag_ids
        self.sizes = {i: config.tag_size or aruco.size(i) for i in self.ids}
        self.search_roi = self._search_roi()
        self.tracked: tuple[int, int, int, int] | None = None
        self.tag_pixels = 0.0
        """Side (px) of the tags last found, for the reduced detection."""
        self._subpix = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)

    def _search_roi(self) -> tuple[int, int, int, int]:
        (x0, x1), (y0, y1) = self.config.search_box
        c = self.config
        zs = (c.nominal_depth - c.depth_tolerance, c.nominal_depth + c.depth_tolerance)
        half = max(self.sizes.values())
        corners = np.array([[x, y, z] for x in (x0 - half, x1 + half)
                            for y in (y0 - half, y1 + half) for z in zs])
        px = self.intrinsics.project(corners)
        return self._clip(px.min(axis=0), px.max(axis=0))

    def _clip(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int, int]:
        w, h = self.intrinsics.width, self.intrinsics.height
        return (int(max(lo[0], 0)), int(max(lo[1], 0)), int(min(hi[0] + 1, w)),
                int(min(hi[1] + 1, h)))

    def _detect(self, gray: np.ndarray, roi: tuple[int, int, int, int] | None
                ) -> dict[int, np.ndarray]:
        import cv2

        x0, y0 = (roi[0], roi[1]) if roi else (0, 0)
        image = gray[roi[1]:roi[3], roi[0]:roi[2]] if roi else gray
        # Tags far larger than the detector needs (2.7K: ~180 px) are found on a reduced copy
        # of the tracked region, then their corners refined on the full-resolution image.
        factor = 1
        if roi is not None and roi == self.tracked and self.tag_pixels:
            factor = max(1, int(self.tag_pixels // self.config.detect_tag_pixels))
        if factor > 1:
            # Bilinear, not area: a third of the cost, and the corners are refined at full
            # resolution anyway.
            small = cv2.resize(image, (image.shape[1] // factor, image.shape[0] // factor),
                               interpolation=cv2.INTER_LINEAR)
            corners, ids, _ = self.detector.detectMarkers(small)
            if ids is not None and len(corners):
                pts = np.concatenate([c.reshape(-1, 2) for c in corners]) * factor + (
                    0.5 * (factor - 1))
                pts = cv2.cornerSubPix(image, pts.astype(np.float32).reshape(-1, 1, 2),
                                       (factor + 2, factor + 2), (-1, -1), self._subpix)
                corners = [pts[4 * k:4 * k + 4].reshape(1, 4, 2) for k in range(len(corners))]
        else:
            corners, ids, _ = self.detector.detectMarkers(image)
        found: dict[int, np.ndarray] = {}
        if ids is None:
            return found
        for c, i in zip(corners, ids.ravel(), strict=True):
            if int(i) in self.ids:
                found.setdefault(int(i), []).append(c.reshape(4, 2) + np.array([x0, y0]))
        return found

    def _pose_x(self, marker_id: int, corners: np.ndarray) -> tuple[float, float] | None:
        return tag_x_depth(self.intrinsics, self.sizes[marker_id], corners)

    def measure(self, gray: np.ndarray) -> tuple[float, int]:
        """Raw width (NaN if no tag passes the gate) and the number of gated tags."""
        c = self.config
        # Tracked region, then where tags can be at all, then the full frame (None).
        attempts = [self.tracked, self.search_roi, None] if c.use_roi else [None]
        if attempts[0] is None and c.use_roi:
            attempts = attempts[1:]
        best: tuple[float, int] = (float("nan"), 0)
        for roi in dict.fromkeys(attempts):  # unique, in order
            xs, boxes = self._gated_tags(self._detect(gray, roi))
            if not xs:
                if roi == self.tracked:
                    self.tracked = None
                continue
            left, right = self.ids
            if left in xs and right in xs:
                self._track(boxes)
                return xs[right] - xs[left], 2
            if best[1] == 0:
                # One tag: UMI's 2|x|; but look further out for the other one first.
                best = (2.0 * abs(next(iter(xs.values()))), 1)
                best_boxes = boxes
        if best[1]:
            self._track(best_boxes)
        return best

    def _gated_tags(self, found: dict[int, list[np.ndarray]]
                    ) -> tuple[dict[int, float], list[np.ndarray]]:
        """x of each finger tag whose pose passes the depth gate, and their corners."""
        c = self.config
        xs: dict[int, float] = {}
        boxes = []
        for marker_id, candidates in found.items():
            for corners in candidates:
                pose = self._pose_x(marker_id, corners)
                if pose is None or abs(pose[1] - c.nominal_depth) > c.depth_tolerance:
                    continue  # outside the depth gate: a reflection, another gripper
                xs[marker_id] = pose[0]
                boxes.append(corners)
        return xs, boxes

    def _track(self, boxes: list[np.ndarray]) -> None:
        pts = np.concatenate(boxes)
        # Grow by a fraction of one tag's size: enough for the motion between two frames.
        tag = max(float((b.max(axis=0) - b.min(axis=0)).max()) for b in boxes)
        self.tag_pixels = tag
        pad = self.config.roi_margin * tag
        self.tracked = self._clip(pts.min(axis=0) - pad, pts.max(axis=0) + pad)


# ------------------------------------------------------------------------------ per video


def _frame_pts(path: Path) -> tuple[np.ndarray, float, int, int, np.ndarray]:
    """Sorted frame PTS, the stream's time base, the frame size, and the presentation indices
    of the key frames."""
    import av

    try:
        container = av.open(str(path))
    except av.error.FFmpegError as exc:
        raise InputError(f"{path.name}: not a readable video ({exc})") from None
    with container:
        if not container.streams.video:
            raise InputError(f"{path.name}: holds no video stream")
        stream = container.streams.video[0]
        width, height = stream.codec_context.width, stream.codec_context.height
        packets = [(p.pts, p.is_keyframe) for p in container.demux(stream) if p.pts is not None]
        base = float(stream.time_base)
    if not packets:
        raise InputError(f"{path.name}: the video stream holds no frames")
    packets.sort()
    keys = np.flatnonzero([k for _, k in packets])
    return np.asarray([p for p, _ in packets], dtype=np.int64), base, width, height, keys


def segment_bounds(n: int, workers: int, keyframes: np.ndarray) -> np.ndarray:
    """Frame indices splitting ``n`` frames into about ``workers`` equal segments, each inner
    bound moved to the nearest key frame, so that no worker decodes frames of another's
    segment to reach its own (seeking lands on the key frame before a segment's start)."""
    even = np.linspace(0, n, workers + 1)
    inner = []
    for target in even[1:-1]:
        if len(keyframes):
            k = int(keyframes[np.argmin(np.abs(keyframes - target))])
            if 0 < k < n:
                inner.append(k)
    return np.unique(np.concatenate([[0], inner, [n]])).astype(int)


def _luma(frame) -> np.ndarray:
    """The frame's luma plane as a grayscale image, without a colour conversion when the
    video is planar YUV (GoPro H.264/HEVC are)."""
    if frame.format.name in ("yuv420p", "yuvj420p", "yuv422p", "yuv444p"):
        plane = frame.planes[0]
        rows = np.frombuffer(plane, dtype=np.uint8).reshape(plane.height, plane.line_size)
        return rows[:, : plane.width]
    return frame.to_ndarray(format="gray")


def _measure_segment(args: tuple) -> tuple[int, np.ndarray, np.ndarray]:
    """Worker: decode frames [start, stop) of the video (by PTS order) and measure them."""
    import av
    import cv2

    path, start, stop, first_pts, last_pts, intrinsics, aruco, config, thumbs, threaded = args
    cv2.setNumThreads(1)  # the parallelism is across processes
    meter = FingerTagMeter(intrinsics, aruco, config)
    n = stop - start
    widths = np.full(n, np.nan)
    seen = np.zeros(n, dtype=np.int8)
    keep: dict[int, int] = {}
    images = None
    if thumbs is not None:
        rows = np.flatnonzero((thumbs.frame_indices >= start) & (thumbs.frame_indices < stop))
        keep = {int(thumbs.frame_indices[r]) - start: thumbs.row_of(int(r)) for r in rows}
        if keep:
            images = np.load(thumbs.path, mmap_mode="r+")
            rectify = PinholeRectifier(intrinsics, thumbs.view)
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        if threaded:
            stream.thread_type = "AUTO"  # the only reader: let the decoder use the cores
        if start > 0:
            container.seek(int(first_pts), stream=stream, backward=True, any_frame=False)
        index = 0
        for frame in container.decode(stream):
            if frame.pts is None or frame.pts < first_pts:
                continue
            if frame.pts > last_pts or index >= n:
                break
            widths[index], seen[index] = meter.measure(_luma(frame))
            if index in keep:
                images[keep[index]] = rectify(frame.to_ndarray(format="rgb24"))
            index += 1
    if images is not None:
        images.flush()
    return start, widths, seen


def measure_gripper_widths(
    video: str | Path,
    intrinsics: FisheyeIntrinsics | None = None,
    aruco: ArucoConfig | None = None,
    config: GripperWidthConfig | None = None,
    calibration: GripperCalibration | None = None,
    progress: bool = False,
    thumbnails: Thumbnails | None = None,
) -> GripperWidths:
    """Width per video frame (and the ``thumbnails``, if asked); see the module docstring."""
    import time as _time

    from tqdm import tqdm

    video = Path(video)
    if not video.is_file():
        raise InputError(f"{video}: no such file")
    config = config or GripperWidthConfig()
    aruco = aruco or ArucoConfig.from_umi_yaml(umi_file("aruco_config.yaml"))
    markers = len(aruco.dictionary_object().bytesList)
    if max(config.tag_ids) >= markers:
        raise ConfigError(f"gripper {config.gripper_id}'s finger tags (ids "
                        f"{', '.join(map(str, config.tag_ids))}) are not in {aruco.dictionary} "
                        f"(ids 0 to {markers - 1}): check --gripper-id")
    base = intrinsics or FisheyeIntrinsics.from_umi_json(umi_file("gopro_intrinsics_2_7k.json"))
    t0 = _time.perf_counter()
    pts, time_base, width, height, keyframes = _frame_pts(video)
    times = pts * time_base
    intrinsics = base.scaled_to(width, height)
    n = len(times)
    workers = config.workers or os.cpu_count() or 1
    workers = max(1, min(workers, n // config.min_segment_frames or 1))
    bounds = segment_bounds(n, workers, keyframes)
    if thumbnails is not None:
        if len(thumbnails.frame_indices) and (thumbnails.frame_indices.max() >= n
                                              or thumbnails.frame_indices.min() < 0):
            raise InputError(f"{video.name}: thumbnail frame index outside 0..{n - 1}")
        thumbnails.create()
    threaded = len(bounds) == 2 and (config.workers or os.cpu_count() or 1) > 1
    jobs = [(video, int(a), int(b), int(pts[a]), int(pts[b - 1]), intrinsics, aruco, config,
             thumbnails, threaded) for a, b in itertools.pairwise(bounds) if b > a]
    raw = np.full(n, np.nan)
    seen = np.zeros(n, dtype=np.int8)
    bar = tqdm(total=len(jobs), desc="gripper width", unit="segment", disable=not progress,
               leave=False)
    if len(jobs) == 1:
        results = [_measure_segment(jobs[0])]
        bar.update()
    else:
        results = []
        # spawn, not fork: a forked child of a process whose OpenCV or FFmpeg thread pools
        # are running can deadlock on their locks.
        with ProcessPoolExecutor(len(jobs), mp_context=get_context("spawn")) as pool:
            for result in pool.map(_measure_segment, jobs):
                results.append(result)
                bar.update()
    bar.close()
    for start, w, s in results:
        raw[start:start + len(w)] = w
        seen[start:start + len(s)] = s
    elapsed = _time.perf_counter() - t0
    return finish_widths(times, raw, seen, config, calibration, n / elapsed if elapsed else 0.0)


def finish_widths(times: np.ndarray, raw: np.ndarray, seen: np.ndarray,
                  config: GripperWidthConfig, calibration: GripperCalibration | None,
                  fps: float) -> GripperWidths:
    """Calibrate, interpolate short gaps (flagged), leave long gaps invalid."""
    measured = np.isfinite(raw)
    width = calibration.apply(raw) if calibration is not None else raw.copy()
    interpolated = np.zeros(len(raw), dtype=bool)
    messages: list[str] = []
    if measured.any():
        idx = np.flatnonzero(measured)
        for a, b in itertools.pairwise(idx):
            if b - a > 1 and times[b] - times[a] <= config.max_gap:
                gap = slice(a + 1, b)
                width[gap] = np.interp(times[gap], [times[a], times[b]], [width[a], width[b]])
                interpolated[gap] = True
    else:
        left, right = config.tag_ids
        messages.append(f"no finger tag of gripper {config.gripper_id} (ids {left}, {right}) "
                        "passed detection and the depth gate in any frame: check --gripper-id, "
                        "the ArUco config and the intrinsics; every frame is invalid")
    valid = measured | interpolated
    width[~valid] = np.nan
    return GripperWidths(times, width, valid, interpolated, raw, seen, fps, messages)


def calibrate_gripper(widths: GripperWidths, gripper_id: int,
                      closed_width: float = GripperCalibration.closed_width,
                      open_width: float | None = None) -> GripperCalibration:
    """Closed and open raw widths from a video that closes and fully opens the gripper."""
    return calibration_from_raw(widths.raw_width, gripper_id, closed_width, open_width)


def calibration_from_raw(raw: np.ndarray, gripper_id: int,
                         closed_width: float = GripperCalibration.closed_width,
                         open_width: float | None = None) -> GripperCalibration:
    """The 1st and 99th percentiles of a clip's raw tag separations as closed and open (as
    UMI's and the public HuMI pipeline's per-camera range calibration)."""
    raw = np.asarray(raw, dtype=float)
    raw = raw[np.isfinite(raw)]
    if len(raw) < 10:
        raise InputError("too few frames with finger tags to calibrate (need at least 10)")
    closed, opened = np.percentile(raw, [1.0, 99.0])
    if opened - closed < 0.01:
        raise InputError(f"the gripper barely moved ({1000 * (opened - closed):.1f} mm): close "
                        "it fully and open it fully during the calibration video")
    return GripperCalibration(gripper_id, float(closed), float(opened), closed_width, open_width)
