"""The high-level dataset (zarr v3, DESIGN §3) and its windowed reader.

One group::

    data/camera0_rgb, data/camera1_rgb   (N, 224, 224, 3) uint8, one frame a chunk
    data/<keypoint>_pos, _quat           (N, 3), (N, 4) wxyz, for the five keypoints, in the
                                         robot's convention (:mod:`humi.keypoints`)
    data/left_gripper_width, ...right..  (N, 1) metres
    data/joint_pos                       (N, 29) from the IK
    data/timestamp                       (N,) seconds on the session's tracker clock
    meta/episode_ends                    (E,) int64, exclusive ends (UMI's convention)

attributes: ``schema``, ``fps`` (20 Hz default, the policy's rate), ``keypoints``, ``cameras``,
``joint_names``, ``sources`` and ``episodes`` (one entry per episode: label, its language
``prompt``, videos, whether each gripper's widths are calibrated), and what the producer
adds (``humi process``: the image model, whether the trackers were calibrated, the gripper
layout, the clock).

:class:`HighLevelDataset` yields training windows without loading the images (the small
per-step arrays are read into memory once): each key is read over
``[t + start, t + start + length)`` for a sample at step ``t`` of an episode, clamped to the
episode (edge frames repeated, as Diffusion Policy's sampler pads).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from humi.errors import InputError
from humi.robot import KEYPOINT_NAMES, SIGHTED_KEYPOINTS
from humi.schema import check_schema

SCHEMA = "humi.highlevel/1"
LOWDIM_BYTES = 4096
WHOLE_READ_BYTES = 512 << 20
"""A dataset whose other arrays (the images) total at most this many bytes is read into
memory whole, at its first window (one read instead of one per window: the small datasets
of a first training, and the tests); a larger one is read per window. Each DataLoader worker
holds its own copy."""
"""Arrays with at most this many bytes per step are held in memory by the reader."""
CAMERAS = ("camera0", "camera1")
GRIPPERS = SIGHTED_KEYPOINTS
"""The grippers, in the order of the width columns."""


class HighLevelDatasetWriter:
    """Appends episodes to a new high-level zarr dataset."""

    def __init__(self, path: str | Path, joint_names: tuple[str, ...], fps: float = 20.0,
                 image_size: int = 224, overwrite: bool = False,
                 attrs: dict | None = None) -> None:
        import zarr

        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise InputError(f"{self.path}: exists; pass overwrite to replace it")
        self.group = zarr.open_group(str(self.path), mode="w")
        n_joints = len(joint_names)
        specs = {f"data/{c}_rgb": ((image_size, image_size, 3), "uint8") for c in CAMERAS}
        for k in KEYPOINT_NAMES:
            specs[f"data/{k}_pos"] = ((3,), "float64")
            specs[f"data/{k}_quat"] = ((4,), "float64")
        for g in GRIPPERS:
            specs[f"data/{g}_width"] = ((1,), "float32")
        specs["data/joint_pos"] = ((n_joints,), "float32")
        specs["data/timestamp"] = ((), "float64")
        self.arrays = {}
        for name, (shape, dtype) in specs.items():
            chunk = (1, *shape) if name.endswith("_rgb") else (1024, *shape)
            self.arrays[name] = self.group.create_array(name, shape=(0, *shape), chunks=chunk,
                                                        dtype=dtype)
        self.episode_ends = self.group.create_array("meta/episode_ends", shape=(0,),
                                                    chunks=(1024,), dtype="int64")
        self.image_size = image_size
        self.sources: list[str] = []
        self.episodes: list[dict] = []
        self.group.attrs.update({
            **(attrs or {}), "schema": SCHEMA, "fps": fps, "keypoints": list(KEYPOINT_NAMES),
            "cameras": list(CAMERAS), "joint_names": list(joint_names), "sources": [],
            "episodes": [],
        })
        self._count = 0

    def add_episode(self, timestamp: np.ndarray, images: dict[str, np.ndarray],
                    keypoint_pos: np.ndarray, keypoint_quat: np.ndarray,
                    gripper_widths: np.ndarray, joint_pos: np.ndarray, source: str = "",
                    info: dict | None = None) -> int:
        """Append one episode of T steps; returns its index."""
        t = len(timestamp)
        s = self.image_size
        checks = {
            "keypoint_pos": (keypoint_pos, (t, len(KEYPOINT_NAMES), 3)),
            "keypoint_quat": (keypoint_quat, (t, len(KEYPOINT_NAMES), 4)),
            "gripper_widths": (gripper_widths, (t, 2)),
            "joint_pos": (joint_pos, (t, self.arrays["data/joint_pos"].shape[1])),
        }
        checks.update({f"images[{c}]": (images.get(c), (t, s, s, 3)) for c in CAMERAS})
        for name, (array, shape) in checks.items():
            if array is None or np.shape(array) != shape:
                raise InputError(f"episode {name} must have shape {shape}, got "
                                f"{None if array is None else np.shape(array)}")
        if t == 0:
            raise InputError("an episode needs at least one step")
        for c in CAMERAS:
            self.arrays[f"data/{c}_rgb"].append(np.asarray(images[c], dtype=np.uint8))
        for k, name in enumerate(KEYPOINT_NAMES):
            self.arrays[f"data/{name}_pos"].append(keypoint_pos[:, k])
            self.arrays[f"data/{name}_quat"].append(keypoint_quat[:, k])
        for g, name in enumerate(GRIPPERS):
            self.arrays[f"data/{name}_width"].append(gripper_widths[:, g:g + 1])
        self.arrays["data/joint_pos"].append(joint_pos)
        self.arrays["data/timestamp"].append(np.asarray(timestamp, dtype=np.float64))
        self._count += t
        self.episode_ends.append(np.array([self._count], dtype=np.int64))
        self.sources.append(source)
        self.episodes.append(info or {})
        self.group.attrs.update({"sources": self.sources, "episodes": self.episodes})
        return len(self.sources) - 1


@dataclass(frozen=True)
class Window:
    start: int
    """Offset of the first step read, relative to the sample's step."""
    length: int


