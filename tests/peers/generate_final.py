"""Runs the public HuMI pipeline's own ``generate_final.py`` (its ``main``, the default
settings: stride 2, root gripper 2, hand threshold 0.7, delay 0.2 s) on an input folder with
``dataset_plan.pkl`` and ``demos/gripper_calibration_*/gripper_range.json``, one worker.
Prints ``RESULT {"out": final_data folder}``.

    python generate_final.py OPENHLM_ROOT INPUT_DIR
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import boundary

root, input_dir = Path(sys.argv[1]), Path(sys.argv[2])
boundary.add_their_paths(root)
sys.path.insert(0, str(root / "src" / "HuMI4OpenHLM" / "src" / "scripts" / "processing_pipeline"))

import generate_final  # noqa: E402

generate_final.main(input_dir, max_workers=1, show_episode_progress=False)
print("RESULT", json.dumps({"out": str(input_dir / "final_data")}), flush=True)
