"""humi: the Humanoid Manipulation Interface for the Unitree G1.

Capture (trackers, IK preview, recorder) -> process (sync, gripper width, batch IK,
datasets) -> learn (low-level RL tracker, high-level diffusion policy) -> deploy.
"""

__version__ = "0.1.0"
