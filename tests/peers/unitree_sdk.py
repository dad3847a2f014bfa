"""A G1 stand-in made of Unitree's own SDK (unitree_sdk2py, from ../shared/peers/unitree on
PYTHONPATH; run in .venv-unitree): their LowState_ publisher with their CRC, their
motion-switcher RPC server, and their LowCmd_ subscriber checking each command's CRC with
their CRC().

    python unitree_sdk.py DOMAIN SECONDS OUT.json [normal|nan|stop|machine|silent]

Publishes rt/lowstate at 500 Hz: mode_machine 5 (3 with ``machine``), motor i at
q = 0.01 i, dq = -0.001 i, the IMU quaternion (w, x, y, z) QUAT and gyroscope GYRO below.
``nan``: motor 3's q is NaN from 0.5 s after the first command on; ``stop``: nothing is
published from then on;
``silent``: no motion-switcher server. The server answers check mode with {"name": "ai"}
until a release mode, then {"name": ""}. Writes what it received to OUT.json.
"""

import json
import math
import sys
import threading
import time

from unitree_sdk2py.core.channel import (
    ChannelFactoryInitialize,
    ChannelPublisher,
    ChannelSubscriber,
)
from unitree_sdk2py.idl.default import unitree_hg_msg_dds__LowState_
from unitree_sdk2py.idl.unitree_hg.msg.dds_ import LowCmd_, LowState_
from unitree_sdk2py.rpc.server import Server
from unitree_sdk2py.utils.crc import CRC

QUAT = [0.9950, 0.0100, -0.0500, 0.0860]
GYRO = [0.125, -0.25, 0.5]

domain, seconds, out = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
case = sys.argv[4] if len(sys.argv) > 4 else "normal"
ChannelFactoryInitialize(domain, "lo")
crc = CRC()
record = {"received": 0, "crc_ok": 0, "first": None, "last": None, "release_calls": 0,
          "check_calls": 0}
lock = threading.Lock()


def motors(cmd):
    return [{k: getattr(m, k) for k in ("mode", "q", "dq", "tau", "kp", "kd")}
            for m in cmd.motor_cmd]


def on_cmd(cmd):
    fields = {"mode_pr": cmd.mode_pr, "mode_machine": cmd.mode_machine,
              "motors": motors(cmd), "crc": cmd.crc}
    with lock:
        record["first_at"] = record.get("first_at") or time.monotonic()
        record["received"] += 1
        record["crc_ok"] += int(crc.Crc(cmd) == cmd.crc)
        record["first"] = record["first"] or fields
        record["last"] = fields


class MotionSwitcherServer(Server):
    def __init__(self):
        super().__init__("motion_switcher")
        self.mode = "ai"

    def Init(self):  # noqa: N802 (their naming)
        self._SetApiVersion("1.0.0.1")
        self._RegistHandler(1001, self.check, False)
        self._RegistHandler(1003, self.release, False)

    def check(self, parameter):
        record["check_calls"] += 1
        return 0, json.dumps({"name": self.mode})

    def release(self, parameter):
        record["release_calls"] += 1
        self.mode = ""
        return 0, ""


if case != "silent":
    server = MotionSwitcherServer()
    server.Init()
    server.Start(False)
sub = ChannelSubscriber("rt/lowcmd", LowCmd_)
sub.Init(on_cmd, 10)
pub = ChannelPublisher("rt/lowstate", LowState_)
pub.Init()
state = unitree_hg_msg_dds__LowState_()
state.mode_machine = 3 if case == "machine" else 5
for i in range(35):
    state.motor_state[i].q, state.motor_state[i].dq = 0.01 * i, -0.001 * i
state.imu_state.quaternion, state.imu_state.gyroscope = QUAT, GYRO
print(json.dumps({"ready": True}), flush=True)
start = time.monotonic()
while time.monotonic() - start < seconds:
    bad = record.get("first_at") is not None and time.monotonic() > record["first_at"] + 0.5
    if bad and case == "stop":
        time.sleep(0.002)
        continue
    if bad and case == "nan":
        state.motor_state[3].q = math.nan
    state.tick += 1
    state.crc = crc.Crc(state)
    pub.Write(state)
    time.sleep(0.002)
with lock, open(out, "w") as f:
    json.dump(record, f)
