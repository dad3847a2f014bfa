"""Runs the public HuMI pipeline's own Windows recorder (``record_pose.py``: its ``main``, the
``RawPoseRecorder`` loop at 120 Hz, its ``RpcServer``) on Linux, with only the hardware
boundary replaced (``boundary.py``): SteamVR reports, for each tracker serial of their
``tracker_config.json``, the raw pose that their own transform turns into the role pose given
in ROLES.json (with a slow sway, so that the poses move). Runs until interrupted.

    python recorder.py OPENHLM_ROOT BIND OUT_DIR ROLES.json
"""

import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import boundary

root, bind, out_dir, roles_file = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), Path(
    sys.argv[4])
boundary.add_their_paths(root)
config_path = (root / "src" / "HuMI4OpenHLM" / "packages" / "htc_interface" / "src"
               / "tracker_config.json")
role_of = {serial: role for role, serial in json.loads(config_path.read_text()).items()}
role_poses = json.loads(roles_file.read_text())


def raw_poses(t: float) -> dict:
    """What SteamVR reports at ``t``: inv(A) · role pose · inv(B), their own A and B."""
    from htc.pose_common import _ROLE_TO_TX_TRACKER, _TX_OROBOT_OTRACKER
    from scipy.spatial.transform import Rotation

    sway = 0.02 * math.sin(2 * math.pi * 0.5 * t)
    out = {}
    for serial, role in role_of.items():
        pos, quat = role_poses[role]
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_quat(quat, scalar_first=True).as_matrix()
        pose[:3, 3] = np.asarray(pos) + np.array([sway, 0.0, 0.0])
        raw = np.linalg.inv(_TX_OROBOT_OTRACKER) @ pose @ np.linalg.inv(
            _ROLE_TO_TX_TRACKER[role])
        out[serial] = raw[:3, :4].tolist()
    return out


boundary.install(raw_poses)

from htc_scripts.record_pose import RecorderConfig, RecorderRPCConfig, main  # noqa: E402

print("RESULT", json.dumps({"serving": bind}), flush=True)
main(RecorderConfig(frequency=120.0, config_path=config_path, output_dir=out_dir),
     RecorderRPCConfig(serve=True, bind=bind))
