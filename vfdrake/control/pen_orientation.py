"""6-DOF drawing (thesis 5.2, future work): the pen turned toward the estimated board normal.

"The constrained visual servoing could be modified ... to full 6DOF servoing. The orientation of
the gripper would then be changed during the drawing, where the reference could be for instance
the estimated normal vector of the planar constraint." The translational part of the screw stays
the plane-constrained IBVS (eqs. 2.21-2.25) and the force loop (2.47-2.49); the angular part is a
proportional law that turns the pen axis toward the estimated normal ``-n(p_hat)`` (the pen points
into the board), rate limited. The pen turns about its tip (the contact point): the screw is
formed at the tip and then referred to the tool origin the trajectory block integrates.

The tracked marker is not the tip: when the pen turns about the tip the marker moves by
``(R_BG - R_BG_nominal) w_G`` (``w_G`` the tip-to-marker vector while pressing, in the tool frame),
and so do the images the references were planned for (the nominal drawing orientation). The
references are shifted by that displacement (:func:`shift_image_references`), so that the image
error is the tip's error whatever the pen's orientation: a pure rotation about the tip leaves it
unchanged and the translational servo does not fight the rotation.

Plain numpy; no Drake.
"""
from __future__ import annotations

import numpy as np

from .plane_rls import plane_normal

__all__ = ["ORIENTATION_MODES", "pen_axis_B", "rotation_vector_between", "normal_alignment_rate",
           "screw_about_tip_at_reference", "marker_shift_B", "shift_image_references", "pen_tilt_deg",
           "tool_weight_change_S"]

#: ``DrawOptions.orientation``: "fixed" keeps the drawing orientation (the thesis, 3-DOF
#: translation); "normal" turns the pen toward the estimated board normal (6-DOF).
ORIENTATION_MODES = ("fixed", "normal")


def _unit(v, name):
    v = np.asarray(v, dtype=float).reshape(3)
    norm = np.linalg.norm(v)
    if not np.all(np.isfinite(v)) or norm < 1e-12:
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v.tolist()}")
    return v / norm


def pen_axis_B(R_BG, pen_axis_G):
    """The pen's axis (unit, toward the tip) in the base frame, (3,), from the tool orientation
    ``R_BG`` (3, 3; forward kinematics of the measured joints) and the axis in G (3,)."""
    return np.asarray(R_BG, dtype=float).reshape(3, 3) @ _unit(pen_axis_G, "pen_axis_G")


def rotation_vector_between(a, b):
    """The rotation vector (3,: unit axis times angle, rad) of the shortest rotation that takes
    the direction ``a`` to ``b`` (both (3,), any length > 0); no component along ``a`` (the roll
    about the pen's own axis is left as it is). Antiparallel directions have no unique axis: one
    perpendicular to ``a`` is chosen."""
    a, b = _unit(a, "a"), _unit(b, "b")
    cross = np.cross(a, b)
    s, c = np.linalg.norm(cross), float(a @ b)
    angle = float(np.arctan2(s, c))
    if s < 1e-12:
        if c > 0:
            return np.zeros(3)
        helper = np.eye(3)[int(np.argmin(np.abs(a)))]
        axis = np.cross(a, helper)
        return np.pi * axis / np.linalg.norm(axis)
    return angle * cross / s


def normal_alignment_rate(R_BG, pen_axis_G, p_hat, gain, max_rate):
    """Angular velocity (3, rad/s, base frame) that turns the pen axis toward the estimated board
    normal: ``omega = K_w theta u``, ``theta u`` the rotation from the pen axis to ``-n(p_hat)``,
    its norm limited to ``max_rate``.

    Parameters
    ----------
    R_BG : array_like, shape (3, 3)
        Tool orientation from the forward kinematics of the measured joints.
    pen_axis_G : array_like, shape (3,)
        The pen's axis toward the tip in the tool frame.
    p_hat : array_like, (p1, p2[, p4])
        Plane estimate Z = p1 X + p2 Y + p4 (eqs. 2.50-2.51).
    gain : float
        K_w, 1/s (>= 0).
    max_rate : float
        rad/s (> 0; inf: no limit).
    """
    if not np.isfinite(gain) or gain < 0:
        raise ValueError(f"orientation gain must be finite and >= 0, got {gain}")
    if not max_rate > 0:
        raise ValueError(f"orientation rate limit must be > 0 rad/s, got {max_rate}")
    p = np.asarray(p_hat, dtype=float).reshape(-1)
    if p.size < 2 or not np.all(np.isfinite(p[:2])):
        raise ValueError(f"plane estimate p_hat must have finite p1, p2, got {p.tolist()}")
    error = rotation_vector_between(pen_axis_B(R_BG, pen_axis_G), -plane_normal(p[:2]))
    omega = float(gain) * error
    rate = np.linalg.norm(omega)
    return omega * (max_rate / rate) if rate > max_rate else omega


