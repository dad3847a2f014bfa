"""The G1's DDS messages, as Unitree's IDL defines them (``unitree_hg``, ``unitree_go``,
``unitree_api``), on cyclonedds.

DDS matches a reader to a writer by topic name and type: the type name
(``unitree_hg.msg.dds_.LowCmd_``) and the members' names, types and order, which is what this
module declares. Nothing else of Unitree's SDK is needed to talk to the robot, and PyPI's
``unitree-sdk2`` 1.0.1 does not import (it lacks most of its subpackages and pins a
cyclonedds without a Python 3.12 wheel). The declarations follow the IDL of Unitree's
``unitree_sdk2_python`` (``unitree_sdk2py/idl``); ``tests/test_unitree_peer.py`` checks the
serialised bytes against theirs, both ways over DDS.

Topics (Unitree's names): ``rt/lowcmd`` (:class:`LowCmd`), ``rt/lowstate``
(:class:`LowState`), ``rt/sportmodestate`` (:class:`SportModeState`, published by Unitree's
MuJoCo simulator with the pelvis IMU's position and velocity), and the request/response pair
``rt/api/<service>/request|response`` of Unitree's RPC (:class:`Request`, :class:`Response`).

Class names drop the IDL's trailing underscore; the ``typename`` keeps it. (No
``from __future__ import annotations`` here: cyclonedds reads the annotations as objects.)
"""


from dataclasses import dataclass, field

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types

MOTOR_SLOTS = 35
"""Motor entries in a ``unitree_hg`` message (the G1 29-DoF uses the first 29)."""
G1_MOTORS = 29
MODE_MACHINE_G1_29DOF = 5
"""``mode_machine`` of the G1 29-DoF, as Unitree's own deploy code sets and checks it
(``unitree_rl_mjlab/deploy/robots/g1/main.cpp``)."""
MODE_MACHINE_UNITREE_MUJOCO = 0
"""What Unitree's MuJoCo simulator reports: it never sets ``mode_machine``."""
MODE_PR = 0
"""``mode_pr`` 0: the ankles and waist commanded as pitch/roll joints (the MJCF's), not as the
parallel A/B motors."""
MOTOR_ENABLE = 1
"""A motor's ``mode`` 1: enabled (PD on ``q``, ``dq`` plus ``tau``); 0 lets it go limp."""


# --------------------------------------------------------------------------- unitree_hg


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorCmd(idl.IdlStruct, typename="unitree_hg.msg.dds_.MotorCmd_"):
    mode: types.uint8 = 0
    q: types.float32 = 0.0
    dq: types.float32 = 0.0
    tau: types.float32 = 0.0
    kp: types.float32 = 0.0
    kd: types.float32 = 0.0
    reserve: types.uint32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowCmd(idl.IdlStruct, typename="unitree_hg.msg.dds_.LowCmd_"):
    mode_pr: types.uint8 = 0
    mode_machine: types.uint8 = 0
    motor_cmd: types.array[MotorCmd, MOTOR_SLOTS] = field(
        default_factory=lambda: [MotorCmd() for _ in range(MOTOR_SLOTS)])
    reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)
    crc: types.uint32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IMUState(idl.IdlStruct, typename="unitree_hg.msg.dds_.IMUState_"):
    quaternion: types.array[types.float32, 4] = field(default_factory=lambda: [0.0] * 4)
    """w, x, y, z."""
    gyroscope: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    """rad/s, in the IMU's frame."""
    accelerometer: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    rpy: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    temperature: types.int16 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorState(idl.IdlStruct, typename="unitree_hg.msg.dds_.MotorState_"):
    mode: types.uint8 = 0
    q: types.float32 = 0.0
    dq: types.float32 = 0.0
    ddq: types.float32 = 0.0
    tau_est: types.float32 = 0.0
    temperature: types.array[types.int16, 2] = field(default_factory=lambda: [0] * 2)
    vol: types.float32 = 0.0
    sensor: types.array[types.uint32, 2] = field(default_factory=lambda: [0] * 2)
    motorstate: types.uint32 = 0
    reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowState(idl.IdlStruct, typename="unitree_hg.msg.dds_.LowState_"):
    version: types.array[types.uint32, 2] = field(default_factory=lambda: [0] * 2)
    mode_pr: types.uint8 = 0
    mode_machine: types.uint8 = 0
    tick: types.uint32 = 0
    imu_state: IMUState = field(default_factory=IMUState)
    motor_state: types.array[MotorState, MOTOR_SLOTS] = field(
        default_factory=lambda: [MotorState() for _ in range(MOTOR_SLOTS)])
    wireless_remote: types.array[types.uint8, 40] = field(default_factory=lambda: [0] * 40)
    reserve: types.array[types.uint32, 4] = field(default_factory=lambda: [0] * 4)
    crc: types.uint32 = 0


