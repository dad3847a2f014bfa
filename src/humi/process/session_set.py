"""``humi process S1 S2 ... --out DATASET``: one dataset of many sessions.

A lab records a session a day per task. A dataset of several sessions keeps each one's own
processing (its calibration, cameras, caches) under ``DATASET/sessions/<name>/`` (what
``humi process SESSION --out DATASET/sessions/<name>`` writes), and merges their kept
episodes into the dataset itself:

``DATASET/``

* ``sessions.json``: schema ``humi.sessions/1``, each session's name and path, in order;
* ``highlevel.zarr``: every kept episode of every session, in session order; each
  episode's entry names its ``session`` and ``session_episode`` and keeps its own
  ``keypoints_convention`` (each demonstrator has their own pelvis scale), ``prompt``, videos
  and gripper ranges;
* ``motions/<name>_episode_NNNN.npz``: the low-level motion files, named by session;
* ``report/index.html``: the totals, then a table per session (kept, rejected and why, sync
  confidence, widths), each linking to the session's own report.

Episodes are numbered 1..N over the whole dataset (``episode``); ``session_episode`` is the
number in its session. **Adding a session** is the same command with it added: the sessions
already in the dataset come from their caches. **Removing one** is the same command without
it, with ``--remove NAME``: a session that the dataset holds and the command leaves out is
refused otherwise (a forgotten argument must not shrink a dataset). A session that fails
entirely (not calibrated, no videos, nothing kept) is reported with its reason and the others
are merged; a run in which no session keeps an episode leaves an existing dataset as it was.
"""

from __future__ import annotations

import json
import os
import shutil
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from humi.errors import ConfigError, HumiError, InputError, OutputError, warn
from humi.process.config import ProcessConfig
from humi.schema import check_schema

SCHEMA = "humi.sessions/1"
CONSISTENT_ATTRS = ("fps", "keypoints", "cameras", "joint_names", "image", "clock")
"""What every session's dataset must share to be merged (and to train together)."""
WIDTH_CALIBRATION_TOLERANCE = 0.002
"""Metres: one camera's closed or open separation differing more between two sessions is
reported (its gripper was rebuilt, or one calibration clip is poor)."""


@dataclass
class SessionOutcome:
    """One session's part of the run."""

    name: str
    path: str
    result: object | None = None
    """Its :class:`~humi.process.results.ProcessResult`, when it ran."""
    error: str | None = None
    """Why this run kept nothing of it, when it did not."""
    kept: list[dict] = field(default_factory=list)
    """The episodes it brings to the dataset: this run's, or, when this run kept none, those
    its part of the dataset already held (unless ``force``)."""


@dataclass
class SessionSetResult:
    sessions: list[SessionOutcome] = field(default_factory=list)
    kept: list[dict] = field(default_factory=list)
    """Merged entries: ``episode`` (dataset-wide), ``session``, ``session_episode``, ``motion``."""
    rejected: list[dict] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    """One line each: camera calibrations that differ between sessions, and the like."""
    seconds: float = 0.0
    kept_previous: int = 0


def session_names(paths: list[Path]) -> list[str]:
    """A readable unique name per session: its folder's name, or ``parent-folder`` where two
    share one; the same session given twice is an :class:`InputError`."""
    resolved = [Path(p).resolve() for p in paths]
    seen: dict[Path, int] = {}
    for i, r in enumerate(resolved):
        if r in seen:
            raise InputError(f"{paths[i]}: the same session is given twice (as "
                             f"{paths[seen[r]]} too)")
        seen[r] = i
    folders = [r.name for r in resolved]
    names = [f"{r.parent.name}-{r.name}" if folders.count(r.name) > 1 else r.name
             for r in resolved]  # every one of equal names, whatever the order
    for name in names:
        check_session_name(name, "a session folder's name")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(f"sessions {dup} cannot be told apart by their folders' names; "
                         "rename one")
    return names


def check_session_name(name: object, where: str) -> str:
    """``name`` as a session's folder under ``DATASET/sessions``: a plain name, no path
    separator, not ``.`` or ``..``, nothing that could reach outside the dataset."""
    if (not isinstance(name, str) or not name or name in (".", "..") or "/" in name
            or "\\" in name or "\0" in name or name != name.strip()):
        raise InputError(f"{where}: {name!r} is not a session name (a plain folder name)")
    return name