def screw_about_tip_at_reference(v_tip_B, omega_B, p_B_tip, p_B_reference):
    """The screw ``[v (3) m/s; omega (3) rad/s]`` referred to ``p_B_reference`` (the tool origin)
    from the tip's velocity and the angular velocity: ``v_R = v_T + omega x (p_R - p_T)`` (a turn
    about the tip leaves the tip where it is)."""
    omega = np.asarray(omega_B, dtype=float).reshape(3)
    lever = np.asarray(p_B_reference, dtype=float).reshape(3) - np.asarray(p_B_tip, dtype=float).reshape(3)
    return np.concatenate([np.asarray(v_tip_B, dtype=float).reshape(3) + np.cross(omega, lever), omega])


def marker_shift_B(R_BG, R_BG_nominal, marker_from_tip_G):
    """How far the marker sits (base frame, m, (3,)) from where the nominal orientation puts it,
    the tip fixed: ``(R_BG - R_BG_nominal) w_G``, ``w_G`` (3,) the tip-to-marker vector in G."""
    w = np.asarray(marker_from_tip_G, dtype=float).reshape(3)
    return (np.asarray(R_BG, float).reshape(3, 3) - np.asarray(R_BG_nominal, float).reshape(3, 3)) @ w


def shift_image_references(cameras, triangulator, references_cam1, references_cam2, shift_B):
    """The image references of the points ``shift_B`` away from those of the given references.

    Each stereo pair of references (one point per row) is triangulated with the calibration,
    moved by ``shift_B`` (3,) and projected again (exact, no linearisation).

    Parameters
    ----------
    cameras : vfdrake.control.image_jacobian.StereoCameras
    triangulator : vfdrake.vision.triangulation.StereoTriangulator
        Of the same calibration.
    references_cam1, references_cam2 : array_like, shape (n, 2)
        px; rows with a non-finite entry are returned unchanged.
    shift_B : array_like, shape (3,)

    Returns
    -------
    (numpy.ndarray (n, 2), numpy.ndarray (n, 2))
    """
    y1 = np.atleast_2d(np.asarray(references_cam1, dtype=float)).reshape(-1, 2).copy()
    y2 = np.atleast_2d(np.asarray(references_cam2, dtype=float)).reshape(-1, 2).copy()
    if y1.shape != y2.shape:
        raise ValueError(f"shift_image_references needs paired references, got {y1.shape} and {y2.shape}")
    ok = np.all(np.isfinite(y1), axis=1) & np.all(np.isfinite(y2), axis=1)
    if ok.any():
        p_B = triangulator.triangulate(y1[ok], y2[ok], reprojection=False).p_W
        uv1, uv2 = cameras.project(p_B + np.asarray(shift_B, dtype=float).reshape(1, 3))
        y1[ok], y2[ok] = uv1, uv2
    return y1, y2


def pen_tilt_deg(pen_axis, normal):
    """Angle (deg) between a pen axis (toward the tip) and the inward normal ``-normal`` of a
    board (evaluation: with the plant's true poses)."""
    a, n = _unit(pen_axis, "pen_axis"), _unit(normal, "normal")
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, -n)), float(a @ -n))))


def tool_weight_change_S(R_BS, R_BS_tare, mass_kg, g_B=(0.0, 0.0, -9.81)):
    """How much the tool's weight in the F/T sensor frame has changed since the tare, N, (3,):
    ``m (R_BS^T - R_BS_tare^T) g_B``. A sensor tared with the tool at ``R_BS_tare`` reads the
    environment's force plus this (the tared offset is the weight at the tare's orientation);
    the 6-DOF drawing turns the tool after the tare (10 deg on a 10 deg board: ~0.03 m g along
    the normal, 0.2 N for this tool). Subtracting it is the usual tool-load compensation with a
    known tool mass."""
    g = np.asarray(g_B, dtype=float).reshape(3)
    R, R0 = np.asarray(R_BS, float).reshape(3, 3), np.asarray(R_BS_tare, float).reshape(3, 3)
    return float(mass_kg) * (R.T @ g - R0.T @ g)