# --------------------------------------------------------------------------- unitree_go


@dataclass
@annotate.final
@annotate.autoid("sequential")
class TimeSpec(idl.IdlStruct, typename="unitree_go.msg.dds_.TimeSpec_"):
    sec: types.int32 = 0
    nanosec: types.uint32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class GoIMUState(idl.IdlStruct, typename="unitree_go.msg.dds_.IMUState_"):
    quaternion: types.array[types.float32, 4] = field(default_factory=lambda: [0.0] * 4)
    gyroscope: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    accelerometer: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    rpy: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    temperature: types.uint8 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PathPoint(idl.IdlStruct, typename="unitree_go.msg.dds_.PathPoint_"):
    t_from_start: types.float32 = 0.0
    x: types.float32 = 0.0
    y: types.float32 = 0.0
    yaw: types.float32 = 0.0
    vx: types.float32 = 0.0
    vy: types.float32 = 0.0
    vyaw: types.float32 = 0.0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class SportModeState(idl.IdlStruct, typename="unitree_go.msg.dds_.SportModeState_"):
    stamp: TimeSpec = field(default_factory=TimeSpec)
    error_code: types.uint32 = 0
    imu_state: GoIMUState = field(default_factory=GoIMUState)
    mode: types.uint8 = 0
    progress: types.float32 = 0.0
    gait_type: types.uint8 = 0
    foot_raise_height: types.float32 = 0.0
    position: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    """World position, m (Unitree's simulator: the pelvis IMU site's)."""
    body_height: types.float32 = 0.0
    velocity: types.array[types.float32, 3] = field(default_factory=lambda: [0.0] * 3)
    yaw_speed: types.float32 = 0.0
    range_obstacle: types.array[types.float32, 4] = field(default_factory=lambda: [0.0] * 4)
    foot_force: types.array[types.int16, 4] = field(default_factory=lambda: [0] * 4)
    foot_position_body: types.array[types.float32, 12] = field(default_factory=lambda: [0.0] * 12)
    foot_speed_body: types.array[types.float32, 12] = field(default_factory=lambda: [0.0] * 12)
    path_point: types.array[PathPoint, 10] = field(
        default_factory=lambda: [PathPoint() for _ in range(10)])


# --------------------------------------------------------------------------- unitree_api


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestIdentity(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestIdentity_"):
    id: types.int64 = 0
    api_id: types.int64 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestLease(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestLease_"):
    id: types.int64 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestPolicy(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestPolicy_"):
    priority: types.int32 = 0
    noreply: bool = False


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RequestHeader(idl.IdlStruct, typename="unitree_api.msg.dds_.RequestHeader_"):
    identity: RequestIdentity = field(default_factory=RequestIdentity)
    lease: RequestLease = field(default_factory=RequestLease)
    policy: RequestPolicy = field(default_factory=RequestPolicy)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Request(idl.IdlStruct, typename="unitree_api.msg.dds_.Request_"):
    header: RequestHeader = field(default_factory=RequestHeader)
    parameter: str = ""
    binary: types.sequence[types.uint8] = field(default_factory=list)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class ResponseStatus(idl.IdlStruct, typename="unitree_api.msg.dds_.ResponseStatus_"):
    code: types.int32 = 0


@dataclass
@annotate.final
@annotate.autoid("sequential")
class ResponseHeader(idl.IdlStruct, typename="unitree_api.msg.dds_.ResponseHeader_"):
    identity: RequestIdentity = field(default_factory=RequestIdentity)
    status: ResponseStatus = field(default_factory=ResponseStatus)


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Response(idl.IdlStruct, typename="unitree_api.msg.dds_.Response_"):
    header: ResponseHeader = field(default_factory=ResponseHeader)
    data: str = ""
    binary: types.sequence[types.uint8] = field(default_factory=list)
