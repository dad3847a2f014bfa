"""Unitree's velocity policy driven by humi (humi.deploy.unitree.velocity_policy) at its 50 Hz,
in Unitree's MuJoCo simulator through humi's unitree backend (tests/test_unitree_peer.py):

    python humi_velocity_policy.py POLICY_FOLDER STAND_S WALK_S SPEED

First, as Unitree's own deploy code does (its FixStand state), 1 s of PD from where the
joints are to the policy's default pose, while the G1 hangs from the band; the policy is run
once on zeros (onnxruntime's first run is slow). Then {"ready": true}, and at once the
policy: a zero command for STAND_S seconds, then SPEED m/s forward for WALK_S seconds; prints
{"walking": true} when the command changes and a summary JSON line at the end.
"""

import json
import os
import sys
import time

import numpy as np

from humi.deploy.unitree.backend import UnitreeBackend
from humi.deploy.unitree.velocity_policy import VelocityPolicy, VelocityPolicyFile

folder, stand_s, walk_s, speed = sys.argv[1], *map(float, sys.argv[2:5])
spec = VelocityPolicyFile.load(folder)
policy = VelocityPolicy(spec)
backend = UnitreeBackend([str(i) for i in range(29)], "lo", simulator=True)
policy.session.run(None, {policy.input: np.zeros((1, 96), np.float32)})
q0 = backend.read(0.0).joint_pos
for k in range(50):  # FixStand: 1 s to the default pose
    f = (k + 1) / 50
    backend.send((1 - f) * q0 + f * spec.default_joint_pos, spec.stiffness, spec.damping)
    time.sleep(spec.step_dt)
print(json.dumps({"ready": True}), flush=True)
start = next_tick = time.monotonic()
walking, faults = False, 0
while (t := time.monotonic() - start) < stand_s + walk_s:
    if t >= stand_s and not walking:
        walking = True
        print(json.dumps({"walking": True}), flush=True)
    state = backend.read(t)
    faults += state.fault is not None
    command = np.array([speed if walking else 0.0, 0.0, 0.0])
    backend.send(policy.step(state, command), spec.stiffness, spec.damping)
    next_tick += spec.step_dt
    time.sleep(max(0.0, next_tick - time.monotonic()))
backend.close()
print(json.dumps({"faults": faults, **backend.link_stats()}), flush=True)
os._exit(0)
