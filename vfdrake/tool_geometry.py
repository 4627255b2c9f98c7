"""Tool-side geometry of the default models: gripper dots, pen features, grasp and drawing poses.

Plain numpy (no Drake): reads the ``features.yaml`` files that ``models/generate_models.py``
writes next to the gripper and pen models.
"""
from __future__ import annotations

import functools

import numpy as np
import yaml

from .scenario import resolve_model_path

__all__ = ["marker_offset_while_pressing", "marker_points_at_dots", "features", "gripper_dots_G", "pen_dots_P", "pen_tip_rest_P", "pen_marker_P", "marker_in_tool_frame",
           "X_PG_grasp", "tip_in_tool_frame",
           "R_WG_pointing_down", "R_WG_drawing", "tool_pose_for_tip"]


@functools.lru_cache(maxsize=None)
def features(name):
    """The dict of ``models/<name>/features.yaml``."""
    path = resolve_model_path(f"{name}/features.yaml")
    if not path.is_file():
        raise FileNotFoundError(f"model features file not found: {path} (run models/generate_models.py)")
    return yaml.safe_load(path.read_text())


def gripper_dots_G():
    """The four gripper dot centres in the tool frame G, (4, 3) metres."""
    return np.asarray(features("gripper")["dots_in_tool_frame"], dtype=float)


def pen_dots_P():
    """The four pen dot centres (top face) in the pen frame P, (4, 3) metres."""
    return np.asarray(features("pen")["dots_top_face"], dtype=float)


def pen_tip_rest_P():
    """Centre of the pen's tip sphere at rest, pen frame, (3,) metres."""
    return np.asarray(features("pen")["tip_rest_centre"], dtype=float)


def pen_marker_P():
    """Centre of the pen's dark tracking marker (bottom face, near the nib), pen frame, (3,)."""
    return np.asarray(features("pen")["marker_centre"], dtype=float)


def marker_in_tool_frame():
    """The tracking marker's centre in G when the pen is held in the aligned grasp, (3,)."""
    X_GP = np.linalg.inv(X_PG_grasp())
    return X_GP[:3, :3] @ pen_marker_P() + X_GP[:3, 3]


def X_PG_grasp():
    """Aligned grasp X_PG (4, 4): tool frame G in the pen frame P (thesis 2.3, T_g^o).

    G at the pen's grasp point with x_G = x_P (tip ahead), y_G = -y_P, z_G = -z_P: the gripper
    points down onto the pen's top face and the jaws close across its width.
    """
    X = np.eye(4)
    X[:3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:3, 3] = features("pen")["grasp_point"]
    return X


def tip_in_tool_frame():
    """Tip sphere centre in G when the pen is held in the aligned grasp, (3,)."""
    X_GP = np.linalg.inv(X_PG_grasp())
    return X_GP[:3, :3] @ pen_tip_rest_P() + X_GP[:3, 3]


def R_WG_pointing_down(yaw=0.0):
    """Tool orientation pointing straight down (z_G = -z_W); yaw 0 has x_G = -x_W (thesis 2.20)."""
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def R_WG_drawing():
    """Tool orientation for drawing: the held pen points down (x_G = -z_W), z_G = +x_W."""
    return np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def tool_pose_for_tip(p_W_tip, R_WG):
    """Tool pose X_WG (4, 4) that puts the held pen's tip centre at p_W_tip with orientation R_WG."""
    X = np.eye(4)
    X[:3, :3] = R_WG
    X[:3, 3] = np.asarray(p_W_tip, dtype=float) - R_WG @ tip_in_tool_frame()
    return X


def marker_offset_while_pressing(R_BG, compression_m):
    """Vector from the pen tip's centre to the tracked marker (base frame, m) while the tip
    spring is compressed by ``compression_m`` (F_r / k_z): the pen body, and its marker, sit
    that much closer to the board along the pen axis. ``R_BG`` (3, 3): the tool orientation."""
    R_BG = np.asarray(R_BG, dtype=float)
    axis_B = R_BG @ (tip_in_tool_frame() - marker_in_tool_frame())
    axis_B /= np.linalg.norm(axis_B)
    return R_BG @ (marker_in_tool_frame() - tip_in_tool_frame()) + float(compression_m) * axis_B


def marker_points_at_dots(dots_B, normal_B, tip_radius, marker_offset_B, lift_m=0.0):
    """Where the tracked marker is (N, 3, base frame) with the tip touching each dot (N, 3) of a
    board of unit normal ``normal_B``, or ``lift_m`` above it: dot + (r + lift) n + offset, with
    the offset from :func:`marker_offset_while_pressing`."""
    dots_B = np.atleast_2d(np.asarray(dots_B, dtype=float))
    return dots_B + (float(tip_radius) + float(lift_m)) * np.asarray(normal_B, float) + \
        np.asarray(marker_offset_B, float)
