"""Processing: GoPro telemetry and video-to-tracker sync (gripper width, episodes to come)."""
