"""The high-level node's cameras: the two gripper GoPros through their UVC capture cards."""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from humi.camera import (
    FisheyeIntrinsics,
    PinholeRectifier,
    PinholeView,
    default_intrinsics,
)
from humi.errors import HumiError, InputError


def prepare_frame(rectify: PinholeRectifier, bgr: np.ndarray) -> np.ndarray:
    """One captured BGR frame (OpenCV's order) as the policy's image: RGB, pinhole view."""
    import cv2

    return rectify(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


class UvcCameras:
    """Two UVC devices (OpenCV), each read in its own thread so the 5 Hz loop always gets
    the newest frame, rectified to the dataset's pinhole view by the same function as
    ``humi process`` (:class:`~humi.camera.PinholeRectifier`; the intrinsics must
    describe the capture's frames: UMI's GoPro 2.7K file scaled to the capture size by
    default, refused for another aspect ratio). ``read`` raises if a camera has delivered
    nothing for ``max_age_s``."""

    def __init__(self, indices: list[int], max_age_s: float = 0.5,
                 intrinsics: FisheyeIntrinsics | None = None,
                 view: PinholeView | None = None) -> None:
        import cv2

        if len(indices) != 2:
            raise InputError(f"two cameras (left, right gripper), not {len(indices)}")
        self._cv2 = cv2
        self.rectify = PinholeRectifier(intrinsics or default_intrinsics(), view)
        self.max_age_s = max_age_s
        self._captures = []
        for i in indices:
            cap = cv2.VideoCapture(i)
            if not cap.isOpened():
                raise InputError(f"camera {i}: cannot open the UVC device")
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            self._captures.append(cap)
        self._frames: list[tuple[float, np.ndarray] | None] = [None, None]
        self._stop = False
        self.error: str | None = None
        self._threads = [threading.Thread(target=self._reader, args=(k,), daemon=True)
                         for k in range(2)]
        for t in self._threads:
            t.start()

    def _reader(self, k: int) -> None:
        import time

        while not self._stop:
            ok, bgr = self._captures[k].read()
            if not ok:
                time.sleep(0.01)
                continue
            try:
                rgb = self.prepare(bgr)
            except HumiError as exc:
                self.error = f"camera {k}: {exc}"
                self._stop = True
                return
            self._frames[k] = (time.monotonic(), rgb)

    def prepare(self, bgr: np.ndarray) -> np.ndarray:
        return prepare_frame(self.rectify, bgr)

    def read(self, t: float | None = None) -> list[np.ndarray]:
        import time

        now = time.monotonic()
        if self.error:
            raise InputError(self.error)
        out = []
        for k, frame in enumerate(self._frames):
            if frame is None or now - frame[0] > self.max_age_s:
                raise InputError(f"camera {k}: no frame for {self.max_age_s} s")
            out.append(frame[1])
        return out

    def close(self) -> None:
        self._stop = True
        for cap in self._captures:
            cap.release()


class SimCameras:
    """The simulated robot's wrist cameras (:class:`humi.deploy.sim.SimulatedG1`), rendered
    in the training data's pinhole view (size and field of view), so the policy sees what
    ``humi process`` gave it. Needs OpenGL (``MUJOCO_GL=egl`` or ``osmesa``).

    In lock step (``humi eval hierarchy --highlevel``) they render the simulation that runs
    the robot; beside a running robot (``humi deploy highlevel --cameras sim``) they render a
    local mirror posed from the newest robot state (:meth:`mirror`): no images cross the
    network."""

    def __init__(self, sim, view: PinholeView | None = None,
                 latest_state: Callable[[], object] | None = None) -> None:
        self.sim = sim
        self.view = view or PinholeView()
        self.latest_state = latest_state

    @classmethod
    def mirror(cls, latest_state: Callable[[], object], view: PinholeView | None = None
               ) -> SimCameras:
        """A mirror G1 posed from ``latest_state()`` (the high-level node's newest state)."""
        from humi.deploy.sim import SimulatedG1
        from humi.robot import default_robot

        return cls(SimulatedG1(list(default_robot().joint_names)), view, latest_state)

    def read(self, t: float | None = None) -> list[np.ndarray]:
        if self.latest_state is not None:
            state = self.latest_state()
            if state is None:
                raise InputError("no robot state yet to render the simulated cameras from")
            self.sim.set_pose(state)
        return self.sim.wrist_images(self.view.size, self.view.fov_deg)
