"""Render gripper-camera videos of UMI finger tags with a known width (ground truth).

Each finger carries an ArUco tag (ids ``6g`` left and ``6g + 1`` right for gripper ``g``,
16 mm, DICT_4X4_50, generated with ``cv2.aruco.generateImageMarker``) facing the camera at
about 7 cm depth. Per frame the tags' 3D corners are placed so that their **centres are
``width`` apart along the camera x axis** (``x = ∓width/2``; that separation is the ground
truth, and what UMI's rule ``x_right − x_left`` measures), tilted a few degrees, with a little
depth jitter; every pixel's ray through the fisheye model is intersected with the tag plane to
texture it. The background is a moving random texture; lighting gain, blur and sensor noise
change per frame; the result is H.264 in an MP4.

Options exercise the failure cases: ``occluded`` frames hide both tags behind a dark blob, and
``distractor`` frames add a copy of the left tag 15 cm away (a reflection), outside the depth
gate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.bundled import umi_file
from humi.camera import ArucoConfig, FisheyeIntrinsics
from humi.errors import InputError
from humi.geometry import quat_from_euler, quat_to_matrix


@dataclass
class TagScene:
    """Where the finger tags sit in the camera frame (metres)."""

    gripper_id: int = 0
    depth: float = 0.072
    height: float = 0.035
    """Tag centres below the optical axis (image y points down)."""
    tilt_deg: float = 6.0
    depth_jitter: float = 0.0015
    margin: float = 0.25
    """White quiet zone around each tag, as a fraction of its side."""


def _ray_map(intrinsics: FisheyeIntrinsics) -> np.ndarray:
    """(H, W, 3) unit-depth rays (x/z, y/z, 1) of every pixel."""
    ys, xs = np.mgrid[0 : intrinsics.height, 0 : intrinsics.width].astype(np.float64)
    norm = intrinsics.undistort(np.stack([xs.ravel(), ys.ravel()], axis=1))
    rays = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
    return rays.reshape(intrinsics.height, intrinsics.width, 3).astype(np.float32)


def _marker_texture(aruco: ArucoConfig, marker_id: int, margin: float, pixels: int = 120
                    ) -> np.ndarray:
    import cv2

    marker = cv2.aruco.generateImageMarker(aruco.dictionary_object(), marker_id, pixels)
    pad = round(margin * pixels)
    return cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def _draw_tag(image: np.ndarray, rays: np.ndarray, intrinsics: FisheyeIntrinsics,
              texture: np.ndarray, center: np.ndarray, rotation: np.ndarray, side: float,
              margin: float) -> None:
    import cv2

    half = 0.5 * side * (1.0 + 2.0 * margin)
    e1, e2, normal = rotation[:, 0], rotation[:, 1], rotation[:, 2]
    corners = np.array([center + sx * half * e1 + sy * half * e2
                        for sx in (-1, 1) for sy in (-1, 1)])
    px = intrinsics.project(corners)
    x0, y0 = np.floor(px.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 2
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, intrinsics.width), min(y1, intrinsics.height)
    if x1 <= x0 or y1 <= y0:
        return
    r = rays[y0:y1, x0:x1]
    t = float(normal @ center) / (r @ normal)
    points = r * t[..., None] - center
    a = (points @ e1 + half) / (2 * half) * texture.shape[1]
    b = (points @ e2 + half) / (2 * half) * texture.shape[0]
    inside = (a >= 0) & (a < texture.shape[1]) & (b >= 0) & (b < texture.shape[0])
    patch = cv2.remap(texture, a.astype(np.float32), b.astype(np.float32), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REPLICATE)
    region = image[y0:y1, x0:x1]
    region[inside] = patch[inside]


@dataclass
class _TagPainter:
    """Draws the finger tags' frames: a textured background that drifts, the two tags at
    the gripper's width through the fisheye, an optional distractor tag or occluder, blur
    and sensor noise. Its random draws, in order, make the video (the sample's recipe)."""

    intrinsics: FisheyeIntrinsics
    aruco: ArucoConfig
    scene: TagScene
    rays: np.ndarray
    textures: dict[int, np.ndarray]
    ids: tuple[int, int]
    background: np.ndarray
    noise_bank: np.ndarray
    """Sensor noise: a few fields drawn once, each frame a random window of one (drawing 5.5M
    normals per 2.7K frame cost more than the rest of the frame)."""
    drift: np.ndarray

    @classmethod
    def build(cls, rng: np.random.Generator, intrinsics: FisheyeIntrinsics,
              aruco: ArucoConfig, scene: TagScene, resolution: tuple[int, int],
              texture_noise: float) -> _TagPainter:
        import cv2

        ids = (6 * scene.gripper_id, 6 * scene.gripper_id + 1)
        textures = {i: _marker_texture(aruco, i, scene.margin) for i in ids}
        w, h = resolution
        coarse = rng.uniform(40, 215, size=(h // 24 + 2, w // 24 + 2)).astype(np.float32)
        background = cv2.resize(coarse, (w + 96, h + 96), interpolation=cv2.INTER_CUBIC)
        background += rng.normal(0, texture_noise, background.shape).astype(np.float32)
        noise_bank = rng.normal(0, 3.0, (3, h + 32, w + 32)).astype(np.float32)
        return cls(intrinsics, aruco, scene, _ray_map(intrinsics), textures, ids, background,
                   noise_bank, np.zeros(2))

    def frame(self, rng: np.random.Generator, width: float, occluded: bool,
              distractor: bool) -> np.ndarray:
        """The next grey frame with the tags ``width`` apart."""
        import cv2

        scene, intrinsics = self.scene, self.intrinsics
        h, w = self.noise_bank.shape[1] - 32, self.noise_bank.shape[2] - 32
        self.drift = np.clip(self.drift + rng.normal(0, 3, 2), -45, 45)
        ox, oy = (48 + self.drift).astype(int)
        image = self.background[oy:oy + h, ox:ox + w].copy()
        image = np.clip(image * rng.uniform(0.75, 1.2) + rng.uniform(-15, 15), 0, 255)
        image = image.astype(np.uint8)
        left_id, right_id = self.ids
        for marker_id, sign in ((left_id, -1.0), (right_id, 1.0)):
            tilt = np.radians(scene.tilt_deg) * np.array([0.6, sign, 0.0])
            tilt += np.radians(rng.normal(0, 1.0, 3))
            rotation = quat_to_matrix(quat_from_euler(tilt, "xyz"))
            center = np.array([sign * width / 2, scene.height,
                               scene.depth + rng.normal(0, scene.depth_jitter)])
            _draw_tag(image, self.rays, intrinsics, self.textures[marker_id], center,
                      rotation, self.aruco.size(marker_id), scene.margin)
        if distractor:
            rotation = quat_to_matrix(quat_from_euler(np.radians([5.0, -5.0, 10.0]), "xyz"))
            _draw_tag(image, self.rays, intrinsics, self.textures[left_id],
                      np.array([0.05, -0.02, 0.15]), rotation, self.aruco.size(left_id),
                      scene.margin)
        if occluded:
            cy = int(intrinsics.project(np.array([[0.0, scene.height, scene.depth]]))[0, 1])
            cv2.ellipse(image, (w // 2, cy), (int(0.45 * w), int(0.2 * h)), 0, 0, 360,
                        int(rng.uniform(20, 60)), -1)
        image = cv2.GaussianBlur(image, (0, 0), rng.uniform(0.4, 1.1))
        k, nx, ny = rng.integers(3), rng.integers(32), rng.integers(32)
        noisy = image.astype(np.float32) + self.noise_bank[k, ny:ny + h, nx:nx + w]
        return np.clip(noisy, 0, 255).astype(np.uint8)


def render_gripper_video(
    path: str | Path,
    widths: np.ndarray,
    fps: float = 30.0,
    resolution: tuple[int, int] = (1352, 1014),
    intrinsics: FisheyeIntrinsics | None = None,
    aruco: ArucoConfig | None = None,
    scene: TagScene | None = None,
    occluded: np.ndarray | None = None,
    distractor: np.ndarray | None = None,
    seed: int = 0,
    crf: int = 18,
    texture_noise: float = 12.0,
    bitrate: float | None = None,
) -> dict[str, np.ndarray]:
    """Write the video and return its ground truth: ``time``, ``width``, ``occluded``.

    ``crf`` is x264's constant rate factor: 18 is near-lossless, 30 about a tenth the size
    (the bundled sample's setting; the sensor noise is what costs bits). ``texture_noise``
    is the grey-level spread of the background's fine texture: 12 is a busy, grainy scene that
    is slow to search for tags; real rooms seen by a GoPro are smoother (about 3).
    ``bitrate`` (Mbit/s) encodes at that average rate instead, as a camera does (a GoPro's
    2.7K60: about 60; decoding costs grow with it).
    """
    import av

    scene = scene or TagScene()
    aruco = aruco or ArucoConfig.from_umi_yaml(umi_file("aruco_config.yaml"))
    intrinsics = (intrinsics or FisheyeIntrinsics.from_umi_json(
        umi_file("gopro_intrinsics_2_7k.json"))).scaled_to(*resolution)
    if resolution[0] % 2 or resolution[1] % 2:
        raise InputError(f"H.264 (yuv420p) needs even frame sizes, got {resolution}")
    widths = np.asarray(widths, dtype=float)
    n = len(widths)
    occluded = np.zeros(n, bool) if occluded is None else np.asarray(occluded, bool)
    distractor = np.zeros(n, bool) if distractor is None else np.asarray(distractor, bool)
    rng = np.random.default_rng(seed)
    painter = _TagPainter.build(rng, intrinsics, aruco, scene, resolution, texture_noise)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = resolution
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=round(fps))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.options = ({"crf": str(crf), "preset": "veryfast"} if bitrate is None else
                          {"preset": "veryfast", "maxrate": f"{bitrate:g}M",
                           "bufsize": f"{2 * bitrate:g}M"})
        if bitrate is not None:
            stream.codec_context.bit_rate = int(bitrate * 1e6)
        # A key frame every half second: short GOPs, as cameras write for editing, so that
        # a reader can start decoding anywhere (x264's default is one every 250 frames).
        stream.codec_context.gop_size = max(1, round(fps / 2))
        for f in range(n):
            gray = painter.frame(rng, widths[f], bool(occluded[f]), bool(distractor[f]))
            frame = av.VideoFrame.from_ndarray(gray, format="gray").reformat(format="yuv420p")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return {"time": np.arange(n) / fps, "width": widths, "occluded": occluded}
