"""mjlab's entry point for humi (``[project.entry-points."mjlab.tasks"]`` in pyproject).

``import mjlab`` imports every package registered under ``mjlab.tasks``; importing this module
registers ``Humi-Tracking-G1`` and its play variant (:func:`humi.lowlevel.task.register`,
idempotent), so mjlab's own scripts list and train them without importing humi first:
``python -m mjlab.scripts.train Humi-Tracking-G1 ...``.
"""

from humi.lowlevel.task import register

register()
