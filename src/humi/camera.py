"""Fisheye camera intrinsics (UMI's JSON layout) and ArUco marker configuration (UMI's YAML).

UMI's intrinsics JSON stores the OpenCV fisheye model: ``focal_length`` (fx),
``aspect_ratio`` (fy / fx), the principal point and ``radial_distortion_1..4`` = k1..k4, at
``image_width`` × ``image_height``. Videos recorded at another resolution of the same sensor
mode scale every pixel quantity by the size ratio; a different aspect ratio means a different
crop, which no scaling can express, and is refused.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from humi.bundled import umi_file
from humi.errors import ConfigError, InputError


@dataclass(frozen=True)
class FisheyeIntrinsics:
    width: int
    height: int
    K: np.ndarray
    D: np.ndarray

    @classmethod
    def from_umi_json(cls, path: str | Path) -> FisheyeIntrinsics:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
            intr = data["intrinsics"]
            if data.get("intrinsic_type", "FISHEYE") != "FISHEYE":
                raise InputError(f"{path}: intrinsic_type {data['intrinsic_type']!r} is not "
                                 "FISHEYE")
            f = float(intr["focal_length"])
            K = np.array([
                [f, float(intr.get("skew", 0.0)), float(intr["principal_pt_x"])],
                [0.0, f * float(intr["aspect_ratio"]), float(intr["principal_pt_y"])],
                [0.0, 0.0, 1.0],
            ])
            D = np.array([float(intr[f"radial_distortion_{i}"]) for i in range(1, 5)])
            return cls(int(data["image_width"]), int(data["image_height"]), K, D)
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{path}: not a UMI intrinsics JSON ({exc})") from None

    def scaled_to(self, width: int, height: int) -> FisheyeIntrinsics:
        """The same camera at another resolution of the same aspect ratio."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 0.01 * sx:
            raise InputError(
                f"intrinsics are for {self.width}x{self.height}, the video is {width}x{height}: a "
                "different aspect ratio is a different crop; calibrate this mode"
            )
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return replace(self, width=width, height=height, K=K)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of (N, 3) camera-frame points."""
        import cv2

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 3)
        pixels, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.D)
        return pixels.reshape(-1, 2)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) normalised image coordinates (x/z, y/z) of (N, 2) pixels."""
        import cv2

        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.fisheye.undistortPoints(pts, self.K, self.D).reshape(-1, 2)


@dataclass(frozen=True)
class ArucoConfig:
    dictionary: str
    sizes: dict[int, float]
    default_size: float

    @classmethod
    def from_umi_yaml(cls, path: str | Path) -> ArucoConfig:
        import yaml

        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
            name = data["aruco_dict"]["predefined"]
            size_map = data["marker_size_map"]
            default = float(size_map.get("default", 0.0))
            sizes = {int(k): float(v) for k, v in size_map.items() if k != "default"}
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{path}: not a UMI ArUco config ({exc})") from None
        import cv2

        if not hasattr(cv2.aruco, name):
            raise InputError(f"{path}: unknown ArUco dictionary {name!r}")
        return cls(name, sizes, default)

    def size(self, marker_id: int) -> float:
        return self.sizes.get(marker_id, self.default_size)

    def dictionary_object(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))


@dataclass(frozen=True)
class PinholeView:
    """The policy's image: a square pinhole view of the fisheye camera."""

    size: int = 224
    """Output side (pixels)."""
    fov_deg: float = 90.0
    """Field of view across the side (degrees), as the public HuMI pipeline's 90 degree view."""

    def __post_init__(self) -> None:
        if self.size < 8 or not 10.0 <= self.fov_deg < 170.0:
            raise InputError(f"pinhole view {self.size} px, {self.fov_deg} deg: needs at least 8 "
                            "pixels and a field of view in [10, 170) degrees")

    @property
    def camera_matrix(self) -> np.ndarray:
        f = 0.5 * self.size / np.tan(np.radians(self.fov_deg) / 2)
        c = 0.5 * (self.size - 1)
        return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])

    def summary(self) -> dict:
        return {"model": "pinhole", "size": self.size, "fov_deg": self.fov_deg,
                "source": "fisheye rectified (OpenCV fisheye model)"}


