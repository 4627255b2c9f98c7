"""What the views of a calibration determine: corner coverage and undetermined lens coefficients.

The lens distortion grows with the distance from the principal point, so it is determined only
where the corners are: on the thesis geometry the corners cover u 91-226, v 60-178 of a 320x240
image, where k1 and k2 trade off (issue 17). :func:`corner_coverage` reports, per camera, the
fraction of the image the detected corners cover (their convex hull's area over the image's) and
their u, v ranges; :func:`undetermined_distortion_warnings` names every estimated distortion
coefficient that the data cannot tell from 0: its magnitude is below
:data:`UNDETERMINED_BELOW_STD` standard deviations (which includes every coefficient whose std
exceeds its magnitude). Two, not one: an undetermined coefficient whose true value is 0 comes out
beyond one std a third of the time (k2 came out -56 +- 33 on the thesis geometry with no
distortion, k2 -296 +- 157 and k3 21316 +- 11691 with all five free), beyond two std one time in 20.
Plain numpy/scipy, no Drake.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from .bundle import DISTORTION_NAMES
from .observations import CalibrationObservations

__all__ = ["UNDETERMINED_BELOW_STD", "corner_coverage", "coverage_summary", "undetermined_distortion_warnings"]

#: A distortion coefficient within this many standard deviations of 0 is reported as undetermined.
UNDETERMINED_BELOW_STD = 2.0


def corner_coverage(observations: CalibrationObservations):
    """Per camera, how much of the image the detected corners of all views cover.

    Parameters
    ----------
    observations : CalibrationObservations

    Returns
    -------
    dict
        Keyed by camera name, each ``{"hull_fraction": float, "u_range_px": [min, max],
        "v_range_px": [min, max], "corners": int}``: the convex hull of every detected corner
        (pixels) over the image area ``width * height`` (0 when fewer than 3 corners or all on a
        line), and the extreme corner coordinates (NaN without corners).
    """
    width, height = observations.image_size
    valid = observations.valid_mask()
    coverage = {}
    for k, name in enumerate(observations.camera_names):
        uv = observations.image_points[k][valid[k]].reshape(-1, 2)
        fraction = 0.0
        if len(uv) >= 3:
            try:
                fraction = float(ConvexHull(uv).volume) / float(width * height)  # 2-D "volume" is the area
            except QhullError:  # collinear corners: no area
                fraction = 0.0
        ranges = ([float(uv[:, c].min()), float(uv[:, c].max())] if len(uv) else [math.nan, math.nan]
                  for c in (0, 1))
        u_range, v_range = ranges
        coverage[name] = {"hull_fraction": fraction, "u_range_px": u_range, "v_range_px": v_range,
                          "corners": int(len(uv))}
    return coverage


def coverage_summary(coverage, image_size):
    """One line per camera: ``cam1: corners cover 62 % of the 640x480 image (u 21-611, v 17-463 px)``."""
    width, height = image_size
    return [f"{name}: corners cover {100 * c['hull_fraction']:.0f} % of the {width}x{height} image "
            f"(u {c['u_range_px'][0]:.0f}-{c['u_range_px'][1]:.0f}, v {c['v_range_px'][0]:.0f}-"
            f"{c['v_range_px'][1]:.0f} px)" for name, c in coverage.items()]


def undetermined_distortion_warnings(estimate, std, camera_names=None, below_std=UNDETERMINED_BELOW_STD):
    """Warnings for the estimated distortion coefficients that the views do not determine.

    A coefficient is undetermined when its magnitude is below ``below_std`` standard deviations
    (always when its std exceeds its magnitude, or is not finite): the data cannot tell it from 0.

    Parameters
    ----------
    estimate : CalibrationEstimate
        The final estimate (``dist``: [k1, k2, p1, p2, k3] or a prefix per camera).
    std : dict
        Standard deviation per parameter name (``cam1_k1``, ..., of
        :class:`~vfdrake.calibration.bundle.BundleResult`); coefficients without one were not
        estimated and get no warning.
    camera_names : list of str, optional
        For the messages (default cam1, cam2, ...).
    below_std : float
        The threshold in standard deviations (>= 1).

    Returns
    -------
    list of str
        E.g. ``"cam1: k2 not determined by these views: -56 +- 33 (within 2 std of 0; ...)"``.
    """
    warnings = []
    for k, d in enumerate(estimate.dist):
        d = np.zeros(5) if d is None else np.asarray(d, dtype=float).ravel()
        name = camera_names[k] if camera_names else f"cam{k + 1}"
        for c, coefficient in enumerate(DISTORTION_NAMES):
            key = f"cam{k + 1}_{coefficient}"
            if key not in std:
                continue
            value = float(d[c]) if c < d.size else 0.0
            sigma = float(std[key])
            if not (math.isfinite(sigma) and abs(value) >= below_std * sigma):
                warnings.append(f"{name}: {coefficient} not determined by these views: {value:.3g} +- {sigma:.2g} "
                                f"(within {below_std:g} std of 0; views reaching the image's edges and corners "
                                "determine it, or choose a smaller --distortion model)")
    return warnings