DEFAULT_WINDOWS: dict[str, Window] = {
    **{f"{c}_rgb": Window(0, 1) for c in CAMERAS},
    "joint_pos": Window(-2, 3),
    **{f"{k}_pos": Window(0, 49) for k in KEYPOINT_NAMES},
    **{f"{k}_quat": Window(0, 49) for k in KEYPOINT_NAMES},
    **{f"{g}_width": Window(0, 49) for g in GRIPPERS},
}
"""The paper's policy: cameras at horizon 1, joint angles at horizon 3, and the current step
plus 48 future steps of keypoints and widths (the chunk's reference and its actions)."""


class HighLevelDataset:
    """Training windows over a high-level zarr dataset, read lazily, by episode."""

    def __init__(self, path: str | Path, windows: dict[str, Window] | None = None,
                 episodes: list[int] | None = None,
                 whole_read_bytes: int = WHOLE_READ_BYTES) -> None:
        import zarr

        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"{self.path}: no such dataset")
        try:
            self.group = zarr.open_group(str(self.path), mode="r")
        except Exception as exc:  # zarr raises several types for a non-zarr folder
            raise InputError(f"{self.path}: not a zarr dataset ({exc})") from None
        check_schema(self.group.attrs.get("schema"), SCHEMA, self.path,
                     "a humi high-level dataset", "write it anew with humi process")
        self.windows = windows or DEFAULT_WINDOWS
        missing = [k for k in self.windows if f"data/{k}" not in self.group]
        if missing:
            raise InputError(f"{self.path}: no arrays for {missing}")
        self.episode_ends = np.asarray(self.group["meta/episode_ends"][:], dtype=np.int64)
        self.episode_starts = np.concatenate([[0], self.episode_ends[:-1]])
        self.choose(episodes)
        self.fps = float(self.group.attrs["fps"])
        # Low-dimensional arrays (keypoints, widths, joints: bytes per step) are read into
        # memory once; images stay on disk and are read per window, or whole at the first
        # window when they fit in whole_read_bytes.
        self._arrays = {}
        large = []
        for k in self.windows:
            array = self.group[f"data/{k}"]
            per_step = int(np.prod(array.shape[1:])) * array.dtype.itemsize
            self._arrays[k] = self._read(k, array, slice(None)) if per_step <= LOWDIM_BYTES \
                else array
            if per_step > LOWDIM_BYTES:
                large.append(k)
        total = sum(self._arrays[k].nbytes for k in large)
        self._read_whole = large if total <= whole_read_bytes else []

    def choose(self, episodes: list[int] | None) -> None:
        """Draw windows from these episodes only (None: all)."""
        chosen = range(len(self.episode_ends)) if episodes is None else episodes
        bad = [e for e in chosen if not 0 <= e < len(self.episode_ends)]
        if bad:
            raise InputError(f"{self.path}: no episodes {bad} (it has "
                             f"{len(self.episode_ends)})")
        self.index = np.array([(e, t) for e in chosen
                               for t in range(self.episode_starts[e], self.episode_ends[e])],
                              dtype=np.int64).reshape(-1, 2)

    @property
    def num_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def attrs(self) -> dict:
        """The dataset's attributes (the module docstring)."""
        return dict(self.group.attrs)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        while self._read_whole:
            key = self._read_whole.pop()
            self._arrays[key] = self._read(key, self._arrays[key], slice(None))
        episode, step = self.index[i]
        lo, hi = self.episode_starts[episode], self.episode_ends[episode] - 1
        out = {}
        for key, w in self.windows.items():
            first = step + w.start
            rows = np.clip(np.arange(first, first + w.length), lo, hi)
            a, b = int(rows.min()), int(rows.max()) + 1
            block = self._read(key, self._arrays[key], slice(a, b))  # one contiguous read
            out[key] = block[rows - a]
        return out

    def episode_info(self, e: int) -> dict:
        """What the producer recorded about episode ``e`` (empty for older datasets)."""
        episodes = self.group.attrs.get("episodes", [])
        return dict(episodes[e]) if e < len(episodes) else {}

    def prompt(self, e: int) -> str:
        """Episode ``e``'s language prompt (its label in datasets from before prompts)."""
        info = self.episode_info(e)
        return str(info.get("prompt", info.get("label", "")))

    def episode(self, e: int, key: str) -> np.ndarray:
        """All steps of one episode for one key."""
        return self._read(key, self.group[f"data/{key}"],
                          slice(self.episode_starts[e], self.episode_ends[e]))

    def _read(self, key: str, array, rows: slice) -> np.ndarray:
        """``array[rows]``; a chunk that cannot be read (truncated, a decompression error)
        is a :class:`HumiError` naming the dataset and the array, not a codec's traceback."""
        if isinstance(array, np.ndarray):
            return array[rows]
        try:
            return array[rows]
        except Exception as exc:  # numcodecs and zarr raise RuntimeError, ValueError, ...
            _settle_zarr_reads()
            raise InputError(f"{self.path}: data/{key} steps {rows.start or 0} to "
                            f"{rows.stop if rows.stop is not None else 'the end'}: a chunk "
                            f"cannot be read ({type(exc).__name__}: {exc}); the dataset is "
                            "damaged: write it again with humi process") from None


