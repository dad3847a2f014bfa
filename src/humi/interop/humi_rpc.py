"""The public HuMI recorder's tracker link (``htc/rpc_protocol.py``, ``record_pose.py``), both
ends: ``--source humi-rpc:tcp://HOST:4242`` for ``humi preview`` and ``humi record``, and
``humi serve-trackers`` serving it from humi.

**Wire** (ZeroMQ): the recorder binds a ROUTER (``tcp://0.0.0.0:4242`` by default); a client
connects a DEALER and sends ``[b"", payload]``, the ROUTER sees ``[client_id, b"",
payload]`` and answers ``[client_id, b"", payload]``. A payload is UTF-8 JSON: a request
``{"id": str, "method": str, "params": {...}}`` (params optional), a response ``{"id": str,
"result": ...}`` or an error ``{"code": "unknown_method" | "invalid_params" |
"internal_error" | "timeout", "message": str}`` (an error carries no id).

**Methods** (their ``RawPoseRecorder.get_rpc_handler_map``, all served by
:class:`TrackerServer`): ``ping`` → ``"pong"``; ``get_pose_data`` → ``{"pos": [[x, y, z] ×
5], "quat_wxyz": [[w, x, y, z] × 5]}`` in the role order ``root``, ``left_hand``,
``right_hand``, ``left_foot``, ``right_foot`` (their robot world and role frames, as in their
files), or null before every tracker is seen; ``start_recording(prompt=None)`` →
``{"status": "ok"}`` (null if already recording); ``stop_recording`` → ``{"path", "frames",
"error"}`` (``error``: their continuity check, time jumps over 0.1 s and position jumps over
0.1 m, or ``"All correct!"``) or ``{"status": "not_recording" | "no_save"}``;
``get_num_recorded_episodes`` → the count of ``recording_*.json`` in the output folder;
``get_current_recording_frame_count`` → frames so far (0 when idle); ``peak_last`` →
``{"path", "frames"}`` of the newest file, or null; ``delete_last_episode`` → null (the
newest file is deleted); ``is_recording`` → bool. Anything else answers ``unknown_method``.

The poses carry no time: the client stamps each with its own Unix clock on arrival.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

import numpy as np

from humi.capture.source import PoseFrame, Source
from humi.errors import ConfigError, HumiError, InputError
from humi.interop.config import RPC_PORT
from humi.interop.humi_recordings import PRESETS, ROLES, RoleCalibration
from humi.robot import KEYPOINT_NAMES

DEFAULT_PORT = RPC_PORT
ROLE_ORDER = tuple(ROLES)
"""Their ``DEFAULT_ROLES``: the order of ``get_pose_data``'s rows."""


class RpcClient:
    """A DEALER talking to their ROUTER; one call at a time, each with a timeout."""

    def __init__(self, endpoint: str, timeout_s: float = 1.0) -> None:
        import zmq

        self.endpoint, self.timeout_s = endpoint, timeout_s
        self._zmq = zmq
        self._socket = zmq.Context.instance().socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.connect(endpoint)
        self._lock = threading.Lock()

    def call(self, method: str, **params):
        """The method's result; :class:`HumiError` on an error reply or no reply in time."""
        request = {"id": uuid.uuid4().hex, "method": method}
        if params:
            request["params"] = params
        with self._lock:
            self._socket.send_multipart([b"", json.dumps(request).encode()])
            deadline = time.monotonic() + self.timeout_s
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not self._socket.poll(int(1000 * left)):
                    raise InputError(f"{self.endpoint}: no answer to {method} in "
                                    f"{self.timeout_s:g} s (is the recorder serving?)")
                frames = self._socket.recv_multipart()
                reply = _decode(frames[-1])
                if "code" in reply and "message" in reply and "result" not in reply:
                    raise InputError(f"{self.endpoint}: {method}: {reply['code']}: "
                                    f"{reply['message']}")
                if reply.get("id") == request["id"]:
                    return reply.get("result")
                # A late answer to an earlier call that timed out: drop it.

    def close(self) -> None:
        self._socket.close(linger=0)


MAX_MESSAGE_BYTES = 65536
"""The largest request the server reads (theirs are a few hundred bytes)."""
MAX_DEPTH = 8
"""The deepest nesting of arrays and objects a request may have (theirs: 2)."""
PARAM_TYPES: dict[str, dict[str, tuple[type, ...]]] = {
    "start_recording": {"prompt": (str, type(None))},
    "delete_last_episode": {"confirm": (bool,)},
}
"""The parameters each method takes, and their types (every other method takes none)."""


