"""Cartesian error of a stereo servo caused by image errors (thesis 2.3 "Error analysis", 2.40-2.44).

Plain numpy, no Drake import.

The simplified rig of thesis Figure 2.3: two identical cameras with focal length ``f`` (px),
parallel optical axes along +Z, a baseline ``b`` (m) along X, and the origin O midway between
them (camera 1 at X = -b/2, camera 2 at X = +b/2). A point (X, Y, Z) projects to (eqs. 2.40-2.41)
``u1 = f (X + b/2) / Z``, ``u2 = f (X - b/2) / Z``, ``v1 = v2 = f Y / Z`` (principal points at 0).
If the servo converges with image errors (du1, dv1, du2), it converges to the point
``(X + dX, Y + dY, Z + dZ)`` solving the linear 3x3 system after eq. (2.43); to first order
(eq. 2.44, at X = 0)::

    dZ ~ (du2 - du1) Z^2 / (f b),    dX ~ (du1 + du2) Z / (2 f)      (and dY ~ dv1 Z / f)
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "project_simplified_rig", "exact_position_error", "first_order_position_error",
    "worst_case_position_error", "PositionErrorRms", "predicted_rms_position_error",
    "monte_carlo_position_error",
]


def _vertical_focal_length(focal_length, focal_length_v):
    return float(focal_length) if focal_length_v is None else float(focal_length_v)


def project_simplified_rig(point, baseline, focal_length, focal_length_v=None):
    """Image coordinates (u1, v1, u2, v2), px, of a point (X, Y, Z) in the simplified rig (2.40-2.41).

    ``focal_length_v`` (px) is the vertical focal length for cameras with non-square pixels
    (default: ``focal_length``, the thesis's single f).
    """
    X, Y, Z = np.asarray(point, dtype=float).reshape(3)
    if not Z > 0.0:
        raise ValueError(f"point must be in front of the cameras (Z > 0), got Z = {Z}")
    f, b = float(focal_length), float(baseline)
    fv = _vertical_focal_length(focal_length, focal_length_v)
    return np.array([f * (X + b / 2) / Z, fv * Y / Z, f * (X - b / 2) / Z, fv * Y / Z])


def exact_position_error(point, du1, dv1, du2, baseline, focal_length, focal_length_v=None):
    """Exact Cartesian error (dX, dY, dZ), m, for image errors (du1, dv1, du2), px.

    Solves the thesis's 3x3 linear system (after eq. 2.43, rows from the u1, v1 and u2 equations
    of eqs. 2.42-2.43; the v2 equation is dropped as the thesis does) with ``numpy.linalg.solve``.

    Parameters
    ----------
    point : array_like, shape (3,)
        Desired end point (X, Y, Z), m, in the rig frame O.
    du1, dv1, du2 : float
        Image errors, px.
    baseline : float
        b, m.
    focal_length : float
        f, px.
    focal_length_v : float, optional
        Vertical focal length, px (default ``focal_length``); the v row uses it.

    Returns
    -------
    numpy.ndarray, shape (3,)
    """
    X, Y, Z = np.asarray(point, dtype=float).reshape(3)
    f, b = float(focal_length), float(baseline)
    fv = _vertical_focal_length(focal_length, focal_length_v)
    u1, v1, u2, _ = project_simplified_rig((X, Y, Z), b, f, fv)
    A = np.array([[-f, 0.0, u1 + du1],
                  [0.0, -fv, v1 + dv1],
                  [-f, 0.0, u2 + du2]])
    rhs = np.array([(b / 2 + X) * f - (u1 + du1) * Z,
                    Y * fv - (v1 + dv1) * Z,
                    (-b / 2 + X) * f - (u2 + du2) * Z])
    return np.linalg.solve(A, rhs)


def first_order_position_error(du1, du2, distance, baseline, focal_length, dv1=0.0,
                               focal_length_v=None):
    """First-order errors (dX, dY, dZ), m, of eq. (2.44) (point on the axis, X = Y = 0).

    Parameters
    ----------
    du1, du2, dv1 : float or array_like
        Image errors, px.
    distance : float
        Z, m.
    baseline : float
        b, m.
    focal_length : float
        f, px.
    focal_length_v : float, optional
        Vertical focal length, px, for dY (default ``focal_length``).

    Returns
    -------
    tuple of (dX, dY, dZ)
    """
    Z, f, b = float(distance), float(focal_length), float(baseline)
    fv = _vertical_focal_length(focal_length, focal_length_v)
    du1 = np.asarray(du1, dtype=float)
    du2 = np.asarray(du2, dtype=float)
    dX = (du1 + du2) * Z / (2.0 * f)
    dY = np.asarray(dv1, dtype=float) * Z / fv
    dZ = (du2 - du1) * Z ** 2 / (f * b)
    return dX, dY, dZ


def worst_case_position_error(du_max, distance, baseline, focal_length):
    """Worst case |dX| and |dZ| (m) of eq. (2.44) for image errors bounded by ``du_max`` px.

    ``|dX|`` peaks at ``du1 = du2 = du_max``: ``du_max Z / f``; ``|dZ|`` at
    ``du2 = -du1 = du_max``: ``2 du_max Z^2 / (f b)``.

    Returns
    -------
    tuple of (dX_max, dZ_max)
    """
    dX, _, _ = first_order_position_error(du_max, du_max, distance, baseline, focal_length)
    _, _, dZ = first_order_position_error(-du_max, du_max, distance, baseline, focal_length)
    return float(abs(dX)), float(abs(dZ))


class PositionErrorRms(NamedTuple):
    """RMS Cartesian errors, m."""

    dX: float
    dY: float
    dZ: float


def predicted_rms_position_error(sigma_px, distance, baseline, focal_length, focal_length_v=None):
    """RMS dX, dY, dZ (m) predicted by eq. (2.44) for independent image errors of std ``sigma_px``.

    With du1, du2, dv1 independent, zero mean, std sigma:
    ``rms dX = sigma Z / (sqrt(2) f)``, ``rms dY = sigma Z / f_v``,
    ``rms dZ = sqrt(2) sigma Z^2 / (f b)`` (``f_v = focal_length_v``, default f).
    """
    Z, f, b, s = float(distance), float(focal_length), float(baseline), float(sigma_px)
    fv = _vertical_focal_length(focal_length, focal_length_v)
    return PositionErrorRms(float(s * Z / (np.sqrt(2.0) * f)), float(s * Z / fv),
                            float(np.sqrt(2.0) * s * Z ** 2 / (f * b)))


def monte_carlo_position_error(sigma_px, distance, baseline, focal_length, n_samples=2000,
                               seed=0, point=None):
    """RMS dX, dY, dZ (m) of the exact solve over Gaussian image errors (seeded).

    Parameters
    ----------
    point : array_like, shape (3,), optional
        Desired point; default (0, 0, distance).
    """
    rng = np.random.default_rng(seed)
    point = np.array([0.0, 0.0, distance]) if point is None else np.asarray(point, dtype=float)
    errors = rng.normal(0.0, sigma_px, size=(n_samples, 3))
    deltas = np.array([exact_position_error(point, e[0], e[1], e[2], baseline, focal_length)
                       for e in errors])
    rms = np.sqrt(np.mean(deltas ** 2, axis=0))
    return PositionErrorRms(float(rms[0]), float(rms[1]), float(rms[2]))