MATCHING_ATTRS = ("fps", "keypoints", "cameras", "joint_names", "image")
"""What datasets read as one must share: rate, keypoints, cameras, joints and the cameras'
view (the image model: size, field of view)."""


class HighLevelDatasets:
    """Several high-level datasets read as one (``humi train highlevel --dataset A B``):
    their episodes numbered through them in the order given, windows as
    :class:`HighLevelDataset` gives them. Datasets that differ in :data:`MATCHING_ATTRS` or
    image size are refused, naming the first difference."""

    def __init__(self, paths: str | Path | list[str | Path], windows: dict[str, Window] | None
                 = None, episodes: list[int] | None = None,
                 whole_read_bytes: int = WHOLE_READ_BYTES) -> None:
        paths = [paths] if isinstance(paths, str | Path) else list(paths)
        if not paths:
            raise InputError("no dataset given")
        if len({Path(p).resolve() for p in paths}) != len(paths):
            raise InputError(f"a dataset is given twice in {[str(p) for p in paths]}")
        self.parts = [HighLevelDataset(p, windows, None, whole_read_bytes) for p in paths]
        first = self.parts[0]
        for part in self.parts[1:]:
            for key in MATCHING_ATTRS:
                if part.attrs.get(key) != first.attrs.get(key):
                    raise InputError(
                        f"{part.path}: its {key} ({part.attrs.get(key)!r}) differs from "
                        f"{first.path}'s ({first.attrs.get(key)!r}); datasets trained together "
                        "must be processed alike")
            if part.group["data/camera0_rgb"].shape[1:] != first.group["data/camera0_rgb"] \
                    .shape[1:]:
                raise InputError(f"{part.path}: its images differ in size from {first.path}'s")
        self.offsets = np.cumsum([0] + [p.num_episodes for p in self.parts])
        self.fps = first.fps
        self.choose(episodes)

    def choose(self, episodes: list[int] | None) -> None:
        """Draw windows from these episodes (numbered through all parts) only; None: all."""
        chosen = list(range(self.num_episodes)) if episodes is None else list(episodes)
        bad = [e for e in chosen if not 0 <= e < self.num_episodes]
        if bad:
            raise InputError(f"no episodes {bad} (the datasets have {self.num_episodes})")
        for d, part in enumerate(self.parts):
            lo, hi = self.offsets[d], self.offsets[d + 1]
            part.choose([e - lo for e in chosen if lo <= e < hi])
        self._lengths = np.cumsum([0] + [len(p) for p in self.parts])

    def locate(self, e: int) -> tuple[HighLevelDataset, int]:
        """The part holding episode ``e`` and its number there."""
        d = int(np.searchsorted(self.offsets, e, side="right")) - 1
        return self.parts[d], int(e - self.offsets[d])

    @property
    def num_episodes(self) -> int:
        return int(self.offsets[-1])

    @property
    def attrs(self) -> dict:
        """The first dataset's attributes (the others match it in :data:`MATCHING_ATTRS`)."""
        return self.parts[0].attrs

    def __len__(self) -> int:
        return int(self._lengths[-1])

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        d = int(np.searchsorted(self._lengths, i, side="right")) - 1
        return self.parts[d][int(i - self._lengths[d])]

    def episode(self, e: int, key: str) -> np.ndarray:
        part, local = self.locate(e)
        return part.episode(local, key)

    def episode_info(self, e: int) -> dict:
        part, local = self.locate(e)
        return {**part.episode_info(local), "dataset": str(part.path)}

    def prompt(self, e: int) -> str:
        part, local = self.locate(e)
        return part.prompt(local)


def _settle_zarr_reads() -> None:
    """Wait for the chunk reads zarr still runs after one of them failed, collecting their
    errors: left running, they fail again at interpreter exit, each printing a traceback
    ("Task exception was never retrieved") after humi's one-line error."""
    import asyncio
    import contextlib

    from zarr.core.sync import sync

    async def settle() -> None:
        others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        await asyncio.gather(*others, return_exceptions=True)

    with contextlib.suppress(Exception):  # only tidying up after the error being raised
        sync(settle(), timeout=30)