def _too_deep(obj: object, limit: int) -> bool:
    """Whether ``obj`` nests arrays and objects deeper than ``limit`` (iteratively)."""
    stack = [(obj, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            if depth > limit:
                return True
            stack.extend((v, depth + 1) for v in (item.values() if isinstance(item, dict)
                                                   else item))
    return False


def _decode(payload: bytes) -> dict:
    """One request, checked: at most :data:`MAX_MESSAGE_BYTES`, UTF-8 JSON, an object nested
    at most :data:`MAX_DEPTH` deep; an :class:`InputError` otherwise."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise InputError(f"a message of {len(payload)} bytes (at most {MAX_MESSAGE_BYTES})")
    try:
        obj = json.loads(payload.decode("utf-8"))
    except RecursionError:
        raise InputError(f"nested deeper than {MAX_DEPTH}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"not a JSON RPC message ({exc})") from None
    if not isinstance(obj, dict):
        raise InputError("not a JSON RPC message (not an object)")
    if _too_deep(obj, MAX_DEPTH):
        raise InputError(f"nested deeper than {MAX_DEPTH}")
    return obj


def _check_request(request: dict) -> tuple[str, str, dict]:
    """``(method, id, params)`` of a decoded request, every field's type checked."""
    method, rid = request.get("method"), request.get("id")
    if not isinstance(method, str) or not isinstance(rid, str):
        raise InputError("id and method must be strings")
    params = request.get("params") or {}
    if not isinstance(params, dict):
        raise InputError("params must be an object")
    allowed = PARAM_TYPES.get(method, {})
    for key, value in params.items():
        if key not in allowed or not isinstance(value, allowed[key]):
            raise InputError(f"{method} takes no parameter {key!r} of type "
                             f"{type(value).__name__}")
    return method, rid, params


def pose_rows(result) -> tuple[np.ndarray, np.ndarray] | None:
    """``get_pose_data``'s result as ``(5, 3)`` positions and ``(5, 4)`` quaternions in
    their role order, checked; None when the recorder has no pose yet."""
    if result is None:
        return None
    try:
        pos = np.asarray(result["pos"], dtype=float)
        quat = np.asarray(result["quat_wxyz"], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"get_pose_data: malformed result ({exc})") from None
    if pos.shape != (5, 3) or quat.shape != (5, 4):
        raise InputError(f"get_pose_data: shapes {pos.shape} and {quat.shape}, expected "
                        "(5, 3) and (5, 4)")
    if not (np.isfinite(pos).all() and np.isfinite(quat).all()):
        raise InputError("get_pose_data: non-finite pose")
    norm = np.linalg.norm(quat, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-3):
        raise InputError(f"get_pose_data: a quaternion of norm {norm.min():.3f}..."
                        f"{norm.max():.3f}, not 1")
    return pos, quat


class HumiRpcSource(Source):
    """Poses from their recorder, polled at ``rate``, as humi's keypoint frames by their own
    first-frame calibration (:class:`~humi.interop.humi_recordings.RoleCalibration`), taken
    at the first pose received and again on each :meth:`start_recording` (their IK
    recalibrates at every episode's start: stand still, level, when pressing Record). A
    missed or malformed answer gives an invalid frame, never a made-up pose; the first
    answer is awaited for ``connect_timeout_s``."""

    raw_trackers = False

    def __init__(self, endpoint: str, rate: float = 60.0, preset: str = "default",
                 timeout_s: float = 0.5, connect_timeout_s: float = 5.0) -> None:
        from humi.robot import default_robot

        if preset not in PRESETS:
            raise ConfigError(f"humi-rpc preset {preset!r}: one of {', '.join(PRESETS)}")
        self.endpoint, self.rate, self.preset = endpoint, rate, PRESETS[preset]
        self.robot = default_robot()
        self.client = RpcClient(endpoint, timeout_s)
        self.calibration: RoleCalibration | None = None
        self._recalibrate = True
        self._stop = False
        self.errors = 0
        self.client.timeout_s = connect_timeout_s
        try:
            if self.client.call("ping") != "pong":
                raise InputError(f"{endpoint}: ping did not answer pong")
        except HumiError:
            self.client.close()
            raise
        self.client.timeout_s = timeout_s

    def frames(self) -> Iterator[PoseFrame]:
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self._stop:
            next_t += period
            now = time.time()
            try:
                rows = pose_rows(self.client.call("get_pose_data"))
            except HumiError:
                self.errors += 1
                rows = None
            yield self._frame(now, rows)
            time.sleep(max(0.0, next_t - time.monotonic()))

    def _frame(self, now: float, rows) -> PoseFrame:
        if rows is None:
            return PoseFrame(now, np.zeros((5, 3)), np.tile([1.0, 0, 0, 0], (5, 1)),
                             np.zeros(5, bool))
        pos = dict(zip(ROLE_ORDER, rows[0], strict=True))
        quat = dict(zip(ROLE_ORDER, rows[1], strict=True))
        if self._recalibrate or self.calibration is None:
            self.calibration = RoleCalibration.from_first_frame(quat, self.preset, self.robot)
            self._recalibrate = False
        kp_pos, kp_quat = self.calibration.apply(pos, quat)
        return PoseFrame(now, kp_pos, kp_quat, np.ones(len(KEYPOINT_NAMES), bool))

    # The remote recorder, driven by humi's Record / Stop / Discard.
    def start_recording(self, prompt: str = "") -> None:
        self._recalibrate = True
        self.client.call("start_recording", prompt=prompt or None)

    def stop_recording(self) -> dict | None:
        return self.client.call("stop_recording")

    def discard_last(self) -> None:
        self.client.call("delete_last_episode")

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        self._stop = True
        self.client.close()


TIME_JUMP_S = 0.1
"""Their recorder's check: a gap between frames longer than this is reported."""
POSITION_JUMP_M = 0.1
"""Their recorder's check: a role moving farther than this between frames is reported."""


def continuity_errors(frames: list[dict], time_jump: float = TIME_JUMP_S,
                      position_jump: float = POSITION_JUMP_M) -> str | None:
    """Their ``RawPoseRecorder._validate_episode``: one line per time jump over
    ``time_jump`` s and per role position jump over ``position_jump`` m between consecutive
    frames, worded as theirs; None when there is none."""
    lines = []
    for i in range(1, len(frames)):
        prev, cur = frames[i - 1], frames[i]
        dt = cur["timestamp"] - prev["timestamp"]
        if dt > time_jump:
            lines.append(f"Time jump {dt:.3f}s between frames {i - 1}->{i}\n")
        for role in ROLE_ORDER:
            key = f"{role}_pose"
            if key in prev and key in cur:
                d = float(np.linalg.norm(np.subtract(cur[key]["position"],
                                                     prev[key]["position"])))
                if d > position_jump:
                    lines.append(f"{role} position jump {d:.3f}m between frames "
                                 f"{i - 1}->{i}\n")
    return "".join(lines) or None


class TrackerServer:
    """Their recorder's RPC served from a humi source (``humi serve-trackers``): the latest
    frame as their role poses (:meth:`RoleCalibration.roles` with square mounts), and
    ``start_recording`` / ``stop_recording`` / ``delete_last_episode`` writing their episode
    files into ``out`` (``recording_%Y.%m.%d_%H.%M.%S.%f.json``), so humi runs both ends and
    ``humi import humi-recordings`` reads what it wrote."""

    def __init__(self, source: Source, bind: str = f"tcp://127.0.0.1:{DEFAULT_PORT}",
                 out: Path | None = None, preset: str = "default") -> None:
        import zmq

        from humi.robot import default_robot

        self.source, self.out = source, out
        self.roles = RoleCalibration.nominal(PRESETS[preset], default_robot())
        self._zmq = zmq
        self._socket = zmq.Context.instance().socket(zmq.ROUTER)
        self._socket.setsockopt(zmq.LINGER, 0)
        try:
            self._socket.bind(bind)
        except zmq.ZMQError as exc:
            self._socket.close()
            raise InputError(f"cannot serve on {bind}: {exc}") from None
        self.endpoint = self._socket.getsockopt(zmq.LAST_ENDPOINT).decode()
        self._latest: tuple[float, dict, dict] | None = None
        self._frames: list[dict] | None = None
        self._prompt: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._idle = threading.Event()
        self._idle.set()
        self.served = 0
        self._reader = threading.Thread(target=self._read, daemon=True)

    def _read(self) -> None:
        for frame in self.source.frames():
            if self._stop.is_set():
                return
            if not np.all(frame.valid):
                continue
            pos, quat = self.roles.roles(np.asarray(frame.pos, float),
                                         np.asarray(frame.quat, float))
            with self._lock:
                self._latest = (frame.time, pos, quat)
                if self._frames is not None:
                    self._frames.append({"timestamp": frame.time, **{
                        f"{r}_pose": {"position": pos[r].tolist(),
                                      "quaternion_wxyz": quat[r].tolist()}
                        for r in ROLE_ORDER}})

    def serve(self, duration: float | None = None) -> None:
        """Answer requests until :meth:`stop` (or ``duration`` seconds)."""
        self._reader.start()
        end = None if duration is None else time.monotonic() + duration
        self._idle.clear()
        try:
            while not self._stop.is_set() and (end is None or time.monotonic() < end):
                if not self._socket.poll(50):
                    continue
                frames = self._socket.recv_multipart()
                if len(frames) < 3 or frames[-2] != b"":
                    continue  # not their framing: nothing to answer
                try:
                    reply = self.handle(frames[-1])
                except Exception as exc:  # never die on one message: answer and go on
                    reply = {"code": "internal_error", "message": f"Handler error: {exc!r}"}
                self._socket.send_multipart([frames[0], b"", json.dumps(reply).encode()])
                self.served += 1
        finally:
            self._idle.set()

    def handle(self, payload: bytes) -> dict:
        """One request's response (or error), as their server words them."""
        try:
            request = _decode(payload)
        except HumiError as exc:
            return {"code": "invalid_params", "message": f"Invalid request payload: {exc}"}
        name = request.get("method")
        handler = self.handlers().get(name) if isinstance(name, str) else None
        if handler is None and isinstance(name, str):
            return {"code": "unknown_method", "message": f"Unknown method: {name}"}
        try:
            _, rid, params = _check_request(request)
        except HumiError as exc:
            return {"code": "invalid_params", "message": f"Invalid request payload: {exc}"}
        try:
            return {"id": rid, "result": handler(**params)}
        except (TypeError, HumiError, OSError) as exc:
            return {"code": "internal_error", "message": f"Handler error: {exc}"}

    def handlers(self) -> dict:
        """Their recorder's whole method set (``RawPoseRecorder.get_rpc_handler_map``)."""
        return {"ping": self.ping, "get_pose_data": self.get_pose_data,
                "peak_last": self.peak_last,
                "get_num_recorded_episodes": self.get_num_recorded_episodes,
                "get_current_recording_frame_count": self.get_current_recording_frame_count,
                "start_recording": self.start_recording, "stop_recording": self.stop_recording,
                "delete_last_episode": self.delete_last_episode,
                "is_recording": self.is_recording}

    def ping(self) -> str:
        return "pong"

    def _recordings(self) -> list[Path]:
        """The episode files in ``out``, oldest first by modification time (as theirs)."""
        if self.out is None or not self.out.is_dir():
            return []
        return sorted(self.out.glob("recording_*.json"), key=lambda p: p.stat().st_mtime)

    def get_num_recorded_episodes(self) -> int:
        return len(self._recordings())

    def get_current_recording_frame_count(self) -> int:
        with self._lock:
            return len(self._frames) if self._frames is not None else 0

    def peak_last(self) -> dict | None:
        """The newest episode file and its frame count (None where it cannot be read)."""
        files = self._recordings()
        if not files:
            return None
        try:
            frames: int | None = len(json.loads(files[-1].read_text()).get("episode", []))
        except (OSError, ValueError, AttributeError):
            frames = None
        return {"path": files[-1].as_posix(), "frames": frames}

    def get_pose_data(self) -> dict | None:
        with self._lock:
            if self._latest is None:
                return None
            _, pos, quat = self._latest
            return {"pos": [pos[r].tolist() for r in ROLE_ORDER],
                    "quat_wxyz": [quat[r].tolist() for r in ROLE_ORDER]}

    def is_recording(self) -> bool:
        return self._frames is not None

    def start_recording(self, prompt: str | None = None) -> dict | None:
        with self._lock:
            if self._frames is not None:
                return None
            self._frames, self._prompt = [], prompt
            self._start = time.time()
        return {"status": "ok"}

    def stop_recording(self) -> dict:
        with self._lock:
            frames, self._frames = self._frames, None
        if frames is None:
            return {"status": "not_recording"}
        if not frames or self.out is None:
            return {"status": "no_save"}
        self.out.mkdir(parents=True, exist_ok=True)
        name = datetime.fromtimestamp(self._start).strftime("recording_%Y.%m.%d_%H.%M.%S.%f")
        path = self.out / f"{name}.json"
        payload: dict = {"episode": frames}
        if self._prompt:
            payload["prompt"] = self._prompt
        path.write_text(json.dumps(payload, indent=4))
        return {"path": path.as_posix(), "frames": len(frames),
                "error": continuity_errors(frames) or "All correct!"}

    def delete_last_episode(self, confirm: bool = False) -> None:
        """Delete the newest episode file in ``out`` (as theirs, whoever wrote it)."""
        del confirm
        files = self._recordings()
        if files:
            files[-1].unlink(missing_ok=True)

    def stop(self) -> None:
        self._stop.set()
        stop = getattr(self.source, "stop", None)
        if stop is not None:
            stop()

    def close(self) -> None:
        """Stop serving (from any thread), then release the socket and the source."""
        self.stop()
        self._idle.wait(5.0)  # the serving loop has left the socket
        self._socket.close(linger=0)
        self.source.close()
