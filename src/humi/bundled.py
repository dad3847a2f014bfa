"""The data that ships inside the package, found through its resources (wherever humi is
installed): the sample session (``humi demo``), the CMU walk it is made from, UMI's gripper
files.

In a checkout they live in ``src/humi/data``; ``data/sample`` at the repository's root is a
link to the same folder, for the paths the README and the docs name.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

DATA = Path(str(resources.files("humi") / "data"))
"""The package's data folder."""
SAMPLE = DATA / "sample"
SAMPLE_SESSION = SAMPLE / "session"
"""The bundled session (real-hardware layout; ``data/sample/README.md``)."""
SAMPLE_BVH = SAMPLE / "cmu_12_01_walk.bvh"
"""CMU 12_01, the walk the sample session is made from."""


def umi_file(name: str) -> Path:
    """A bundled UMI calibration file (``humi/data/umi``: its GoPro intrinsics, its ArUco
    configuration)."""
    return DATA / "umi" / name
