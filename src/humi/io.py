"""File helpers shared by every format: atomic ``.npz`` writes and checked ``.npz`` reads."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from humi.errors import InputError


def save_npz_atomic(path: str | Path, **arrays: np.ndarray) -> None:
    """Write an ``.npz`` next to its destination, then rename: a crash never leaves half a
    file where a reader will look."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def load_npz(path: str | Path, required: tuple[str, ...] = (), what: str = "file"
             ) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` (no pickles); a missing file, a corrupt archive or a missing
    ``required`` key is a :class:`HumiError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise InputError(f"{path}: not a {what} (lacks {missing})")
    return arrays
