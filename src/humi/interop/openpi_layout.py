r"""The public HuMI pipeline's LeRobot layout for openpi (pi0.5) training: what their
``openpi4OpenHLM/examples/unitree_g1/convert_g1_data_to_lerobot_multi.py`` makes of a
``final_data`` folder, and what their ``openpi/policies/g1_policy.py`` (``G1Inputs``) reads.
``humi export lerobot DATASET_DIR --layout openhlm --out DIR`` writes it directly from a
``humi process`` dataset, with the values of ``humi export openhlm``
(:mod:`humi.interop.openhlm_export`: 30 Hz, the 0.2 s delay, the 0.7 hand threshold).

Features (their converter's ``features``, ``dtype`` ``image`` for every camera):

* ``head_image_left``: black, (224, 224, 3) (their converter's placeholder where an episode
  has no head camera; ``G1Inputs`` masks an all-zero image out);
* ``left_wrist_image``, ``right_wrist_image``: (224, 224, 3), the wrist cameras through
  :func:`resize_with_pad` (already 224 × 224 in a default humi dataset: unchanged);
* ``state`` (float32, 34), ``names`` ``["state"]``: with :math:`b` their ``state_body``
  (root roll, pitch, yaw rate, then the 29 joints in MJCF order: legs 6 + 6, waist 3,
  arms 7 + 7) and :math:`h` the hand fractions,

  .. math::
     [\,b_{18:25},\ h_l,\ b_{25:32},\ h_r,\ b_{3:9},\ b_{9:15},\ b_{15:18},\ b_{0:3}\,]

  (arms and hands, legs, waist, root);
* ``actions`` (float32, 34), ``names`` ``["actions"]``: the same layout from
  ``action_body`` and the binary ``action_hand_*``;
* the episode's prompt as its task (their ``text.goal``); ``robot_type`` ``unitree_g1``;
  30 fps.

The one difference from their converter run on ``humi export openhlm``: their images have
been through that export's ``mp4v`` video, these come straight from the dataset.
"""

from __future__ import annotations

import numpy as np

from humi.interop.openhlm_export import Rows

IMAGE_SIZE = (224, 224)
"""Their converter's ``target_height, target_width``."""
HEAD_IMAGE = "head_image_left"
WRIST_IMAGES = {"left_wrist_image": "camera0_rgb", "right_wrist_image": "camera1_rgb"}
"""Their LeRobot image feature to humi's camera array (camera0 is the left gripper's)."""
STATE_DIM = 34
STATE_SLICES = (("arm_left", slice(18, 25)), ("hand_left", None),
                ("arm_right", slice(25, 32)), ("hand_right", None),
                ("leg_left", slice(3, 9)), ("leg_right", slice(9, 15)),
                ("waist", slice(15, 18)), ("root", slice(0, 3)))
"""The 34 values, in order: a slice of the 32 ``*_body`` values, or a hand."""


def features() -> dict:
    """Their converter's LeRobot feature specification."""
    image = {"dtype": "image", "shape": (*IMAGE_SIZE, 3),
             "names": ["height", "width", "channel"]}
    return {HEAD_IMAGE: dict(image), **{name: dict(image) for name in WRIST_IMAGES},
            "state": {"dtype": "float32", "shape": (STATE_DIM,), "names": ["state"]},
            "actions": {"dtype": "float32", "shape": (STATE_DIM,), "names": ["actions"]}}


def openpi_vectors(body: np.ndarray, hands: dict[str, np.ndarray]) -> np.ndarray:
    """``(N, 34)`` float32 from ``(N, 32)`` ``*_body`` rows and the two hands' ``(N,)``."""
    parts = [hands[name.removeprefix("hand_")][:, None] if part is None else body[:, part]
             for name, part in STATE_SLICES]
    return np.concatenate(parts, axis=1).astype(np.float32)


def state_and_actions(rows: Rows) -> tuple[np.ndarray, np.ndarray]:
    """The episode's ``state`` and ``actions``, ``(N, 34)`` each."""
    return (openpi_vectors(rows.state_body, rows.state_hand),
            openpi_vectors(rows.action_body, rows.action_hand))


def resize_with_pad(image: np.ndarray, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    r"""``image`` (H, W, 3) uint8 scaled by :math:`1 / \max(W / w, H / h)` (PIL bilinear,
    sizes truncated) and centred on a black ``size`` = (h, w) canvas, as their converter
    (``tf.image.resize_with_pad``); returned as is when it is already ``size``."""
    from PIL import Image

    height, width = size
    if image.shape[:2] == (height, width):
        return image
    picture = Image.fromarray(np.ascontiguousarray(image))
    ratio = max(picture.width / width, picture.height / height)
    scaled = picture.resize((int(picture.width / ratio), int(picture.height / ratio)),
                            resample=Image.BILINEAR)
    canvas = Image.new(scaled.mode, (width, height), 0)
    canvas.paste(scaled, (max(0, int((width - scaled.width) / 2)),
                          max(0, int((height - scaled.height) / 2))))
    return np.asarray(canvas)
