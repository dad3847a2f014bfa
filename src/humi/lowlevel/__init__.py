"""The low-level whole-body controller: the ``Humi-Tracking-G1`` mjlab task (teacher).

Importing :mod:`humi.lowlevel.task` (or ``humi.lowlevel.register()``) registers
``Humi-Tracking-G1`` and ``Humi-Tracking-G1-Play`` with mjlab's task registry. The formulas
(:mod:`~humi.lowlevel.rewards`, :mod:`~humi.lowlevel.schedules`, :mod:`~humi.lowlevel.speed`,
:mod:`~humi.lowlevel.randomization`) import without mjlab.
"""


def register() -> None:
    from humi.lowlevel.task import register as _register

    _register()
