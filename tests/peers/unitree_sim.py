"""Runs Unitree's MuJoCo simulator (unitree_mujoco/simulate_python) headless, as their README
tells: their ``unitree_mujoco.py`` and bridge unchanged, their ``config.py`` read and then
set for the G1 (``ROBOT``, ``ROBOT_SCENE``, ``USE_JOYSTICK`` 0, the elastic band on, the DDS
domain and interface kept), run with runpy, its threads joined at the end (Python 3.12 ends
the interpreter otherwise).

Run in .venv-unitree under xvfb-run, with their SDK on PYTHONPATH:
    python unitree_sim.py SIMULATE_PYTHON_DIR
Then on stdin, one word a line; each answer is one JSON line on stdout:
    state    -> {"t": sim time, "pelvis": [x, y, z], "qpos": [29 joint angles]}
    release  -> the elastic band lets go (a gantry lowered); {"released": sim time}
    quit     -> ends the simulator
"""

import json
import runpy
import sys
import threading
import types
from pathlib import Path

sim_dir = Path(sys.argv[1]).resolve()
their = runpy.run_path(str(sim_dir / "config.py"))
config = types.ModuleType("config")
config.__dict__.update({k: v for k, v in their.items() if k.isupper()})
config.ROBOT = "g1"
config.ROBOT_SCENE = "../unitree_robots/g1/scene_29dof.xml"
config.USE_JOYSTICK = 0
config.ENABLE_ELASTIC_BAND = True
config.PRINT_SCENE_INFORMATION = False
sys.modules["config"] = config
sys.path.insert(0, str(sim_dir))
import os  # noqa: E402

os.chdir(sim_dir)
g = runpy.run_path(str(sim_dir / "unitree_mujoco.py"), run_name="__main__")
g["elastic_band"].length = 0.6  # the README: the pelvis hangs at 0.79 m, feet on the floor
print(json.dumps({"ready": True}), flush=True)

data, lock = g["mj_data"], g["locker"]
for line in sys.stdin:
    word = line.strip()
    if word == "state":
        with lock:
            answer = {"t": float(data.time), "pelvis": data.qpos[:3].tolist(),
                      "qpos": data.qpos[7:36].tolist()}
    elif word == "release":
        g["elastic_band"].enable = False
        answer = {"released": float(data.time)}
    elif word == "quit":
        break
    else:
        answer = {"error": f"unknown word {word!r}"}
    print(json.dumps(answer), flush=True)
g["viewer"].close()
for t in threading.enumerate():
    if t is not threading.current_thread() and not t.daemon:
        t.join(timeout=2.0)
os._exit(0)
