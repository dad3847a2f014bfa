"""humi: the Humanoid Manipulation Interface for the Unitree G1.

Capture (trackers, IK preview, recorder) -> process (sync, gripper width, batch IK,
datasets) -> learn (low-level RL tracker, high-level diffusion policy) -> deploy.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"


def _offscreen_gl() -> None:
    """MuJoCo picks its OpenGL backend once, when ``mujoco`` is first imported, from
    ``MUJOCO_GL``. Unset on Linux, humi asks for EGL (Mesa's renders on the CPU; mjlab does
    the same on import), or OSMesa where only that is installed; a value already set, or
    another system, is left alone. Rendering code says clearly when no backend works."""
    if not _sys.platform.startswith("linux") or "MUJOCO_GL" in _os.environ:
        return
    import ctypes.util

    if ctypes.util.find_library("EGL"):
        _os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        _os.environ["MUJOCO_GL"] = "osmesa"


_offscreen_gl()
