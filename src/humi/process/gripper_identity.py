"""Which gripper a camera rides on, from the finger tags it sees (nobody types roles).

A gripper's GoPro sees its own two finger tags at the depth gate's distance in almost every
frame; it may also see the other hand's gripper, but far beyond the gate. So: decode the
first ``seconds`` of the recording, detect ArUco markers in every ``every``-th frame (full
frame, the dictionary of the ArUco config), pose each finger tag (ids ``k·g`` and
``k·g + 1``, ``k`` tags per gripper) and count, per gripper id, the frames in which one of its
finger tags passes the depth gate. The gripper seen in most frames wins if it is seen in at
least ``min_fraction`` of the frames checked and at least twice as often as any other; the
layout then names its hand. As the public HuMI pipeline does (``processing/cv_util.py``),
with the depth gate added.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from humi.bundled import umi_file
from humi.camera import ArucoConfig, FisheyeIntrinsics
from humi.errors import InputError
from humi.process.gripper_layout import GripperLayout
from humi.process.gripper_width import tag_x_depth


@dataclass(frozen=True)
class GripperIdentity:
    role: str | None
    """The hand (None if undecided: see ``reason``)."""
    gripper_id: int | None
    frames_checked: int
    frames_seen: dict[int, int] = field(default_factory=dict)
    """Per gripper id, frames in which one of its finger tags passed the depth gate."""
    reason: str = ""


def identify_gripper(video: str | Path, layout: GripperLayout,
                     aruco: ArucoConfig | None = None,
                     intrinsics: FisheyeIntrinsics | None = None, seconds: float = 10.0,
                     every: int = 3, min_fraction: float = 0.2) -> GripperIdentity:
    """The gripper (and so the hand) whose finger tags ``video`` sees (module docstring)."""
    import av
    import cv2

    video = Path(video)
    aruco = aruco or ArucoConfig.from_umi_yaml(umi_file("aruco_config.yaml"))
    base = intrinsics or FisheyeIntrinsics.from_umi_json(umi_file("gopro_intrinsics_2_7k.json"))
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(aruco.dictionary_object(), params)
    seen: dict[int, int] = {}
    checked = 0
    try:
        with av.open(str(video)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            cam = base.scaled_to(stream.codec_context.width, stream.codec_context.height)
            for index, frame in enumerate(container.decode(stream)):
                if frame.time is not None and frame.time > seconds:
                    break
                if index % every:
                    continue
                checked += 1
                corners, ids, _ = detector.detectMarkers(frame.to_ndarray(format="gray"))
                grippers = set()
                for c, i in zip(corners, [] if ids is None else ids.ravel(), strict=False):
                    g = layout.gripper_of_tag(int(i))
                    if g is None:
                        continue
                    pose = tag_x_depth(cam, layout.tag_size or aruco.size(int(i)),
                                       c.reshape(4, 2))
                    if pose and abs(pose[1] - layout.nominal_depth) <= layout.depth_tolerance:
                        grippers.add(g)
                for g in grippers:
                    seen[g] = seen.get(g, 0) + 1
    except (av.error.FFmpegError, IndexError) as exc:
        raise InputError(f"{video.name}: cannot decode to find its gripper ({exc})") from None
    return _decide(seen, checked, layout, min_fraction)


def _decide(seen: dict[int, int], checked: int, layout: GripperLayout, min_fraction: float
            ) -> GripperIdentity:
    if not checked:
        return GripperIdentity(None, None, 0, seen, "no frame decoded")
    ranked = sorted(seen.items(), key=lambda kv: -kv[1])
    if not ranked or ranked[0][1] < min_fraction * checked:
        best = f" (at most {ranked[0][1]} of {checked} frames)" if ranked else ""
        return GripperIdentity(None, None, checked, seen,
                               f"no gripper's finger tags seen at the depth gate{best}")
    g, count = ranked[0]
    if len(ranked) > 1 and ranked[1][1] * 2 > count:
        return GripperIdentity(None, None, checked, seen,
                               f"grippers {g} and {ranked[1][0]} both seen ({count} and "
                               f"{ranked[1][1]} of {checked} frames)")
    role = layout.role_of_gripper(g)
    if role is None:
        return GripperIdentity(None, g, checked, seen,
                               f"gripper {g} is not in the {layout.name} layout "
                               f"({layout.grippers})")
    return GripperIdentity(role, g, checked, {int(k): int(v) for k, v in seen.items()})

