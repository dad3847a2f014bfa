"""``humi session add-videos``: a GoPro card's files into a session, as recordings.

For each MP4 under the given folders (a card's ``DCIM/100GOPRO``, or a copy of it):

1. **Name and serial**: GoPro's chapter naming (:func:`~humi.process.gopro_metadata.
   parse_chapter_name`) groups the chapter files of one recording; the camera serial
   (``CASN``) keeps two cards' ``GX010001.MP4`` apart. A file with another name is a
   recording of its own.
2. **Chapters** are checked to run 1, 2, 3, ... without a gap, and joined on one clock
   later (:func:`~humi.process.telemetry.join_chapters`).
3. **Span**: a recording whose start prior (GPS or the camera clock, see
   :mod:`~humi.process.clock_prior`) cannot overlap the session's tracker recording is
   skipped (another day's clip), with the reason kept in ``session.json``
   (``skipped_videos``) and the processing report.
4. **Role**: from the finger tags its first chapter sees
   (:func:`~humi.process.gripper_identity.identify_gripper` under the session's gripper
   layout), unless ``role`` is given.
5. The files are hard-linked into ``SESSION/videos/<serial>/`` (copied where a link is not
   possible), and the recording is listed in ``session.json``.

Nothing already in the session is replaced; a recording added twice is skipped.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from humi.capture.session import Session, VideoRecording, write_session_meta
from humi.errors import ConfigError, HumiError, InputError
from humi.process.gripper_layout import GRIPPER_ROLES, GripperLayout

VIDEO_SUFFIXES = (".mp4",)


@dataclass
class AddVideosConfig:
    role: str | None = None
    """Every recording rides on this gripper (one card = one camera); None: from the tags."""
    camera_utc_offset: str | None = None
    """The cameras' UTC offset (``±HH:MM`` or an IANA zone), for their clock prior."""
    gripper_layout: str | None = None
    """Preset to store in the session (``umi``, ``humi-openhlm``); None: the session's own,
    else ``umi``."""
    identify_seconds: float = 10.0
    """Seconds of the first chapter searched for finger tags."""
    copy: bool = False
    """Copy the files even where a hard link is possible."""


@dataclass
class AddVideosResult:
    added: list[VideoRecording] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    """``{"file", "reason"}`` per file or recording not added."""


@dataclass
class _Found:
    path: Path
    camera: str | None
    recording: str
    chapter: int


def _scan(folders: list[Path], result: AddVideosResult) -> list[_Found]:
    from humi.process.gopro_metadata import parse_chapter_name, read_gopro_metadata

    found = []
    for folder in folders:
        if not folder.is_dir():
            raise InputError(f"{folder}: not a folder (give the card's folder of MP4s)")
        files = sorted(p for p in folder.rglob("*") if p.is_file()
                       and p.suffix.lower() in VIDEO_SUFFIXES and not p.name.startswith("."))
        if not files:
            result.skipped.append({"file": str(folder), "reason": "no MP4 files in it"})
        for path in files:
            try:
                meta = read_gopro_metadata(path)
            except HumiError as exc:
                result.skipped.append({"file": str(path), "reason": str(exc)})
                continue
            name = parse_chapter_name(path.name)
            camera = meta.serial or None
            if name is None:
                found.append(_Found(path, camera, path.stem, 1))
            else:
                found.append(_Found(path, camera, f"{name.family}{name.recording}",
                                    name.chapter))
    return found


def _group(found: list[_Found], result: AddVideosResult) -> list[list[_Found]]:
    """Recordings (chapter lists); a recording with a missing chapter is skipped."""
    groups: dict[tuple, list[_Found]] = {}
    for f in found:
        key = (f.camera or str(f.path.parent), f.recording)
        groups.setdefault(key, []).append(f)
    out = []
    for key in sorted(groups):
        chapters = _unique_chapters(groups[key], result)
        numbers = [f.chapter for f in chapters]
        if numbers != list(range(1, len(numbers) + 1)):
            for f in chapters:
                result.skipped.append({"file": str(f.path), "reason": (
                    f"recording {key[1]} has chapters {numbers}, not 1..{len(numbers)}: a "
                    "chapter file is missing, so its clock cannot be joined")})
            continue
        out.append(chapters)
    return out


def _unique_chapters(files: list[_Found], result: AddVideosResult) -> list[_Found]:
    """One file per chapter, in chapter order: the same file reached twice (a folder given
    twice) counts once; another file for a chapter already found (a copy of the same card)
    is skipped, saying so."""
    first: dict[int, _Found] = {}
    for f in sorted(files, key=lambda f: (f.chapter, str(f.path))):
        seen = first.setdefault(f.chapter, f)
        if seen is not f and seen.path.resolve() != f.path.resolve():
            result.skipped.append({"file": str(f.path), "reason": (
                f"chapter {f.chapter} of recording {f.recording} again (also {seen.path}): "
                "the same card given twice? added once")})
    return [first[c] for c in sorted(first)]


