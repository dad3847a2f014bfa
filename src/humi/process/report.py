"""The processing report: ``report.json`` and ``index.html`` beside the run's PNG plots.

What a person checks after ``humi process``: which episodes were kept and why the others were
not; per recording its camera, gripper (and how that was found), chapters, where the camera's
clock put it, where the gyro put it, drift, confidence and valid widths; which clip calibrated
each camera's gripper (or that none did, so widths are raw separations); videos skipped when
they were added (another day's clip, a missing chapter); whether the trackers were calibrated.
"""

from __future__ import annotations

import html
import json
from dataclasses import asdict
from pathlib import Path

from humi.capture.session import Session
from humi.process.results import ProcessResult

REPORT_SCHEMA = "humi.process_report/1"
"""The version of ``report.json``'s contents (its own: the caches have theirs)."""


def build_report(session: Session, result: ProcessResult) -> dict:
    from humi.ik.config import FeasibilityConfig

    return {"schema": REPORT_SCHEMA, "session": str(session.path),
            "tracker_calibrated": result.tracker_calibrated,
            "recordings": [asdict(r) for r in result.recordings],
            "gripper_calibrations": result.gripper_calibrations,
            "skipped_videos": result.skipped_videos,
            "kept": result.kept, "rejected": result.rejected,
            "reach_threshold_m": FeasibilityConfig().max_position_error}


