"""``humi make-sample``'s configuration: every default written once, here; the command's
options are generated from these fields (:mod:`humi.cli.config_arguments`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from humi.parsers import positive_int


@dataclass
class SampleConfig:
    """``humi make-sample``'s recipe
    (:func:`humi.synthetic.sample_session.build_sample_session`)."""

    episodes: int = field(default=3, metadata={"parse": positive_int})
    """Episodes: passes of the clip, each filmed by both grippers' cameras."""
    pause: float = 1.5
    """Seconds of standing still after each pass."""
    lead: float = 1.2
    """The cameras start this long before a pass..."""
    tail: float = 0.6
    """...and stop this long after it."""
    mark_inset: float = 0.2
    """The episode marks sit this far inside the pass."""
    fps: float = 30.0
    resolution: tuple[int, int] = (672, 504)
    gyro_rate: float = 200.0
    tracker_rate: float = 90.0
    wobble_deg: float = 30.0
    crf: int = 30
    """x264 quality of the videos (the bundled sample must stay small)."""
    bitrate: float | None = None
    """Mbit/s: encode at this average rate instead of ``crf`` (a GoPro's 2.7K60: 60)."""
    seed: int = 0
    """Seed of every random draw (noise, wobble, the rendered pictures)."""
    clock_start: float = 1_797_240_612.25
    """Unix time of the first tracker sample (2026-12-14 09:30:12 UTC)."""
    recording_lead: float = 6.0
    """The tracker recording runs this long before the first clip..."""
    recording_tail: float = 4.0
    """...and this long after the last one."""
    chapter_episode: int = 2
    """The recording of this episode is cut into two chapter files (0: none)."""
    camera_utc_offset_hours: float = 1.0
    """The cameras' local clocks are UTC plus this."""
    prompt: str = "walk"
    """The episodes' prompt, numbered: ``walk 1``, ``walk 2``, ..."""
    closed_separation: float = 0.03
    """Finger-tag centre separation (m) with the gripper closed."""
    texture_noise: float = 12.0
    """Background grain of the rendered pictures (grey levels; see render_gripper_video)."""
