"""The exported low-level policy's metadata, readable without torch or rsl-rl: what the
robot needs of ``humi export lowlevel``'s ONNX file besides the graph.

The file's ``metadata_props`` hold mjlab's keys (``joint_names``, ``joint_stiffness``,
``joint_damping``, ``default_joint_pos``, ``action_scale``) and ``humi``: the deployment
description as JSON, schema :data:`POLICY_SCHEMA` (written by
:func:`humi.lowlevel.distill.deployment_metadata`), and since the self-contained export,
``robot_model``: the training scene as mesh-free MJCF (``mjcf``), the robot's name prefix
in it (``prefix``) and the control decimation (``decimation``), so that the robot's computer
reads no file of mjlab's (:func:`robot_model`).
"""

from __future__ import annotations

import json
from pathlib import Path

from humi.errors import InputError, MissingDependencyError
from humi.robot.kinematic_model import KinematicModel
from humi.schema import check_schema

POLICY_SCHEMA = "humi.lowlevel_policy/1"


def read_onnx_metadata(path: str | Path) -> dict:
    """The ``humi`` metadata of an exported policy, read by onnxruntime (what the robot has;
    the ``onnx`` package is for exporting)."""
    import onnxruntime as ort

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such policy file")
    try:
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise InputError(f"{path}: not an ONNX model ({exc})") from None
    props = dict(session.get_modelmeta().custom_metadata_map)
    if "humi" not in props:
        raise InputError(f"{path}: an ONNX model without humi metadata (export it with "
                        "`humi export lowlevel`)")
    meta = json.loads(props["humi"])
    check_schema(meta.get("schema"), POLICY_SCHEMA, path, "a humi low-level policy",
                 "export it again with humi export lowlevel")
    return meta


def robot_model(meta: dict) -> KinematicModel:
    """The robot model an exported policy carries; a policy exported before it did falls
    back to humi's G1 from the installed mjlab (an error where mjlab is absent)."""
    carried = meta.get("robot_model")
    if carried is not None:
        return KinematicModel.from_xml(carried["mjcf"], carried["prefix"])
    import importlib.util

    if importlib.util.find_spec("mjlab") is None:
        raise MissingDependencyError("this policy file carries no robot model (it was "
                                     "exported by an "
                        "older humi) and mjlab is not installed here: re-export it with "
                        "`humi export lowlevel`")
    return KinematicModel.from_robot()