def read_sessions(out: Path) -> list[dict]:
    """``DATASET/sessions.json``'s sessions (empty when the dataset has none)."""
    path = Path(out) / "sessions.json"
    if not path.exists():
        return []
    try:
        data = json.loads(path.read_text())
        check_schema(data.get("schema"), SCHEMA, path, "a dataset's session list",
                     "restore it or use a new --out")
        sessions = [{"name": check_session_name(s["name"], str(path)), "path": str(s["path"])}
                    for s in data["sessions"]]
        if len({s["name"] for s in sessions}) != len(sessions):
            raise ValueError("a session name stands twice")
        return sessions
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{path}: unreadable ({exc}); restore it or use a new --out") from None


def process_sessions(paths: list[str | Path], out: str | Path,
                     config: ProcessConfig | None = None, remove: tuple[str, ...] = (),
                     echo=print) -> SessionSetResult:
    """Process each session into ``DATASET/sessions/<name>`` and merge (module docstring);
    ``echo`` gets one line per session as it finishes."""
    from humi.process.dataset_writer import dataset_owner, swap_in
    from humi.process.pipeline import process_session

    config = config or ProcessConfig()
    config.check()
    started = _time.perf_counter()
    out = Path(out)
    paths = [Path(p) for p in paths]
    for path in paths:  # nothing that is no session is ever recorded as one
        if not (path / "session.json").is_file():
            raise InputError(f"{path}: not a session (no session.json there); give session "
                             "folders (humi record, humi import or humi make-sample write them)")
    names = session_names(paths)
    previous = read_sessions(out)
    result = SessionSetResult()
    result.removed = _check_membership(out, previous, names, remove)
    if (not config.force and out.is_dir() and any(out.iterdir()) and not previous
            and dataset_owner(out) is None):
        raise OutputError(f"{out}: not empty, and not a dataset humi process wrote (no "
                          "sessions.json, highlevel.zarr or report of one); choose a new "
                          "--out, or --force to write into it")
    _adopt_single_session_dataset(out, paths, names)
    for name, path in zip(names, paths, strict=True):
        outcome = SessionOutcome(name, str(path))
        try:
            outcome.result = process_session(path, out / "sessions" / name, config,
                                             check_owner=False)
            if not outcome.result.kept:
                outcome.error = "no episode was kept: " + "; ".join(
                    f"episode {e['episode']}: {e['reason']}"
                    for e in outcome.result.rejected) if outcome.result.rejected else \
                    "no episode was kept (it has no complete, accepted episode)"
        except HumiError as exc:
            outcome.error = str(exc)
        outcome.kept = list(outcome.result.kept) if outcome.result is not None else []
        if not outcome.kept and not config.force:
            outcome.kept = _held_part(out / "sessions" / name)
            if outcome.kept:
                result.notes.append(f"session {name}: this run kept nothing; the "
                                    f"{len(outcome.kept)} episode(s) the dataset held of it "
                                    "stay (--force drops them)")
        result.sessions.append(outcome)
        echo(_session_line(outcome))
    result.notes += _calibration_notes(result.sessions)
    for note in result.notes:
        warn(note)
    if all(s.error for s in result.sessions):
        # Every session failed: nothing of this run is recorded as if it had worked (the
        # dataset, its report and sessions.json stay as they were).
        result.seconds = _time.perf_counter() - started
        raise HumiError("every session failed; the dataset is left as it was:\n  "
                        + "\n  ".join(f"{s.name}: {s.error}" for s in result.sessions))
    merged = [s for s in result.sessions if s.kept]
    if not merged:
        held = _held_episodes(out)
        result.seconds = _time.perf_counter() - started
        if held and not config.force:
            result.kept_previous = held
            return result
        raise HumiError("no session kept an episode:\n  " + "\n  ".join(
            f"{s.name}: {s.error}" for s in result.sessions))
    staging = out / f".staging-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        _merge(out, merged, staging, result)
        _write_report(staging / "report", result)
        swap_in(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    (out / "sessions.json").write_text(json.dumps({"schema": SCHEMA, "sessions": [
        {"name": s.name, "path": str(Path(s.path).resolve())} for s in result.sessions]},
        indent=1) + "\n")
    for name in result.removed:
        shutil.rmtree(out / "sessions" / name, ignore_errors=True)
    result.seconds = _time.perf_counter() - started
    return result


def _check_membership(out: Path, previous: list[dict], names: list[str],
                      remove: tuple[str, ...]) -> list[str]:
    held = [s["name"] for s in previous]
    unknown = [r for r in remove if r not in held]
    if unknown:
        raise ConfigError(f"--remove {' '.join(unknown)}: not a session of {out} "
                          f"(it holds {held or 'none'})")
    both = [r for r in remove if r in names]
    if both:
        raise ConfigError(f"--remove {' '.join(both)}: also given to process; give it once")
    left_out = [n for n in held if n not in names and n not in remove]
    if left_out:
        raise ConfigError(f"{out} holds sessions {left_out} that are not given: give them "
                          f"too (their caches make it quick), or take them out with --remove "
                          f"{' '.join(left_out)}")
    return list(remove)


def _adopt_single_session_dataset(out: Path, paths: list[Path], names: list[str]) -> None:
    """A dataset ``humi process SESSION`` wrote becomes that session's part (its cache moves
    under ``sessions/<name>``, so nothing is computed again); one of another session is
    refused."""
    manifest = out / "cache" / "manifest.json"
    if (out / "sessions.json").exists() or not manifest.exists():
        return
    sources = _zarr_sources(out / "highlevel.zarr")
    origin = {s.rsplit("#", 1)[0] for s in sources}
    resolved = {str(p.resolve()): n for p, n in zip(paths, names, strict=True)}
    match = [resolved[o] for o in origin if o in resolved]
    if len(origin) != 1 or not match:
        raise OutputError(f"{out}: holds the dataset of {sorted(origin) or 'another run'}; "
                          "give that session too, or choose a new --out")
    target = out / "sessions" / match[0]
    if target.exists():
        raise OutputError(f"{target}: exists; choose a new --out")
    target.mkdir(parents=True)
    (out / "cache").rename(target / "cache")


def _zarr_sources(path: Path) -> list[str]:
    if not path.exists():
        return []
    import zarr

    try:
        return [str(s) for s in zarr.open_group(str(path), mode="r").attrs.get("sources", [])]
    except Exception:
        return []


def _session_line(s: SessionOutcome) -> str:
    if s.result is None or not s.result.kept:
        held = f" (its {len(s.kept)} earlier episode(s) stay)" if s.kept else ""
        return f"session {s.name}: FAILED: {s.error}{held}"
    r = s.result
    return (f"session {s.name}: episodes kept {len(r.kept)}, rejected {len(r.rejected)}; "
            f"video steps {r.computed_steps} computed, {r.cached_steps} from the cache")


def _calibration_notes(sessions: list[SessionOutcome]) -> list[str]:
    """Cameras whose gripper calibration differs between sessions (one line each)."""
    by_camera: dict[str, list[tuple[str, dict]]] = {}
    for s in sessions:
        for c in (s.result.gripper_calibrations if s.result is not None else []):
            if c.get("calibrated"):
                by_camera.setdefault(str(c["camera"]), []).append((s.name, c))
    notes = []
    for camera, entries in by_camera.items():
        first_name, first = entries[0]
        for name, c in entries[1:]:
            off = max(abs(c["closed_raw"] - first["closed_raw"]),
                      abs(c["open_raw"] - first["open_raw"]))
            if off > WIDTH_CALIBRATION_TOLERANCE:
                notes.append(
                    f"camera {camera}: its gripper calibrates to closed "
                    f"{1000 * first['closed_raw']:.1f} / open {1000 * first['open_raw']:.1f} mm "
                    f"in session {first_name} but {1000 * c['closed_raw']:.1f} / "
                    f"{1000 * c['open_raw']:.1f} mm in {name}: each session's widths use its "
                    "own (check the fingers, or the calibration clips)")
    return notes


def _held_part(part: Path) -> list[dict]:
    """The kept entries of a session's part of the dataset, as its last run left them."""
    try:
        kept = json.loads((part / "cache" / "manifest.json").read_text())["kept"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return list(kept) if (part / "highlevel.zarr").exists() else []


def _held_episodes(out: Path) -> int:
    return len(_zarr_sources(out / "highlevel.zarr"))


def _merge(out: Path, sessions: list[SessionOutcome], staging: Path,
           result: SessionSetResult) -> None:
    """The sessions' kept episodes into one zarr and one motions folder."""
    from humi.datasets.highlevel import (
        CAMERAS,
        GRIPPERS,
        HighLevelDataset,
        HighLevelDatasetWriter,
    )
    from humi.robot import KEYPOINT_NAMES

    parts = [(s, HighLevelDataset(out / "sessions" / s.name / "highlevel.zarr"))
             for s in sessions]
    first_name, first = parts[0][0].name, dict(parts[0][1].group.attrs)
    for s, ds in parts[1:]:
        attrs = dict(ds.group.attrs)
        differs = [k for k in CONSISTENT_ATTRS if attrs.get(k) != first.get(k)]
        if differs:
            raise ConfigError(f"session {s.name}'s dataset differs from {first_name}'s in "
                              f"{differs}: process them with the same options")
    writer = HighLevelDatasetWriter(
        staging / "highlevel.zarr", tuple(first["joint_names"]), fps=float(first["fps"]),
        image_size=int(parts[0][1].group["data/camera0_rgb"].shape[1]),
        attrs={"image": first.get("image"), "clock": first.get("clock"),
               "tracker_calibrated": all(ds.group.attrs.get("tracker_calibrated", True)
                                         for _, ds in parts),
               "keypoints_convention": {"frame": "robot"},
               "sessions": [s.name for s, _ in parts]})
    motions = staging / "motions"
    motions.mkdir()
    number = 0
    for s, ds in parts:
        convention = ds.group.attrs.get("keypoints_convention")
        kept = {e["episode"]: e for e in s.kept}
        sources = ds.group.attrs.get("sources", [])
        for e in range(ds.num_episodes):
            number += 1
            session_episode = int(str(sources[e]).rsplit("#", 1)[1])
            entry = kept[session_episode]
            motion = f"{s.name}_{entry['motion']}"
            info = {**ds.episode_info(e), "session": s.name, "session_episode": session_episode,
                    "keypoints_convention": convention, "motion": motion}
            writer.add_episode(
                _rows(ds, e, "timestamp"), {c: _rows(ds, e, f"{c}_rgb") for c in CAMERAS},
                np.stack([_rows(ds, e, f"{k}_pos") for k in KEYPOINT_NAMES], axis=1),
                np.stack([_rows(ds, e, f"{k}_quat") for k in KEYPOINT_NAMES], axis=1),
                np.concatenate([_rows(ds, e, f"{g}_width") for g in GRIPPERS], axis=1),
                _rows(ds, e, "joint_pos"), source=str(sources[e]), info=info)
            shutil.copyfile(out / "sessions" / s.name / "motions" / entry["motion"],
                            motions / motion)
            result.kept.append({**entry, "episode": number, "session": s.name,
                                "session_episode": session_episode, "motion": motion})
        result.rejected.extend({**r, "session": s.name, "session_episode": r["episode"]}
                               for r in (s.result.rejected if s.result is not None else []))


def _rows(ds, e: int, key: str) -> np.ndarray:
    return np.asarray(ds.group[f"data/{key}"][ds.episode_starts[e]:ds.episode_ends[e]])


def _write_report(report_dir: Path, result: SessionSetResult) -> None:
    from humi.process.report import render_sessions_html

    report_dir.mkdir(parents=True)
    report = {"schema": SCHEMA, "kept": result.kept, "rejected": result.rejected,
              "notes": result.notes, "removed": result.removed,
              "sessions": [_session_summary(s) for s in result.sessions]}
    (report_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (report_dir / "index.html").write_text(render_sessions_html(report))


def _session_summary(s: SessionOutcome) -> dict:
    r = s.result
    if r is None:
        return {"name": s.name, "path": s.path, "error": s.error, "kept": len(s.kept),
                "rejected": [], "recordings": [], "gripper_calibrations": [],
                "report": f"../sessions/{s.name}/report/index.html"}
    return {"name": s.name, "path": s.path, "error": s.error, "kept": len(s.kept),
            "rejected": [{"episode": e["episode"], "reason": e["reason"]} for e in r.rejected],
            "recordings": [{"name": x.name, "role": x.role, "confidence": x.confidence,
                            "valid_width_fraction": x.valid_width_fraction, "error": x.error}
                           for x in r.recordings],
            "gripper_calibrations": r.gripper_calibrations,
            "report": f"../sessions/{s.name}/report/index.html"}
