"""Per-view reprojection error of a calibration: the numbers for ``metrics.json`` and their plot.

A view of one camera whose reprojection RMS exceeds :data:`OUTLIER_VIEW_FACTOR` times the
median view RMS (over every camera and view) is an *outlier view*: a board detected with a
wrong corner order, a blurred or moved image, a wrong robot pose. The joint optimization
still uses it; the report names it so that it can be checked or removed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["OUTLIER_VIEW_FACTOR", "view_rms_report", "plot_view_rms"]

#: A view is an outlier when its RMS exceeds this factor times the median view RMS.
OUTLIER_VIEW_FACTOR = 3.0


def view_rms_report(result, factor=OUTLIER_VIEW_FACTOR):
    """Reprojection RMS per camera and view and the outlier views of a calibration.

    Parameters
    ----------
    result : CalibrationResult
        Of :func:`vfdrake.calibration.pipeline.calibrate`.
    factor : float
        Outlier rule: view RMS > ``factor`` x the median view RMS.

    Returns
    -------
    dict
        ``view_rms_px`` {camera name: {view name: RMS px, or None when the camera saw no corner
        of the view}}, ``median_view_rms_px``, ``outlier_view_factor``, ``outlier_view_threshold_px``,
        ``outlier_view_rule`` (text), ``outlier_views`` (list of ``"<camera>/<view>"``) and
        ``outlier_view_rms_px`` {name: RMS px}.
    """
    observations = result.bundle.problem.observations
    per_view = np.asarray(result.bundle.per_view_rms_px, dtype=float)
    finite = per_view[np.isfinite(per_view)]
    median = float(np.median(finite)) if finite.size else float("nan")
    threshold = float(factor) * median
    outliers = {}
    table = {}
    for k, camera in enumerate(observations.camera_names):
        table[camera] = {}
        for i, view in enumerate(observations.view_names):
            value = per_view[k, i]
            table[camera][view] = float(value) if np.isfinite(value) else None
            if np.isfinite(value) and value > threshold:
                outliers[f"{camera}/{view}"] = float(value)
    return {"view_rms_px": table, "median_view_rms_px": median, "outlier_view_factor": float(factor),
            "outlier_view_threshold_px": threshold,
            "outlier_view_rule": f"view RMS > {factor:g} x the median view RMS ({median:.3g} px): "
                                 f"> {threshold:.3g} px",
            "outlier_views": list(outliers), "outlier_view_rms_px": outliers}


def plot_view_rms(report, path):
    """Bar chart of :func:`view_rms_report`: RMS (px) per view, one bar per camera, outliers marked.

    Uses a matplotlib ``Figure`` (no pyplot: no backend is set). Returns the PNG's path.
    """
    from matplotlib.figure import Figure

    table = report["view_rms_px"]
    cameras = list(table)
    views = list(next(iter(table.values()))) if cameras else []
    fig = Figure(figsize=(max(6.0, 0.55 * len(views) * max(len(cameras), 1) + 2.0), 4.2))
    ax = fig.subplots()
    width = 0.8 / max(len(cameras), 1)
    positions = np.arange(len(views))
    for k, camera in enumerate(cameras):
        values = np.array([np.nan if table[camera][v] is None else table[camera][v] for v in views])
        x = positions + (k - (len(cameras) - 1) / 2) * width
        bars = ax.bar(x, np.nan_to_num(values), width, label=camera)
        for bar, view, value in zip(bars, views, values):
            name = f"{camera}/{view}"
            if name in report["outlier_view_rms_px"]:
                bar.set_edgecolor("red")
                bar.set_linewidth(2.0)
                bar.set_hatch("//")
                ax.annotate(f"{name}\n{value:.2f} px", (bar.get_x() + bar.get_width() / 2, value),
                            textcoords="offset points", xytext=(0, 3), ha="center", va="bottom", fontsize=8,
                            color="red")
    median, threshold = report["median_view_rms_px"], report["outlier_view_threshold_px"]
    ax.axhline(median, color="gray", linestyle=":", label=f"median view RMS {median:.3g} px")
    ax.axhline(threshold, color="red", linestyle="--",
               label=f"outlier threshold {threshold:.3g} px ({report['outlier_view_factor']:g} x median)")
    finite = [v for views in table.values() for v in views.values() if v is not None]
    if finite:
        ax.set_ylim(0.0, 1.3 * max(max(finite), threshold))
    if report["outlier_views"]:
        ax.bar([np.nan], [np.nan], color="white", edgecolor="red", hatch="//", linewidth=2.0,
               label="outlier view: " + ", ".join(report["outlier_views"]))
    ax.set_xticks(positions)
    ax.set_xticklabels(views, rotation=45, ha="right", fontsize=8)
    ax.set_xlabel("view")
    ax.set_ylabel("reprojection RMS (px)")
    ax.set_title("Reprojection RMS per camera and view after the joint optimization")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
