"""humi's side of the DDS link, run from humi's robot install (.venv-robot: no torch, mjlab or
rsl-rl) against Unitree's code (tests/test_unitree_peer.py):

    python humi_g1_link.py DOMAIN SECONDS OUT.json [--simulator] [--joint INDEX DELTA]

Reads rt/lowstate through humi's UnitreeBackend at 50 Hz for SECONDS and sends, each tick,
motor i to q = 0.1 i with kp = 40 + i, kd = 1 + 0.1 i; with --joint, the posture it first
read with motor INDEX moved by DELTA rad (kp 60, kd 2 everywhere). An error is one line on stderr
and exit status 2, as humi's CLI does.
"""

import json
import os
import sys
import time

import numpy as np

from humi.deploy.unitree.backend import UnitreeBackend
from humi.errors import HumiError

NAMES = [f"joint_{i}" for i in range(29)]
args = sys.argv[1:]
domain, seconds, out = int(args[0]), float(args[1]), args[2]
simulator = "--simulator" in args
joint = None
if "--joint" in args:
    k = args.index("--joint")
    joint, delta = int(args[k + 1]), float(args[k + 2])


def pose():
    return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])


try:
    backend = UnitreeBackend(list(NAMES), "lo", pose_source=None if simulator else pose,
                             simulator=simulator, domain_id=domain)
except HumiError as exc:
    print(f"humi: error: {exc}", file=sys.stderr, flush=True)
    os._exit(2)  # DDS's threads would keep the interpreter
first = backend.read(0.0)
record = {"first": {"q": first.joint_pos.tolist(), "dq": first.joint_vel.tolist(),
                    "gyro": first.imu_ang_vel.tolist(), "quat": first.base_quat.tolist(),
                    "pos": first.base_pos.tolist(), "fault": first.fault,
                    "imu_quat": backend.imu_quat().tolist()},
          "faults": []}
i = np.arange(29)
if joint is None:
    targets, kp, kd = 0.1 * i, 40.0 + i, 1.0 + 0.1 * i
else:
    targets = first.joint_pos.copy()
    targets[joint] += delta
    kp, kd = np.full(29, 60.0), np.full(29, 2.0)
start = time.monotonic()
next_tick = start
while (now := time.monotonic()) - start < seconds:
    state = backend.read(now - start)
    if state.fault is not None:
        record["faults"].append([round(now - start, 3), state.fault])
    backend.send(targets, kp, kd)
    next_tick += 0.02
    time.sleep(max(0.0, next_tick - time.monotonic()))
backend.close()
record.update(backend.link_stats())
with open(out, "w") as f:
    json.dump(record, f)
os._exit(0)
