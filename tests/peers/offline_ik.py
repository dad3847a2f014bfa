"""Runs the public HuMI pipeline's own offline IK (``src/scripts/offline_ik.py``: its ``main``
with the ``default`` task config, one process) on a folder of their recordings. Prints
``RESULT {"out": folder}``.

    python offline_ik.py OPENHLM_ROOT INPUT_DIR OUTPUT_DIR
"""

import json
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import boundary

root, input_dir, output_dir = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
boundary.add_their_paths(root)

import offline_ik  # noqa: E402

config = replace(offline_ik.default_configs["proposal"][1], input_dir=input_dir,
                 output_dir=output_dir, max_workers=-1)
offline_ik.main(replace(config, ik=offline_ik.IKConfig()))
print("RESULT", json.dumps({"out": str(output_dir)}), flush=True)