def _link_or_copy(source: Path, target: Path, copy: bool) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        if target.stat().st_size == source.stat().st_size:
            return
        raise InputError(f"{target}: exists with other content; not replaced")
    tmp = target.with_name(target.name + ".partial")
    if not copy:
        try:
            os.link(source, tmp)
            tmp.replace(target)
            return
        except OSError:
            pass
    shutil.copy2(source, tmp)
    tmp.replace(target)


def add_videos(session_path: str | Path, folders: list[str | Path],
               config: AddVideosConfig | None = None) -> AddVideosResult:
    """Add the recordings found in ``folders`` to a session (see the module docstring)."""
    config = config or AddVideosConfig()
    if config.role is not None and config.role not in GRIPPER_ROLES:
        raise ConfigError(f"--role {config.role!r}: use one of {list(GRIPPER_ROLES)}")
    session = Session.open(session_path)
    existing = session.recordings
    meta = session.meta
    original = json.loads(json.dumps(meta))
    layout = _chosen_layout(session, config)
    meta["gripper_layout"] = layout.to_dict()
    span = session.tracker_span
    result = AddVideosResult()
    known = {r.name for r in existing}
    present = []  # skipped because the session has them: nothing to keep in session.json
    for chapters in _group(_scan([Path(f) for f in folders], result), result):
        first = chapters[0]
        camera_dir = first.camera or first.path.parent.name
        name = f"{camera_dir}/{first.path.stem}"
        try:
            if name in known:
                present.append(name)
                raise InputError(f"{name} is already in the session")
            _check_clock(chapters, span, config)
            role, source = _role(first, layout, config)
        except HumiError as exc:
            result.skipped.append({"file": ", ".join(f.path.name for f in chapters),
                                   "reason": str(exc)})
            continue
        relative = _place(chapters, session.path, camera_dir, config.copy)
        result.added.append(VideoRecording(name, role, relative, first.camera, source))
        known.add(name)
    if existing and "recordings" not in meta:  # a legacy {file: role} map becomes recordings
        meta.pop("videos", None)
    meta["recordings"] = [r.to_dict() for r in existing + result.added]
    kept = meta.get("skipped_videos", [])
    for skip in result.skipped:
        if skip not in kept and not any(skip["reason"].startswith(n) for n in present):
            kept.append(skip)
    meta["skipped_videos"] = kept
    if meta != original:  # a card already added changes nothing, and nothing is written
        write_session_meta(session.path, meta)
    return result


def _chosen_layout(session: Session, config: AddVideosConfig) -> GripperLayout:
    """The session's gripper layout: --gripper-layout's preset (refused when recordings were
    added under another), else the one recorded, else UMI's."""
    from humi.process.gripper_layout import preset, recorded_layout

    meta = session.meta
    if config.gripper_layout is not None:
        layout = preset(config.gripper_layout)
        if "gripper_layout" in meta and recorded_layout(session) != layout \
                and session.recordings:
            raise InputError(f"{session.path}: its recordings were added under another gripper "
                            "layout; make a new session to change it")
        return layout
    return recorded_layout(session)


def _check_clock(chapters: list, span: tuple[float, float] | None,
                 config: AddVideosConfig) -> None:
    """Read every chapter's telemetry; refuse a recording whose metadata clock puts it
    wholly outside the session's tracker span."""
    from humi.process.clock_prior import video_prior
    from humi.process.telemetry import read_telemetry

    prior, duration = None, 0.0
    for f in chapters:
        tel = read_telemetry(f.path)
        duration += tel.duration or 0.0
        if f is chapters[0]:
            prior = video_prior(f.path, tel.gps_start_utc, config.camera_utc_offset)
    outside = None if span is None or prior is None else prior.outside(duration, span)
    if outside:
        raise InputError(outside)


def _role(first, layout: GripperLayout, config: AddVideosConfig) -> tuple[str, str]:
    """The recording's gripper role and how it was known: --role, else the finger tags of
    the first chapter."""
    from humi.process.gripper_identity import identify_gripper

    if config.role is not None:
        return config.role, "given (--role)"
    try:
        identity = identify_gripper(first.path, layout, seconds=config.identify_seconds)
        reason = identity.reason
    except HumiError as exc:
        identity, reason = None, str(exc)
    if identity is None or identity.role is None:
        raise ConfigError(f"its gripper is unknown: {reason}; pass --role for this card")
    return identity.role, (f"finger tags of gripper {identity.gripper_id} in "
                           f"{identity.frames_seen[identity.gripper_id]} of "
                           f"{identity.frames_checked} frames ({layout.name} layout)")


def _place(chapters: list, session_path: Path, camera_dir: str, copy: bool
           ) -> tuple[str, ...]:
    """Link (or copy) the chapters into ``videos/CAMERA/``; their session-relative paths."""
    relative = []
    for f in chapters:
        target = session_path / "videos" / camera_dir / f.path.name
        if target.resolve() != f.path.resolve():
            _link_or_copy(f.path, target, copy)
        relative.append(f"{camera_dir}/{f.path.name}")
    return tuple(relative)
