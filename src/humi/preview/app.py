"""The browser IK preview: the G1 following the demonstrator's unscaled motion, live.

A source's frames go through the streaming IK and straight to a viser scene: the robot drawn
from its own visual meshes, the five targets as spheres (green reachable, red unreachable or
tracking lost) and the robot's keypoint frames. Cues a demonstrator reads at a glance: the
warnings line (unreachable keypoints, near self-collision, joints at their limits, tracking
lost), live rates and latency. Record / stop writes episode marks into the session (every
sample of every role is recorded while the preview runs with a session); accept and discard
judge the last episode.

The robot is shown as it will be trained: frames go to the IK in the robot's keypoint
convention (:mod:`humi.keypoints`). Live trackers give their own poses, so the page's
Calibrate control (stand still for 1 s) computes the offsets, the floor and the pelvis scale
as ``humi calibrate`` does, shows them, applies them to the preview and saves them into the
session being recorded.
"""

from __future__ import annotations

import errno
import threading
import time
from collections import deque
from pathlib import Path

import mujoco
import numpy as np

from humi.capture.calibration import Calibration
from humi.capture.prompts import Prompts
from humi.capture.session import SessionWriter
from humi.capture.source import Source
from humi.errors import ConfigError, HumiError, InputError
from humi.ik import IKConfig
from humi.ik.solver import WholeBodyIK
from humi.keypoints import KeypointTargets
from humi.preview.config import ServeConfig
from humi.robot import KEYPOINT_NAMES, G1Robot, default_robot

_GREEN = (60, 200, 90)
_RED = (230, 50, 50)
_GREY = (150, 150, 150)


def _decimate(verts: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering on a ``cell``-sized grid: the G1's meshes carry ~400k triangles, far
    more than a preview needs, and software-rendered browsers (headless CI) choke on them."""
    keys = np.floor(verts / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.ravel()
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, cluster, verts)
    merged /= counts[:, None]
    f = cluster[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = np.unique(f[keep], axis=0)
    return merged, f.astype(np.int32)


def _body_meshes(model: mujoco.MjModel, cell: float = 0.01
                 ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Visual mesh geometry of each body, in the body frame: {body: (vertices, faces)}."""
    out: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or model.geom_group[g] != 2:
            continue
        mesh = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        verts = model.mesh_vert[v0:v0 + nv].astype(np.float64)
        faces = model.mesh_face[f0:f0 + nf].astype(np.int32)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        verts = verts @ rot.reshape(3, 3).T + model.geom_pos[g]
        out.setdefault(int(model.geom_bodyid[g]), []).append((verts, faces))
    merged = {}
    for body, parts in out.items():
        offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
        verts = np.concatenate([v for v, _ in parts])
        faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets, strict=True)])
        merged[body] = _decimate(verts, faces, cell) if cell > 0 else (verts, faces)
    return merged


