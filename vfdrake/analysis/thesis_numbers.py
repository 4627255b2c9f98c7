"""The thesis's numbers (Olsson 2001, chapters 3 and 4) and the rows that set ours beside them.

One table for every output that compares with the thesis: ``vfdrake report``'s ``report.md``
(:mod:`vfdrake.runs.report`) and each run's ``index.html`` (:mod:`vfdrake.analysis.run_page`).
The thesis text has no page numbers: its numbers are cited by table, equation, figure and section.
Each ``*_rows(metrics)`` function returns ``(quantity, thesis, vfdrake, note)`` string tuples.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["THESIS", "format_value", "grasp_rows", "draw_rows", "calibration_rig_rows"]

# The thesis's numbers, quoted with where they are.
THESIS = {
    # Table 3.1 / 3.2: alpha, beta, gamma, u0, v0 (px) per calibration subset.
    "table_3_1": {"images 1-8": (816.5573, 854.2631, -1.2822, 78.2626, 96.6541),
                  "odd images": (810.3757, 851.1468, -1.2700, 66.3426, 99.1179),
                  "even images": (828.7196, 865.8866, -2.7935, 88.5513, 88.9727)},
    "table_3_2": {"images 1-8": (814.9845, 846.9191, 2.2944, 175.0039, 139.9104),
                  "odd images": (816.6615, 848.8810, 4.9501, 150.6089, 112.3556),
                  "even images": (811.9553, 843.3814, -1.0145, 171.2718, 154.0182)},
    # Table 3.3 T_b^c1 (= X_C1B), Table 3.4 T_c2^c1 (= X_C1C2): t (m), Euler angles (deg).
    "table_3_3": {"images 1-8": (1.2825, 1.2439, 1.6403, -96.3400, 0.6883, -178.4269),
                  "odd images": (1.3130, 1.2375, 1.6167, -96.2044, -0.0548, -178.6448),
                  "even images": (1.2577, 1.2616, 1.6617, -95.9078, 1.4203, -178.2152)},
    "table_3_4": {"images 1-8": (0.7192, 0.0128, 0.1944, -4.2973, -23.7007, 0.3522),
                  "odd images": (0.7212, 0.0117, 0.1828, -2.2894, -24.5660, 0.3090),
                  "even images": (0.7159, 0.0162, 0.2207, -5.8154, -24.7093, 0.7018)},
    # Chapter 4 on Figures 3.1-3.5 at sigma = 0.1 px.
    "alpha_beta_rel_error_pct": 0.7,
    "principal_point_rel_error_pct": 5.0,
    "pose_translation_error_below_mm": 10.0,
    "pose_rotation_error_below_deg": 1.0,
    "montecarlo_sigma_px": 0.1,
    "montecarlo_trials": 10,
    # Section 3.2: image error at convergence and eq. 3.3.
    "grasp_image_error_px": 1.7,
    "grasp_error_mm": (3.0, 1.0, 2.0),
    "grasp_rotation_error_deg": 5.0,
    # Section 3.3: worst-case stationary error from eq. 2.44 with b, Z, f, du.
    "stationary_inputs": {"baseline_m": 0.7, "distance_m": 2.0, "focal_px": 850.0, "du_px": 1.0},
    "stationary_error_mm": (3.0, 14.0),
    # Section 3.4: final p-hat and the measured plane (p1, p2, -1, p4).
    "p_hat": (-0.0461, 0.0128, -1.0, 1.235),
    "p_true": (-0.0478, 0.0155, -1.0, 1.237),
    "plane_estimation_start_s": 6.7,
    "plane_converged_s": 13.3,
    # Section 3.3 / chapter 4: F_r, combined stiffness, and the overshoot as a 1.5 mm reference error.
    "force_reference_N": 2.0,
    "combined_stiffness_N_per_m": 400.0,
    "overshoot_reference_error_mm": 1.5,
}


def format_value(value, digits=3):
    """A number, a sequence of numbers, or None as short text."""
    if value is None:
        return "n/a"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "(" + ", ".join(format_value(v, digits) for v in value) + ")"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    value = float(value)
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}g}" if abs(value) < 10 ** digits else f"{value:.0f}"


def grasp_rows(metrics):
    """Rows for the grasp errors of section 3.2 and eq. 3.3 from :func:`vfdrake.runs.task.run_grasp` metrics."""
    dx, dy, dz = (metrics.get(f"grasp_position_error_{a}_mm") for a in "xyz")
    tx, ty, tz = THESIS["grasp_error_mm"]
    return [
        ("grasp: mean |y - y_r| at convergence (px)", f"{THESIS['grasp_image_error_px']:g} (sec. 3.2)",
         format_value(metrics.get("grasp_image_error_px")), "thesis: mostly the end-point specification error"),
        ("grasp: position error in the pen frame dX, dY, dZ (mm)", f"~({tx:g}, {ty:g}, {tz:g}) (eq. 3.3)",
         format_value((dx, dy, dz)), "ours: true gripper vs the nominal grasp pose at convergence (evaluation only)"),
        ("grasp: orientation error (deg)", f"~{THESIS['grasp_rotation_error_deg']:g} (eq. 3.3)",
         format_value(metrics.get("grasp_rotation_error_deg")), ""),
        ("grasp: pen lifted and held", "yes (sec. 3.2)", format_value(metrics.get("grasp_success")),
         f"converged at t = {format_value(metrics.get('grasp_converged_s'))} s"),
    ]


def draw_rows(metrics):
    """Rows for the final plane p-hat (3.4) and the force (3.3, Fig. 3.14) from
    :func:`vfdrake.runs.task.run_draw` metrics."""
    from ..control.plane_rls import plane_slope_error_deg

    p_hat, p_true = metrics.get("p_hat"), metrics.get("p_true")
    as4 = (lambda p: None if p is None else (p[0], p[1], -1.0, p[2]))
    tp_hat, tp_true = THESIS["p_hat"], THESIS["p_true"]
    thesis_slope = plane_slope_error_deg([tp_hat[0], tp_hat[1], tp_hat[3]], [tp_true[0], tp_true[1], tp_true[3]])
    F_r = THESIS["force_reference_N"]
    overshoot = THESIS["overshoot_reference_error_mm"] * 1e-3 * THESIS["combined_stiffness_N_per_m"]
    t_contact, t_conv = metrics.get("first_contact_s"), metrics.get("plane_converged_s")
    conv_after = (t_conv - t_contact) if (t_conv is not None and t_contact is not None) else None
    if metrics.get("draw_phase") == "done":
        lines_note = f"dots reached within {format_value(metrics.get('dot_error_max_mm'))} mm"
    else:
        lines_note = (f"run cut short in phase {metrics.get('draw_phase')}: lines drawn so far only (the dots "
                      f"not yet reached are {format_value(metrics.get('dot_error_max_mm'))} mm away)")
    return [
        ("final plane estimate p-hat = (p1, p2, -1, p4)", f"{format_value(tp_hat, 4)} (sec. 3.4)", format_value(as4(p_hat), 4),
         "p4 depends on the lab layout (our board is lower)"),
        ("true plane p_r", f"{format_value(tp_true, 4)} (sec. 3.4, measured with the robot)", format_value(as4(p_true), 4),
         "our board uses the thesis's slope p1, p2"),
        ("plane slope error of p-hat (deg)", f"{format_value(thesis_slope)} (computed here from the two vectors of 3.4)",
         format_value(metrics.get("plane_slope_error_deg")), "angle between the planes' normals"),
        ("plane p4 error (mm)", f"{format_value(abs(tp_hat[3] - tp_true[3]) * 1000)} (sec. 3.4)",
         format_value(metrics.get("plane_offset_error_mm")), "ours: Z offset at the board centre"),
        ("plane estimate converged after first contact (s)",
         f"~{THESIS['plane_converged_s'] - THESIS['plane_estimation_start_s']:.1f} "
         f"(started 6.7 s, converged 13.3 s; ch. 4)", format_value(conv_after),
         "ours: slope within 0.2 deg from then on"),
        ("contact force reference F_r (N)", f"{F_r:g} (Fig. 3.14)", format_value(metrics.get("force_reference_N", F_r)), ""),
        ("force overshoot at the first contact (N)",
         f"~{overshoot:.1f} (ch. 4: 1.5 mm reference error at 400 N/m)", format_value(metrics.get("force_overshoot_N")),
         "ours: true contact force"),
        ("force RMS error while drawing (N)", "not given (Fig. 3.14 plot only)", format_value(metrics.get("force_rms_error_N")),
         f"ours: true contact force; max {format_value(metrics.get('force_max_N'))} N; contact lost "
         f"{format_value(metrics.get('contact_lost_s'))} s"),
        ("lines: largest deviation of the ink from the dot-to-dot lines (mm)", "not given (Fig. 3.12 plot only)",
         format_value(metrics.get("line_deviation_max_mm")), lines_note),
    ]


def calibration_rig_rows(metrics, prefix=""):
    """Rows for a calibrated rig's errors against the truth beside the thesis's chapter-4 figures.

    The thesis states its calibration accuracy on Figs. 3.1-3.4 (a Monte Carlo at
    ``THESIS["montecarlo_sigma_px"]`` px of corner noise): focal lengths within about 0.7 %, the
    poses within 10 mm and 1 deg. Ours is one calibration from rendered images.

    Parameters
    ----------
    metrics : dict
        A calibration's metrics (``cam<k>_alpha_rel_error_pct``, ``cam<k>_beta_rel_error_pct``,
        ``X_BC1_translation_error_mm``, ``X_BC1_rotation_error_deg``, ``X_C1C2_*``, ``rms_px``).
    prefix : str
        Prefix of the keys (``"calibration_"`` in ``vfdrake demo``'s top-level metrics).

    Returns
    -------
    list of (str, str, str, str)
        Empty when the metrics hold none of the errors (a calibration without a known truth).
    """
    def get(key):
        return metrics.get(prefix + key)

    rows = []
    focal = [get(f"cam{k}_{p}_rel_error_pct") for k in (1, 2) for p in ("alpha", "beta")]
    focal = [abs(v) for v in focal if v is not None and np.isfinite(v)]
    if focal:
        rows.append(("calibration: relative error of the focal lengths alpha, beta, largest (%)",
                     f"~{THESIS['alpha_beta_rel_error_pct']:g} (ch. 4 on Figs. 3.1-3.2, "
                     f"sigma {THESIS['montecarlo_sigma_px']:g} px)", format_value(max(focal)),
                     "ours: one calibration from rendered images against the station's truth"))
    for name, figure in (("X_C1C2", "3.3"), ("X_BC1", "3.4")):
        t, r = get(f"{name}_translation_error_mm"), get(f"{name}_rotation_error_deg")
        if t is None and r is None:
            continue
        rows.append((f"calibration: {name} error (mm; deg)",
                     f"< {THESIS['pose_translation_error_below_mm']:g} mm; "
                     f"< {THESIS['pose_rotation_error_below_deg']:g} deg (ch. 4 on Fig. {figure})",
                     f"{format_value(t)} mm; {format_value(r)} deg", "ours: against the station's truth"))
    if rows and get("rms_px") is not None:
        rows.append(("calibration: reprojection RMS (px)", "not given", format_value(get("rms_px")),
                     "ours: all corners of both cameras after the joint optimization"))
    return rows


def thesis_value_by_key():
    """{metrics key: the thesis's number for that quantity, as text with its source}, for the
    keys the thesis gives a number for (the run page's *thesis* column). Derived from
    :data:`THESIS`; a key without an entry has no thesis number."""
    from ..control.plane_rls import plane_slope_error_deg

    t = THESIS
    tp_hat, tp_true = t["p_hat"], t["p_true"]
    slope = plane_slope_error_deg([tp_hat[0], tp_hat[1], tp_hat[3]], [tp_true[0], tp_true[1], tp_true[3]])
    overshoot = t["overshoot_reference_error_mm"] * 1e-3 * t["combined_stiffness_N_per_m"]
    tx, ty, tz = t["grasp_error_mm"]
    poses = (f"< {t['pose_translation_error_below_mm']:g} mm (ch. 4 on Figs. 3.3-3.4)",
             f"< {t['pose_rotation_error_below_deg']:g} deg (ch. 4 on Figs. 3.3-3.4)")
    values = {
        "grasp_image_error_px": f"{t['grasp_image_error_px']:g} (sec. 3.2)",
        "grasp_position_error_x_mm": f"~{tx:g} (eq. 3.3)",
        "grasp_position_error_y_mm": f"~{ty:g} (eq. 3.3)",
        "grasp_position_error_z_mm": f"~{tz:g} (eq. 3.3)",
        "grasp_rotation_error_deg": f"~{t['grasp_rotation_error_deg']:g} (eq. 3.3)",
        "force_reference_N": f"{t['force_reference_N']:g} (Fig. 3.14)",
        "force_overshoot_N": f"~{overshoot:.1f} (ch. 4: 1.5 mm reference error at 400 N/m)",
        "plane_slope_error_deg": f"{format_value(slope)} (from p-hat and p of sec. 3.4)",
        "plane_offset_error_mm": f"{format_value(abs(tp_hat[3] - tp_true[3]) * 1000)} (sec. 3.4)",
        "p_hat": f"{format_value((tp_hat[0], tp_hat[1], tp_hat[3]), 4)} (sec. 3.4; p4 of its lab)",
        "p_true": f"{format_value((tp_true[0], tp_true[1], tp_true[3]), 4)} (sec. 3.4; p4 of its lab)",
        "X_BC1_translation_error_mm": poses[0], "X_BC1_rotation_error_deg": poses[1],
        "X_C1C2_translation_error_mm": poses[0], "X_C1C2_rotation_error_deg": poses[1],
    }
    for k in (1, 2):
        for p in ("alpha", "beta"):
            values[f"cam{k}_{p}_rel_error_pct"] = f"~{t['alpha_beta_rel_error_pct']:g} (ch. 4 on Figs. 3.1-3.2)"
    return values
