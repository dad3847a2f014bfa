"""mjlab's entry point for humi (``[project.entry-points."mjlab.tasks"]`` in pyproject).

``import mjlab`` imports every package registered under ``mjlab.tasks``; importing this module
registers ``Humi-Tracking-G1`` and its play variant (:func:`humi.lowlevel.task.register`,
idempotent), so mjlab's own scripts list and train them without importing humi first:
``python -m mjlab.scripts.train Humi-Tracking-G1 ...``.
"""

import sys

_task = sys.modules.get("humi.lowlevel.task")
if _task is None or hasattr(_task, "register"):
    from humi.lowlevel.task import register

    register()
# Otherwise humi.lowlevel.task is being imported and its first ``import mjlab`` brought us
# here: the task registers when asked (``humi.lowlevel.register()``), as humi's commands do.