def check_can_serve(host: str, port: int) -> None:
    """Raise :class:`HumiError` unless a server can listen on ``host:port`` now (viser
    itself would try the next port, forever when the address is bad)."""
    import socket

    if not 0 <= port <= 65535:
        raise InputError(f"port {port}: use 1..65535 (0: any free port)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise ConfigError(f"--host {host}: not an address of this machine ({exc})") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(address)
        except OSError as exc:
            taken = exc.errno in (errno.EADDRINUSE, errno.EACCES)
            hint = ("another program (a preview already running?) has it; pass --port N"
                    if taken else "not an address of this machine")
            raise InputError(f"cannot serve on {host}:{port}: {exc.strerror} ({hint})"
                            ) from None


class PreviewApp:
    """Runs the source → IK → scene loop in a thread; the viser server serves the page."""

    def __init__(self, source: Source, session_path: str | Path | None = None,
                 port: int = ServeConfig.port, host: str = ServeConfig.host,
                 robot: G1Robot | None = None,
                 ik_config: IKConfig | None = None, source_name: str = "",
                 draw_rate: float = 30.0, prompts: Prompts | None = None) -> None:
        import viser

        self.source = source
        self.prompts = prompts or Prompts([])
        self.robot = robot or default_robot()
        # Frames reach the IK in the robot's convention (_keypoint_frame): a source's keypoint
        # frames as they come, raw tracker poses through the calibration made here.
        self.ik = WholeBodyIK(self.robot, ik_config or IKConfig())
        self.calibration: Calibration | None = None
        """Applied to the frames when the source gives raw tracker poses."""
        self._capture: list | None = None
        self._capture_from: float | None = None
        self._previous_pos: np.ndarray | None = None
        self.session_path = Path(session_path) if session_path else None
        self.source_name = source_name
        # The IK runs at the input rate; the scene is sent at most draw_rate times a second,
        # which is all a browser (or an eye) can use, and keeps the page responsive.
        self.draw_period = 1.0 / draw_rate
        self.writer: SessionWriter | None = None
        check_can_serve(host, port)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        if port != 0 and self.port != port:  # taken between the check and the start: viser moved on
            self.server.stop()
            raise ConfigError(f"port {port} on {host} was taken as the preview started; "
                            "try again or pass --port")
        self.url = f"http://{host}:{self.port}"
        self._lock = threading.Lock()
        self._latency: deque[float] = deque(maxlen=2000)
        self._frame_times: deque[float] = deque(maxlen=200)
        self._ik_times: deque[float] = deque(maxlen=200)
        self._episode_started: float | None = None
        self._last_time = 0.0
        self._stop = threading.Event()
        self._build_scene()
        self._build_gui()
        self._thread = threading.Thread(target=self._run, daemon=True)

    # --------------------------------------------------------------------------- scene

    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/floor", width=6.0, height=6.0, cell_size=0.5)
        self.data = mujoco.MjData(self.robot.model)
        self.body_handles = {}
        for body, (verts, faces) in _body_meshes(self.robot.model).items():
            name = self.robot.model.body(body).name
            self.body_handles[body] = scene.add_mesh_simple(
                f"/robot/{name}", verts, faces, color=(200, 200, 210), flat_shading=True,
                cast_shadow=False, receive_shadow=False)
        self.target_handles = [scene.add_icosphere(f"/targets/{k}", radius=0.03, color=_GREY)
                               for k in KEYPOINT_NAMES]
        self.frame_handles = [scene.add_frame(f"/keypoints/{k}", axes_length=0.08,
                                              axes_radius=0.004) for k in KEYPOINT_NAMES]

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**humi: IK preview**  \nThe robot follows your unscaled motion; red "
                         "means it cannot.")
        self.record_button = gui.add_button("Record", color="red")
        self.accept_button = gui.add_button("Accept last episode", disabled=True)
        self.discard_button = gui.add_button("Discard last episode", disabled=True)
        self.label_text = gui.add_text("Prompt", initial_value=self.prompts.for_episode(1))
        self.calibrate_button = gui.add_button("Calibrate (stand still 1 s)")
        self.calibration_md = gui.add_markdown(self._calibration_text())
        self.calibrate_button.on_click(lambda _: self.calibrate())
        self.status_md = gui.add_markdown("Episodes: 0  \nNot recording")
        self.warning_md = gui.add_markdown("")
        self.rates_md = gui.add_markdown("")
        self.record_button.on_click(lambda _: self.toggle_recording())
        self.accept_button.on_click(lambda _: self.judge_last(True))
        self.discard_button.on_click(lambda _: self.judge_last(False))

    # --------------------------------------------------------------------------- recording

    def _ensure_writer(self) -> SessionWriter:
        if self.writer is None:
            path = self.session_path or Path("sessions") / time.strftime("%Y%m%d-%H%M%S")
            self.writer = SessionWriter(path, source=self.source_name,
                                        serial_to_role=getattr(self.source, "serial_to_role",
                                                               None))
            self.session_path = path
            if self.calibration is not None:
                self.writer.set_calibration(self.calibration)
        return self.writer

    # --------------------------------------------------------------------------- calibration

    def calibrate(self, seconds: float = 1.0) -> None:
        """Take the next ``seconds`` of frames as the standing pose (the page's Calibrate
        button): offsets, floor and pelvis scale as ``humi calibrate`` computes them, shown on
        the page, applied to the preview and saved into the session being recorded."""
        with self._lock:
            self._capture, self._capture_from = [], None
            self._capture_seconds = seconds
            self.calibration_md.content = f"Calibrating: stand still for {seconds:g} s ..."

    def _collect(self, frame) -> None:
        if self._capture is None:
            return
        if self._capture_from is None:
            self._capture_from = frame.time
        self._capture.append(frame)
        if frame.time - self._capture_from >= self._capture_seconds:
            frames, self._capture = self._capture, None
            self._finish_calibration(frames)

    def _finish_calibration(self, frames: list) -> None:
        from humi.capture.calibrate import CalibrationConfig, calibrate
        from humi.capture.session import RoleStream, Session

        if not getattr(self.source, "raw_trackers", False):
            self.calibration_md.content = ("⚠ this source gives keypoint frames already "
                                           "(calibrated): nothing to calibrate")
            return
        t = np.array([f.time for f in frames])
        pos, quat = np.stack([f.pos for f in frames]), np.stack([f.quat for f in frames])
        valid = np.stack([f.valid for f in frames])
        streams = {role: RoleStream(t, pos[:, k], quat[:, k], valid[:, k])
                   for k, role in enumerate(KEYPOINT_NAMES)}
        live = Session(Path(self.source_name or "live trackers"), {}, streams)
        try:
            result = calibrate(live, CalibrationConfig(standing=(float(t[0]), float(t[-1]))))
        except HumiError as exc:
            self.calibration_md.content = f"⚠ calibration failed: {exc}"
            return
        with self._lock:
            self.calibration = result
            if self.writer is not None:
                self.writer.set_calibration(result)
        self.ik.reset()
        self.calibration_md.content = self._calibration_text()

    def _calibration_text(self) -> str:
        c = self.calibration
        if c is None:
            if getattr(self.source, "raw_trackers", False):
                return "Uncalibrated: raw tracker poses (Calibrate maps them to keypoint frames)"
            targets = getattr(self.source, "targets", None)
            scale = targets.pelvis_height_scale if isinstance(targets, KeypointTargets) else None
            return ("Keypoint frames" if scale is None else
                    f"Keypoint frames in the robot's convention, pelvis scale {scale:.3f}")
        return (f"Calibrated: floor {c.floor_height:+.3f} m, standing pelvis "
                f"{c.standing_pelvis_height:.3f} m, pelvis scale {c.pelvis_height_scale:.3f}")

    def _keypoint_frame(self, frame) -> tuple[np.ndarray, np.ndarray]:
        """The frame's poses in the robot's convention: a source's keypoint frames as they
        come; raw tracker poses through the calibration, then into the robot's convention
        (:meth:`~humi.keypoints.KeypointTargets.in_robot_convention`, the one conversion)."""
        pos, quat = np.array(frame.pos, float), np.array(frame.quat, float)
        c = self.calibration
        valid = np.asarray(frame.valid, bool)
        if c is None or not getattr(self.source, "raw_trackers", False) or not valid.any():
            return pos, quat
        pos, quat = c.apply_frame(pos, quat)
        one = KeypointTargets.create([frame.time], pos[None], quat[None], valid[None])
        robot = one.in_robot_convention(c.pelvis_height_scale)
        return robot.pos[0], robot.quat[0]

    def toggle_recording(self) -> None:
        with self._lock:
            writer = self._ensure_writer()
            if writer.recording:
                writer.stop_episode(self._last_time)
                self._episode_started = None
                self.record_button.label = "Record"
                self.accept_button.disabled = self.discard_button.disabled = False
                note = self._remote("stop_recording")
                if self.prompts.lines:  # the next episode's prompt, ready on the page
                    self.label_text.value = self.prompts.for_episode(writer.episode + 1)
            else:
                prompt = self.label_text.value
                writer.start_episode(self._last_time, prompt)
                self._episode_started = time.monotonic()
                self.record_button.label = "Stop"
                self.accept_button.disabled = self.discard_button.disabled = True
                note = self._remote("start_recording", prompt)
            self._update_status(note)

    def _remote(self, method: str, *args) -> str:
        """Drive a source's own recorder too (``humi-rpc``: the HuMI recorder writes its
        episode files); a failure is shown, never fatal: humi's session has the data."""
        hook = getattr(self.source, method, None)
        if hook is None:
            return ""
        try:
            hook(*args)
        except HumiError as exc:
            return f"remote recorder: {exc}"
        return ""

    def judge_last(self, accepted: bool) -> None:
        with self._lock:
            if self.writer is not None and self.writer.episode:
                self.writer.mark_last(accepted)
                if not accepted:
                    self._remote("discard_last")
                self.accept_button.disabled = self.discard_button.disabled = True
                self._update_status(f"episode {self.writer.episode} "
                                    f"{'accepted' if accepted else 'discarded'}")

    def _update_status(self, note: str = "") -> None:
        episodes = self.writer.episode if self.writer else 0
        if self._episode_started is not None:
            state = f"**Recording** {time.monotonic() - self._episode_started:5.1f} s"
        else:
            state = "Not recording"
        self.status_md.content = f"Episodes: {episodes}  \n{state}" + (f"  \n{note}" if note
                                                                      else "")

    # --------------------------------------------------------------------------- loop

    @property
    def running(self) -> bool:
        """Whether the source is still delivering frames."""
        return self._thread.is_alive()

    def start(self) -> None:
        if self.session_path is not None:
            self._ensure_writer()
        self._thread.start()

    def serve_until_interrupted(self) -> None:
        """Start, block while the source delivers frames or until Ctrl-C, then stop."""
        import time

        self.start()
        try:
            while self.running:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        self._stop.set()
        stopper = getattr(self.source, "stop", None)
        if stopper:
            stopper()
        self._thread.join(timeout=5)
        with self._lock:
            if self.writer is not None:
                if self.writer.recording:
                    self.writer.stop_episode(self._last_time)
                self.writer.close()
        self.server.stop()

    def _run(self) -> None:
        last_ui = 0.0
        last_draw = -np.inf
        for frame in self.source.frames():
            if self._stop.is_set():
                break
            received = time.perf_counter()
            with self._lock:
                self._last_time = frame.time
                if self.writer is not None:  # the session keeps the trackers' own poses
                    self.writer.add_frame(frame.time, frame.pos, frame.quat, frame.valid)
            self._collect(frame)
            t0 = time.perf_counter()
            if self._teleported(frame):
                self.ik.reset()  # a looped clip or a re-mapped tracker: start afresh
            pos, quat = self._keypoint_frame(frame)
            qpos = self.ik.stream(pos, quat, frame.valid, frame.time)
            feasibility = self.ik.evaluate()
            self._ik_times.append(time.perf_counter() - t0)
            self._frame_times.append(received)
            if received - last_draw >= self.draw_period:
                last_draw = received
                self._draw(qpos, frame, pos, feasibility)
                self._latency.append(time.perf_counter() - received)
            if received - last_ui > 0.2:
                last_ui = received
                self._update_text(frame, feasibility)

    def _teleported(self, frame, jump: float = 0.5) -> bool:
        previous, self._previous_pos = self._previous_pos, np.where(
            frame.valid[:, None], frame.pos, np.nan)
        if previous is None:
            return False
        step = np.linalg.norm(self._previous_pos - previous, axis=1)
        return bool(np.nanmax(step, initial=0.0) > jump)

    def _draw(self, qpos: np.ndarray, frame, target_pos: np.ndarray, feasibility) -> None:
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.robot.model, self.data)
        keypoint_pos, keypoint_quat = self.ik.monitor.keypoint_poses(self.data)
        with self.server.atomic():
            for body, handle in self.body_handles.items():
                handle.position = self.data.xpos[body]
                handle.wxyz = self.data.xquat[body]
            for k in range(len(KEYPOINT_NAMES)):
                target = self.target_handles[k]
                if frame.valid[k]:
                    target.position = target_pos[k]
                    target.color = _RED if feasibility.unreachable_keypoints[k] else _GREEN
                else:
                    target.color = _GREY  # the IK holds the last good target meanwhile
                self.frame_handles[k].position = keypoint_pos[k]
                self.frame_handles[k].wxyz = keypoint_quat[k]

    def _update_text(self, frame, feasibility) -> None:
        warnings = []
        lost = [KEYPOINT_NAMES[k] for k in range(5) if not frame.valid[k]]
        if lost:
            warnings.append(f"tracking lost: {', '.join(lost)} (holding the last pose)")
        far = [KEYPOINT_NAMES[k] for k in range(5) if feasibility.unreachable_keypoints[k]]
        if far:
            warnings.append(f"unreachable: {', '.join(far)}")
        margin = self.ik.config.collision.margin
        if feasibility.min_collision_distance < margin + 0.01:
            warnings.append(f"near self-collision: {feasibility.closest_pair[0]} / "
                            f"{feasibility.closest_pair[1]} "
                            f"({100 * feasibility.min_collision_distance:.1f} cm)")
        if feasibility.joints_at_limit.any():
            names = [self.robot.joint_names[j] for j in np.flatnonzero(feasibility.joints_at_limit)]
            warnings.append(f"at joint limits: {', '.join(names)}")
        self.warning_md.content = ("  \n".join(f"⚠ {w}" for w in warnings) if warnings
                                   else "✓ all keypoints reachable")
        rates = self.rates()
        self.rates_md.content = (f"tracker {rates['input_hz']:.0f} Hz · IK "
                                 f"{rates['ik_ms']:.2f} ms/frame · latency p99 "
                                 f"{rates['latency_p99_ms']:.1f} ms")
        with self._lock:
            self._update_status()

    def rates(self) -> dict[str, float]:
        times = list(self._frame_times)
        span = times[-1] - times[0] if len(times) > 1 else 0.0
        lat = np.array(self._latency) if self._latency else np.zeros(1)
        return {
            "input_hz": (len(times) - 1) / span if span > 0 else 0.0,
            "ik_ms": 1000 * float(np.mean(self._ik_times)) if self._ik_times else 0.0,
            "latency_p50_ms": 1000 * float(np.percentile(lat, 50)),
            "latency_p99_ms": 1000 * float(np.percentile(lat, 99)),
        }

    @property
    def latencies(self) -> np.ndarray:
        return np.array(self._latency)
