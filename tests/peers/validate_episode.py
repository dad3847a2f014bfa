"""Their recorder's own continuity check (``RawPoseRecorder._validate_episode``, 0.1 s and
0.1 m as their ``stop_recording`` calls it) on frames from a JSON file (the first N with a
third argument). Prints ``RESULT {"error": text or null}``.

    python validate_episode.py OPENHLM_ROOT FRAMES.json [N]
"""

import io
import json
import sys
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).parent))
import boundary

boundary.add_their_paths(Path(sys.argv[1]))
boundary.install()

from htc.pose_common import DEFAULT_ROLES  # noqa: E402
from htc_scripts.record_pose import RawPoseRecorder  # noqa: E402
from rich.console import Console  # noqa: E402

frames = json.loads(Path(sys.argv[2]).read_text())
if len(sys.argv) > 3:
    frames = frames[: int(sys.argv[3])]
recorder = SimpleNamespace(_episode_frames=frames, _roles_to_record=DEFAULT_ROLES,
                           _console=Console(file=io.StringIO()))
error = RawPoseRecorder._validate_episode(recorder, time_jump_threshold=0.1,
                                          position_jump_threshold=0.1)
print("RESULT", json.dumps({"error": error}), flush=True)
