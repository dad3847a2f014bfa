"""BVH parsing and forward kinematics on files the tests write themselves."""

import numpy as np
import pytest

from humi.capture import SKELETON_FAMILIES, BVHSource, detect_mapping, read_bvh
from humi.errors import HumiError

CHAIN = """HIERARCHY
ROOT Hips
{
  OFFSET 0 10 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 2 0 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.5
0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 0
0 0 0 0 0 0 0 90 0
"""


def write(tmp_path, text, name="clip.bvh", newline="\n"):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_parse_and_forward_kinematics(tmp_path, newline):
    clip = read_bvh(write(tmp_path, CHAIN, newline=newline))
    assert clip.joint_names == ("Hips", "Arm")
    assert clip.num_frames == 3 and clip.fps == pytest.approx(2.0)
    np.testing.assert_allclose(clip.joints[1].end_site, [2, 0, 0])
    pos, _ = clip.forward_kinematics()
    # Root OFFSET is added to the position channels.
    np.testing.assert_allclose(pos[0, 0], [0, 10, 0])
    np.testing.assert_allclose(pos[1, 0], [1, 12, 3])
    # 90 degrees about Z at the root turns the arm's +x offset into +y.
    np.testing.assert_allclose(pos[1, 1], [1, 13, 3], atol=1e-12)
    # Rotating the arm itself does not move its own origin.
    np.testing.assert_allclose(pos[2, 1], [1, 10, 0], atol=1e-12)
    np.testing.assert_allclose(clip.rest_positions(), [[0, 10, 0], [1, 10, 0]])


def test_mixed_line_endings(tmp_path):
    text = CHAIN.replace("\n", "\r\n", 5)
    assert read_bvh(write(tmp_path, text)).num_frames == 3


@pytest.mark.parametrize(
    "text, message",
    [
        (CHAIN.rsplit("\n", 2)[0] + "\n", "truncated: declares 3 frames but holds 2"),
        (CHAIN.replace("0 0 0 0 0 0 0 90 0", "0 0 0 0 0 0 0 90"), "has 8 values"),
        (CHAIN.split("MOTION")[0], "no MOTION section"),
        (CHAIN.replace("OFFSET 1 0 0", "OFFSET 1 zero 0"), "expected a number"),
        (
            CHAIN.replace(
                "Zrotation Yrotation Xrotation\n    End", "Zrotation Yrotation Wrotation\n    End"
            ),
            "unknown channel",
        ),
        ("hello\nMOTION\n", "does not start with HIERARCHY"),
        (CHAIN.replace("Frame Time: 0.5", "Frame Time: 0"), "positive frame time"),
        (CHAIN.replace("0 0 0 0 0 0 0 90 0", "0 0 0 0 0 0 0 nan 0"), "NaN"),
    ],
)
def test_bad_files_raise_one_clear_error(tmp_path, text, message):
    with pytest.raises(HumiError, match=message):
        read_bvh(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(HumiError, match="no such file"):
        read_bvh(tmp_path / "none.bvh")


def test_skeleton_without_mapped_joints(tmp_path):
    clip = read_bvh(write(tmp_path, CHAIN))
    with pytest.raises(HumiError, match="lacks the hips, hands and feet"):
        detect_mapping(clip)
    with pytest.raises(HumiError, match="lacks the hips"):
        BVHSource(write(tmp_path, CHAIN, "b.bvh"))


def test_every_family_names_distinct_joints():
    for mapping in SKELETON_FAMILIES.values():
        joints = list(mapping.joints().values())
        assert len(set(joints)) == len(joints) == 11