def write_report(report_dir: Path, session: Session, result: ProcessResult) -> dict:
    """Write ``report.json`` and ``index.html`` into ``report_dir``; return the report."""
    report = build_report(session, result)
    report_dir.mkdir(parents=True, exist_ok=True)
    (report_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (report_dir / "index.html").write_text(render_html(report))
    return report


def _num(value: float | None, fmt: str) -> str:
    return "" if value is None else format(value, fmt)


def _e(text: object) -> str:
    return html.escape(str(text))


def _recordings(report: dict) -> str:
    from humi.process.sync import format_time

    rows = []
    for r in report["recordings"]:
        prior = r.get("prior")
        prior_text = (f"{format_time(prior['start'])} ±{prior['tolerance_s']:g} s "
                      f"({prior['source']})" if prior else "none")
        start = format_time(r["offset_s"]) if r.get("offset_s") is not None else ""
        valid = r.get("valid_width_fraction")
        rows.append(
            f"<tr><td>{_e(r['name'])}</td><td>{_e(r.get('camera') or '')}</td>"
            f"<td>{_e(r['role'])}<br><small>{_e(r.get('role_source', ''))}</small></td>"
            f"<td>{_e(', '.join(Path(c).name for c in r.get('chapters', [])))}</td>"
            f"<td>{_e(prior_text)}</td><td>{_e(start)}</td>"
            f"<td>{_num(r.get('drift_ppm'), '+.1f')}</td>"
            f"<td>{_num(r.get('confidence'), '.2f')}</td>"
            f"<td>{_num(valid and 100 * valid, '.0f')}</td>"
            f"<td>{_e(r.get('error') or 'ok')}"
            f"{'<br><small>' + _e(r['sync_note']) + '</small>' if r.get('sync_note') else ''}"
            "</td></tr>")
    return ("<table><tr><th>recording</th><th>camera</th><th>gripper</th><th>chapters</th>"
            "<th>camera clock says</th><th>gyro sync: video starts</th><th>drift (ppm)</th>"
            "<th>confidence</th><th>widths valid (%)</th><th>status</th></tr>"
            + "".join(rows) + "</table>")


def _calibrations(report: dict) -> str:
    rows = []
    for c in report["gripper_calibrations"]:
        state = (f"closed {1000 * c['closed_raw']:.1f} mm, open {1000 * c['open_raw']:.1f} mm "
                 "(tag separation); widths are finger opening in metres" if c["calibrated"]
                 else f"<b>uncalibrated</b>: {_e(c.get('reason', ''))}; widths are raw tag "
                 "separations (flagged in the dataset)")
        rows.append(f"<tr><td>{_e(c['camera'])}</td><td>{_e(c['role'])}</td>"
                    f"<td>{_e(c['clip'])} ({_e(c['chosen'])})</td><td>{state}</td></tr>")
    return ("<table><tr><th>camera</th><th>gripper</th><th>calibration clip</th>"
            "<th>result</th></tr>" + "".join(rows) + "</table>")


def _episodes(report: dict) -> str:
    rows = []
    for e in report["kept"]:
        flags = [r for r, ok in e.get("width_calibrated", {}).items() if not ok]
        rows.append(
            f"<tr><td>{e['episode']}</td><td>{_e(e['label'])}</td><td>kept</td>"
            f"<td>{e['seconds']:.1f} s, {e['steps']} steps, feasible "
            f"{100 * e['feasible_fraction']:.0f}%, mean IK residual "
            f"{e['mean_position_error_mm']:.0f} mm; {_e(', '.join(e['videos'].values()))}"
            + (f"; <b>widths uncalibrated</b>: {_e(', '.join(flags))}" if flags else "")
            + "</td></tr>")
    rows += [f"<tr><td>{e['episode']}</td><td>{_e(e['label'])}</td><td><b>rejected</b></td>"
             f"<td>{_e(e['reason'])}</td></tr>" for e in report["rejected"]]
    return ("<table><tr><th>episode</th><th>label</th><th></th><th>details</th></tr>"
            + "".join(rows) + "</table>")


def render_html(report: dict) -> str:
    skipped = "".join(f"<tr><td>{_e(s['file'])}</td><td>{_e(s['reason'])}</td></tr>"
                      for s in report["skipped_videos"])
    sync_plots = "".join(
        f"<h3>{_e(r['name'])}</h3><img src=\"sync_{_e(r['name'].replace('/', '_'))}.png\" "
        "width=800>" for r in report["recordings"] if r["error"] is None)
    episode_plots = "".join(
        f"<h3>episode {e['episode']} {_e(e['label'])}</h3><img src=\"{e['plot']}\" width=800>"
        for e in report["kept"])
    trackers = ("calibrated (`humi calibrate`)" if report["tracker_calibrated"] else
                "<b>uncalibrated</b>: raw tracker poses (--uncalibrated)")
    style = ("<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:3px 8px;vertical-align:top}</style>")
    return (
        f"<!doctype html><meta charset=utf-8><title>humi process report</title>{style}"
        f"<h1>humi process: {_e(report['session'])}</h1>"
        f"<p>{len(report['kept'])} episode(s) kept, {len(report['rejected'])} rejected. "
        f"Trackers: {trackers}.</p>"
        f"<h2>Episodes</h2>{_episodes(report)}"
        f"<h2>Recordings</h2>{_recordings(report)}"
        f"<h2>Gripper calibration</h2>{_calibrations(report)}"
        + (f"<h2>Videos skipped when added</h2><table><tr><th>file</th><th>reason</th></tr>"
           f"{skipped}</table>" if skipped else "")
        + f"<h2>Episode plots</h2>{episode_plots}<h2>Sync</h2>{sync_plots}\n")


def render_sessions_html(report: dict) -> str:
    """The report of a dataset of several sessions (:mod:`humi.process.session_set`): the
    whole dataset's totals first, then a table per session linking to its own report."""
    style = ("<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:3px 8px;vertical-align:top}</style>")
    sessions = report["sessions"]
    totals = (f"<p><b>{len(report['kept'])} episode(s) kept</b>, {len(report['rejected'])} "
              f"rejected, from {sum(1 for s in sessions if s['kept'])} of {len(sessions)} "
              "session(s)" + (f"; removed: {_e(', '.join(report['removed']))}"
                              if report["removed"] else "") + ".</p>")
    notes = "".join(f"<li>{_e(n)}</li>" for n in report["notes"])
    overview = "".join(
        f"<tr><td><a href=\"{_e(s['report'])}\">{_e(s['name'])}</a></td><td>{s['kept']}</td>"
        f"<td>{len(s['rejected'])}</td><td>{_e(s['error'] or '')}</td></tr>" for s in sessions)
    parts = []
    for s in sessions:
        recordings = "".join(
            f"<tr><td>{_e(r['name'])}</td><td>{_e(r['role'])}</td>"
            f"<td>{_num(r['confidence'], '.2f')}</td>"
            f"<td>{_num(None if r['valid_width_fraction'] is None else 100 * r['valid_width_fraction'], '.0f')}</td>"  # noqa: E501
            f"<td>{_e(r['error'] or '')}</td></tr>" for r in s["recordings"])
        widths = "".join(
            f"<li>camera {_e(c['camera'])}: " + (
                f"closed {1000 * c['closed_raw']:.1f} mm, open {1000 * c['open_raw']:.1f} mm"
                if c["calibrated"] else f"uncalibrated ({_e(c.get('reason', ''))})") + "</li>"
            for c in s["gripper_calibrations"])
        rejected = "".join(f"<li>episode {e['episode']}: {_e(e['reason'])}</li>"
                           for e in s["rejected"])
        parts.append(
            f"<h2>{_e(s['name'])}</h2><p>{_e(s['path'])}: {s['kept']} kept, "
            f"{len(s['rejected'])} rejected. <a href=\"{_e(s['report'])}\">its report</a></p>"
            + (f"<p><b>{_e(s['error'])}</b></p>" if s["error"] else "")
            + (f"<ul>{rejected}</ul>" if rejected else "")
            + ("<table><tr><th>recording</th><th>gripper</th><th>sync confidence</th>"
               f"<th>widths valid %</th><th>error</th></tr>{recordings}</table>"
               if recordings else "")
            + (f"<p>Gripper calibration:</p><ul>{widths}</ul>" if widths else ""))
    return (f"<!doctype html><meta charset=utf-8><title>humi process report</title>{style}"
            f"<h1>humi process: {len(sessions)} sessions</h1>{totals}"
            + (f"<ul>{notes}</ul>" if notes else "")
            + "<table><tr><th>session</th><th>kept</th><th>rejected</th><th>failure</th></tr>"
            f"{overview}</table>" + "".join(parts) + "\n")
