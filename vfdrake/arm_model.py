"""The plant's arm with a kinematic error: a real arm's absolute accuracy (issue 15).

The controller always uses the nominal kinematics (:class:`vfdrake.kinematics.ArmKinematics`:
d1 = 0.75, a2 = 0.71, a3 = 0.125, d4 = 0.85, d6 = 0.10 m; thesis 1.2, eq. 2.30). The plant is
built from ``models/irb2000/irb2000.urdf`` with its joint origins moved by the scenario's
``robot.link_length_error_m`` ([d1, a2, a3, d4, d6], m) and turned about their axes by
``robot.joint_offset_error_deg`` (each joint's zero: the angle the encoder reads when the link
is at the nominal zero is off by that much). Plain XML, no Drake.

Published figures for arms of this class: an ISO 9283 pose repeatability of 0.1 mm and an absolute
accuracy, uncalibrated, of about 1-3 mm at the tool (a few tenths of a millimetre per link length
and a few hundredths of a degree per joint zero); these are the sizes of
``models/scenarios/default.yaml``.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree

import numpy as np

__all__ = ["arm_model_with_error", "LINK_LENGTH_ORIGINS"]

#: Where each nominal length of :class:`~vfdrake.kinematics.ArmKinematics` sits in the URDF:
#: (joint whose origin holds it, coordinate index of the origin's xyz).
LINK_LENGTH_ORIGINS = {"d1": ("joint2", 2), "a2": ("joint3", 2), "a3": ("joint4", 2), "d4": ("joint4", 0),
                       "d6": ("flange_weld", 0)}
_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")


def _floats(text):
    return [float(v) for v in text.split()]


def _text(values):
    return " ".join(repr(float(v)) for v in values)


def arm_model_with_error(urdf_path, link_length_error_m=(), joint_offset_error_deg=()):
    """The arm's URDF text with a kinematic error.

    Parameters
    ----------
    urdf_path : path
        The nominal arm (``models/irb2000/irb2000.urdf``).
    link_length_error_m : sequence of 5 floats or empty
        Errors of [d1, a2, a3, d4, d6], m.
    joint_offset_error_deg : sequence of 6 floats or empty
        Zero offsets of joints 1-6, deg: the child link is turned by this about the joint axis
        at the joint angle 0 (the joint origins of the nominal model carry no rotation).

    Returns
    -------
    str
        URDF text for ``Parser.AddModelsFromString(text, "urdf")``.

    Raises
    ------
    ValueError
        A joint the error refers to is missing, or its origin is rotated (the offset would not
        be about the joint axis).
    """
    tree = ElementTree.parse(str(urdf_path))
    joints = {j.get("name"): j for j in tree.getroot().findall("joint")}       # not the transmissions' joints
    for (name, (joint, index)), error in zip(LINK_LENGTH_ORIGINS.items(), link_length_error_m):
        if joint not in joints:
            raise ValueError(f"{urdf_path}: no joint '{joint}' for the error of {name}")
        origin = joints[joint].find("origin")
        xyz = _floats(origin.get("xyz", "0 0 0"))
        xyz[index] += float(error)
        origin.set("xyz", _text(xyz))
    for joint, offset_deg in zip(_JOINTS, joint_offset_error_deg):
        if joint not in joints:
            raise ValueError(f"{urdf_path}: no joint '{joint}' for its zero offset")
        element = joints[joint]
        origin = element.find("origin")
        rpy = np.array(_floats(origin.get("rpy", "0 0 0")))
        if np.any(np.abs(rpy) > 1e-12):
            raise ValueError(f"{urdf_path}: joint '{joint}' has a rotated origin; its zero offset is not supported")
        axis = np.array(_floats(element.find("axis").get("xyz")))
        principal = int(np.argmax(np.abs(axis)))
        if not np.isclose(abs(axis[principal]), 1.0) or np.count_nonzero(np.abs(axis) > 1e-12) != 1:
            raise ValueError(f"{urdf_path}: joint '{joint}' does not turn about a coordinate axis")
        rpy[principal] = math.radians(float(offset_deg)) * float(np.sign(axis[principal]))
        origin.set("rpy", _text(rpy))
    return ElementTree.tostring(tree.getroot(), encoding="unicode")
