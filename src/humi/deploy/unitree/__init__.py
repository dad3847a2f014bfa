"""The real G1 (and Unitree's MuJoCo simulator of it) over DDS, on humi's own message types:
:mod:`~humi.deploy.unitree.messages` (Unitree's IDL), :mod:`~humi.deploy.unitree.crc`,
:mod:`~humi.deploy.unitree.channel`, :mod:`~humi.deploy.unitree.motion_switcher` and the
backend, :class:`~humi.deploy.unitree.backend.UnitreeBackend`. Needs ``cyclonedds`` (the
``robot`` extra)."""
