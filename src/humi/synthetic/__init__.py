"""Synthetic recordings made as the hardware makes them, for ``humi make-sample``, ``humi
demo``, the benches and the tests: finger-tag videos (:mod:`.render`), GoPro files with GPMF
telemetry and timecode tracks (:mod:`.gpmf_writer`, :mod:`.mp4_track`), tracker streams
(:mod:`.tracker_simulation`) and whole sessions on the hardware's clocks
(:mod:`.sample_session`). Nothing in :mod:`humi.process` imports it: processing reads what
these write as it reads a real card.
"""
