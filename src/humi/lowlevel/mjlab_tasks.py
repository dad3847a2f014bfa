"""mjlab's entry point for humi (``[project.entry-points."mjlab.tasks"]`` in pyproject).

``import mjlab`` imports every package registered under ``mjlab.tasks``; importing this module
registers ``Humi-Tracking-G1`` and its play variant (:func:`humi.lowlevel.task.register`,
idempotent), so mjlab's own scripts list and train them without importing humi first:
``python -m mjlab.scripts.train Humi-Tracking-G1 ...``.

When a humi module is itself half-way through its import and its own ``import mjlab``
brought us here (``import humi.lowlevel.motion_command`` first, say), registering now would
import that module again, half-made: the task then registers when asked instead
(``humi.lowlevel.register()``, as humi's commands do).
"""

import sys


def _humi_mid_import() -> bool:
    """Whether a humi module is being imported right now (importlib marks its spec)."""
    return any(getattr(getattr(module, "__spec__", None), "_initializing", False)
               for name, module in list(sys.modules.items())
               if name.startswith("humi.") and name != __name__)


if not _humi_mid_import():
    from humi.lowlevel.task import register

    register()
