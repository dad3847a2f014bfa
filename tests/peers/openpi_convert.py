"""Runs the public HuMI pipeline's own openpi conversion,
``openpi4OpenHLM/examples/unitree_g1/convert_g1_data_to_lerobot_multi.py`` (its ``main``, the
default settings: 30 fps, 224 x 224 images), on ``PARENT_DIR/FOLDER`` (a ``final_data``
folder), into ``$HF_LEROBOT_HOME/REPO_NAME`` with ``HF_LEROBOT_HOME`` = ``HOME``. Prints
``RESULT {"root": the dataset's folder}``.

    python openpi_convert.py OPENHLM_ROOT PARENT_DIR FOLDER REPO_NAME HOME

The one thing replaced is an import path. Their converter imports
``lerobot.common.datasets.lerobot_dataset`` (``LeRobotDataset``, ``HF_LEROBOT_HOME``): the
layout of lerobot's source at the commit openpi pins, which no lerobot release on PyPI has.
Their virtualenv has the released lerobot, where the same class is
``lerobot.datasets.lerobot_dataset.LeRobotDataset`` (the LeRobot v3.0 format humi writes) and
the home ``lerobot.utils.constants.HF_LEROBOT_HOME``; this puts both under the old name.
Everything their code calls (``LeRobotDataset.create``, ``add_frame`` with the task in the
frame, ``save_episode``) is lerobot's own; the writer is finalised when their ``main``
returns and drops it (lerobot's ``__del__``), and explicitly here after a ``gc.collect``.
"""

import gc
import json
import os
import sys
import types
from pathlib import Path

root, parent, folder, repo_name, home = sys.argv[1:6]
os.environ["HF_LEROBOT_HOME"] = home
os.environ["HF_HUB_OFFLINE"] = "1"

import lerobot.datasets.lerobot_dataset as released  # noqa: E402
from lerobot.utils.constants import HF_LEROBOT_HOME  # noqa: E402

old = types.ModuleType("lerobot.common.datasets.lerobot_dataset")
old.LeRobotDataset, old.HF_LEROBOT_HOME = released.LeRobotDataset, HF_LEROBOT_HOME
sys.modules["lerobot.common"] = types.ModuleType("lerobot.common")
sys.modules["lerobot.common.datasets"] = types.ModuleType("lerobot.common.datasets")
sys.modules["lerobot.common.datasets.lerobot_dataset"] = old

sys.path.insert(0, str(Path(root) / "src" / "openpi4OpenHLM" / "examples" / "unitree_g1"))
import convert_g1_data_to_lerobot_multi as convert  # noqa: E402

convert.main(parent, [folder], repo_name=repo_name)
gc.collect()
print("RESULT", json.dumps({"root": str(Path(home) / repo_name)}), flush=True)
