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
from importlib import resources
from pathlib import Path

import numpy as np

from humi.errors import HumiError


def bundled(name: str) -> Path:
    """Path of a bundled UMI calibration file (``humi/data/umi``)."""
    return Path(str(resources.files("humi") / "data" / "umi" / name))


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
                raise HumiError(f"{path}: intrinsic_type {data['intrinsic_type']!r} is not FISHEYE")
            f = float(intr["focal_length"])
            K = np.array([
                [f, float(intr.get("skew", 0.0)), float(intr["principal_pt_x"])],
                [0.0, f * float(intr["aspect_ratio"]), float(intr["principal_pt_y"])],
                [0.0, 0.0, 1.0],
            ])
            D = np.array([float(intr[f"radial_distortion_{i}"]) for i in range(1, 5)])
            return cls(int(data["image_width"]), int(data["image_height"]), K, D)
        except FileNotFoundError:
            raise HumiError(f"{path}: no such file") from None
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise HumiError(f"{path}: not a UMI intrinsics JSON ({exc})") from None

    def scaled_to(self, width: int, height: int) -> FisheyeIntrinsics:
        """The same camera at another resolution of the same aspect ratio."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 0.01 * sx:
            raise HumiError(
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
            raise HumiError(f"{path}: no such file") from None
        except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise HumiError(f"{path}: not a UMI ArUco config ({exc})") from None
        import cv2

        if not hasattr(cv2.aruco, name):
            raise HumiError(f"{path}: unknown ArUco dictionary {name!r}")
        return cls(name, sizes, default)

    def size(self, marker_id: int) -> float:
        return self.sizes.get(marker_id, self.default_size)

    def dictionary_object(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
