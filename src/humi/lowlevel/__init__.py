"""The low-level whole-body controller (issue 7, in progress): reward terms, schedules,
variable-speed reference playback and domain randomisation, as tested building blocks of the
``Humi-Tracking-G1`` mjlab task (not registered yet)."""
