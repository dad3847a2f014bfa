"""The CRC that the G1 checks on every ``rt/lowcmd`` (and sets on ``rt/lowstate``).

Unitree's SDK (``unitree_sdk2py/utils/crc.py``) packs the message as its C struct (little
endian, 4-byte aligned: :data:`LOW_CMD_LAYOUT`, 1004 bytes; :data:`LOW_STATE_LAYOUT`, 2092),
reads it as 32-bit words, drops the last (the ``crc`` itself) and runs, for each word from
its most significant bit down,

.. math:: c \\leftarrow (c \\ll 1) \\oplus P\\,[c_{31} \\oplus b], \\qquad
          P = \\mathtt{0x04C11DB7},\\ c_0 = \\mathtt{0xFFFFFFFF},

with no final XOR: CRC-32/MPEG-2 over each word's bytes in big-endian order. That is the
bit-reflection of zlib's (reflected) CRC-32 run over bit-reflected bytes with zlib's
pre- and post-inversion undone, which is how :func:`crc32_words` computes it, in C.
``tests/test_unitree_peer.py`` checks it against Unitree's own code.
"""

from __future__ import annotations

import zlib

import numpy as np

_MOTOR_CMD = np.dtype([("mode", "u1"), ("_pad", "V3"), ("q", "<f4"), ("dq", "<f4"),
                       ("tau", "<f4"), ("kp", "<f4"), ("kd", "<f4"), ("reserve", "<u4")])
LOW_CMD_LAYOUT = np.dtype([("mode_pr", "u1"), ("mode_machine", "u1"), ("_pad", "V2"),
                           ("motor_cmd", _MOTOR_CMD, (35,)), ("reserve", "<u4", (4,)),
                           ("crc", "<u4")])
"""``unitree_hg::LowCmd_`` as the C struct (Unitree's ``'<2B2x' + 'B3x5fI' * 35 + '5I'``)."""

_MOTOR_STATE = np.dtype([("mode", "u1"), ("_pad", "V3"), ("q", "<f4"), ("dq", "<f4"),
                         ("ddq", "<f4"), ("tau_est", "<f4"), ("temperature", "<i2", (2,)),
                         ("vol", "<f4"), ("sensor", "<u4", (2,)), ("motorstate", "<u4"),
                         ("reserve", "<u4", (4,))])
_IMU_STATE = np.dtype([("quaternion", "<f4", (4,)), ("gyroscope", "<f4", (3,)),
                       ("accelerometer", "<f4", (3,)), ("rpy", "<f4", (3,)),
                       ("temperature", "<i2"), ("_pad", "V2")])
LOW_STATE_LAYOUT = np.dtype([("version", "<u4", (2,)), ("mode_pr", "u1"),
                             ("mode_machine", "u1"), ("_pad", "V2"), ("tick", "<u4"),
                             ("imu_state", _IMU_STATE), ("motor_state", _MOTOR_STATE, (35,)),
                             ("wireless_remote", "u1", (40,)), ("reserve", "<u4", (4,)),
                             ("crc", "<u4")])
"""``unitree_hg::LowState_`` as the C struct (Unitree's ``'<2I2B2xI' + '13fh2x' +
'B3x4f2hf7I' * 35 + '40B5I'``)."""

_REFLECT_BYTE = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def _reflect32(x: int) -> int:
    return int(f"{x:032b}"[::-1], 2)


def crc32_words(words: np.ndarray) -> int:
    """CRC-32/MPEG-2 of 32-bit words, each fed most significant bit first (module doc)."""
    stream = np.asarray(words, dtype="<u4").astype(">u4").tobytes().translate(_REFLECT_BYTE)
    return _reflect32(zlib.crc32(stream, 0) ^ 0xFFFFFFFF)


def _struct_crc(record: np.ndarray) -> int:
    return crc32_words(np.frombuffer(record.tobytes(), "<u4")[:-1])


def pack_low_cmd(cmd) -> np.ndarray:
    """A :class:`~humi.deploy.unitree.messages.LowCmd` as its C struct (one record)."""
    r = np.zeros((), LOW_CMD_LAYOUT)
    r["mode_pr"], r["mode_machine"] = cmd.mode_pr, cmd.mode_machine
    m = r["motor_cmd"]
    for i, c in enumerate(cmd.motor_cmd):
        m[i] = (c.mode, b"\0\0\0", c.q, c.dq, c.tau, c.kp, c.kd, c.reserve)
    r["reserve"], r["crc"] = cmd.reserve, cmd.crc
    return r


def pack_low_state(state) -> np.ndarray:
    """A :class:`~humi.deploy.unitree.messages.LowState` as its C struct (one record)."""
    r = np.zeros((), LOW_STATE_LAYOUT)
    r["version"], r["mode_pr"], r["mode_machine"] = state.version, state.mode_pr, \
        state.mode_machine
    r["tick"] = state.tick
    imu = state.imu_state
    r["imu_state"] = (imu.quaternion, imu.gyroscope, imu.accelerometer, imu.rpy,
                      imu.temperature, b"\0\0")
    m = r["motor_state"]
    for i, s in enumerate(state.motor_state):
        m[i] = (s.mode, b"\0\0\0", s.q, s.dq, s.ddq, s.tau_est, s.temperature, s.vol,
                s.sensor, s.motorstate, s.reserve)
    remote = state.wireless_remote  # a received uint8 array arrives as bytes
    r["wireless_remote"] = (np.frombuffer(remote, "u1") if isinstance(remote, bytes | bytearray)
                            else remote)
    r["reserve"], r["crc"] = state.reserve, state.crc
    return r


def low_cmd_crc(cmd) -> int:
    """The ``crc`` a :class:`~humi.deploy.unitree.messages.LowCmd` must carry."""
    return _struct_crc(pack_low_cmd(cmd))


def low_state_crc(state) -> int:
    """The ``crc`` of a :class:`~humi.deploy.unitree.messages.LowState`."""
    return _struct_crc(pack_low_state(state))