class PinholeRectifier:
    r"""Fisheye frames to :class:`PinholeView` images: **the** image preprocessing of humi.

    ``humi process`` (the dataset's frames) and ``humi deploy`` (the live cameras) both call
    it on full RGB frames, so the policy sees in deployment what it trained on.

    Each output pixel :math:`u` looks along the pinhole ray :math:`K_\mathrm{out}^{-1} u`,
    which the fisheye model projects to an input pixel (``cv2.fisheye.
    initUndistortRectifyMap``, computed once per frame size). Only the frame's region that the
    view sees is used (its bounding box, a few pixels wider). Sampling a 2.7K frame straight
    into 224 pixels would alias (about seven input pixels per output pixel), so that region is
    first reduced by an integer factor (area averaging) until about ``oversample`` input
    pixels remain per output pixel; the map is expressed in the reduced region's pixels.
    """

    def __init__(self, intrinsics: FisheyeIntrinsics, view: PinholeView | None = None,
                 oversample: float = 1.5) -> None:
        self.base = intrinsics
        self.view = view or PinholeView()
        self.oversample = oversample
        self._plans: dict[tuple[int, int], tuple] = {}

    def _plan(self, width: int, height: int) -> tuple:
        """(crop box, reduction factor, fixed-point maps) for one frame size."""
        import cv2

        key = (width, height)
        if key in self._plans:
            return self._plans[key]
        cam = self.base.scaled_to(width, height)
        size = (self.view.size, self.view.size)
        pinhole = self.view.camera_matrix
        mx, my = cv2.fisheye.initUndistortRectifyMap(cam.K, cam.D, np.eye(3), pinhole, size,
                                                     cv2.CV_32FC1)
        factor = max(1, int(cam.K[0, 0] / pinhole[0, 0] / self.oversample))
        inside = (mx >= 0) & (mx <= width - 1) & (my >= 0) & (my <= height - 1)
        if inside.any():
            pad = 2 * factor
            x0 = max(0, int(np.floor(mx[inside].min())) - pad)
            y0 = max(0, int(np.floor(my[inside].min())) - pad)
            x1 = min(width, int(np.ceil(mx[inside].max())) + pad + 1)
            y1 = min(height, int(np.ceil(my[inside].max())) + pad + 1)
        else:
            x0, y0, x1, y1 = 0, 0, width, height
        # Whole reduction blocks inside the crop.
        x1 = x0 + max(factor, (x1 - x0) // factor * factor)
        y1 = y0 + max(factor, (y1 - y0) // factor * factor)
        # Input pixel centre x maps to (x - x0 + 0.5) / factor - 0.5 in the reduced crop.
        rx = ((mx - x0 + 0.5) / factor - 0.5).astype(np.float32)
        ry = ((my - y0 + 0.5) / factor - 0.5).astype(np.float32)
        rx[~inside], ry[~inside] = -1e4, -1e4  # outside the frame: black
        map1, map2 = cv2.convertMaps(rx, ry, cv2.CV_16SC2)
        self._plans[key] = ((x0, y0, min(x1, width), min(y1, height)), factor, map1, map2)
        return self._plans[key]

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB frame -> ``(size, size, 3)`` uint8 RGB."""
        import cv2

        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise InputError(f"expected an (H, W, 3) RGB frame, got {rgb.shape}")
        height, width = rgb.shape[:2]
        (x0, y0, x1, y1), factor, map1, map2 = self._plan(width, height)
        region = rgb[y0:y1, x0:x1]
        if factor > 1:
            region = cv2.resize(region, ((x1 - x0) // factor, (y1 - y0) // factor),
                                interpolation=cv2.INTER_AREA)
        return cv2.remap(region, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def default_intrinsics() -> FisheyeIntrinsics:
    """UMI's GoPro (Max Lens Mod) 2.7K intrinsics, the default for every humi camera."""
    return FisheyeIntrinsics.from_umi_json(umi_file("gopro_intrinsics_2_7k.json"))
