"""The thesis-style figures of vfdrake/analysis/plots.py: PNG files, no pyplot state left behind."""
import sys

import numpy as np

from vfdrake.analysis import plots
from vfdrake.geometry import make_pose


def test_every_figure_is_written_without_touching_pyplot(tmp_path):
    t = np.linspace(0.0, 1.0, 20)
    features = np.vstack([100 + 10 * np.sin(t + k) for k in range(8)])            # 2 cameras x 2 points x (u, v)
    written = [
        plots.plot_image_trajectories(tmp_path / "image.png", t, features, features + 1.0, 2),
        plots.plot_features_vs_time(tmp_path / "features.png", t, features, features + 1.0, 2),
        plots.plot_joint_trajectories(tmp_path / "joints.png", t, np.vstack([t] * 6), np.vstack([t] * 6)),
        plots.plot_cartesian(tmp_path / "cartesian.png", t, [make_pose(None, [x, 0.0, 1.0]) for x in t]),
        plots.plot_pen_cartesian(tmp_path / "pen.png", np.column_stack([t, t, t]), np.zeros((2, 3)), np.ones((2, 3))),
        plots.plot_screw(tmp_path / "screw.png", t, np.vstack([t] * 3)),
        plots.plot_force(tmp_path / "force.png", t, 2.0 + 0 * t, t, 2.1 + 0 * t, 2.0),
        plots.plot_plane(tmp_path / "plane.png", t, np.vstack([t] * 3), [0.0, 0.0, 0.8]),
    ]
    for path in written:
        assert path.stat().st_size > 5_000, f"{path.name} is not a figure"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    pyplot = sys.modules.get("matplotlib.pyplot")
    assert pyplot is None or not pyplot.get_fignums(), "a pyplot figure was left open"


def _figures():
    """Every figure function on small synthetic logs (name, Figure)."""
    t = np.linspace(0.0, 2.0, 40)
    features = np.vstack([100 + 10 * np.sin(t + k) for k in range(16)])            # 2 cameras x 4 dots x (u, v)
    pen = np.vstack([100 + 10 * np.sin(t + k) for k in range(4)])                   # 2 cameras x 1 marker
    X_WBoard = make_pose(None, [1.0, -0.1, 0.8])
    ink = np.column_stack([1.0 + 0.05 * t, -0.1 + 0 * t, 0.8 + 0 * t])
    force = np.where(t < 0.1, -13.7, 2.0 + 0.1 * np.sin(20 * t))                     # the tare transient first
    plane = np.vstack([np.where(t < 0.5, 0.0, -0.05), np.where(t < 0.5, 0.0, 0.015), np.where(t < 0.5, 0.0, 0.8)])
    return [
        ("image_trajectories", plots.image_trajectories_figure(t, features, features + 1.0, 4)),
        ("pen_image_trajectories", plots.image_trajectories_figure(t, pen, pen + 1.0, 1, title="Figs. 3.10-3.11: x")),
        ("features", plots.features_figure(t, features, features + 1.0, 4)),
        ("joints", plots.joints_figure(t, np.vstack([t] * 6), np.vstack([t] * 6))),
        ("cartesian", plots.cartesian_figure(t, [make_pose(None, [x, 0.0, 1.0]) for x in t])),
        ("pen_cartesian", plots.pen_cartesian_figure(ink, ink[[0, -1]], ink[[0, -1]], X_WBoard, [0.25, 0.2])),
        ("screw", plots.screw_figure(t, np.vstack([t] * 3))),
        ("force", plots.force_figure(t, 0 * t + 2.0, t, force, 2.0)),
        ("plane", plots.plane_figure(t, plane, [-0.05, 0.015, 0.8])),
    ]


def test_every_figure_has_units_on_both_axes_a_legend_and_its_thesis_figure():
    """Issue 19 item 4: units ("[unit]") on both axes of every panel, a legend on every panel with
    more than one curve, the thesis figure number in the title."""
    import re

    for name, fig in _figures():
        titles = [fig.get_suptitle()] + [ax.get_title() for ax in fig.axes]
        assert any(re.search(r"Figs?\. 3\.\d+", title) for title in titles), f"{name}: no thesis figure in {titles}"
        for ax in fig.axes:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                if ax is not fig.axes[-1] and not label and ax.get_shared_x_axes().get_siblings(ax)[1:]:
                    continue      # a shared x axis is labelled on the bottom panel only
                assert re.search(r"\[[^\]]+\]", label), f"{name}: axis label {label!r} has no unit"
            curves = [line for line in ax.get_lines() if len(line.get_xdata())]
            if len(curves) > 1:
                assert ax.get_legend() is not None, f"{name}: {len(curves)} curves and no legend"


def test_the_board_figure_is_in_millimetres_with_the_outline():
    fig = dict(_figures())["pen_cartesian"]
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x_Board [mm]" and ax.get_ylabel() == "y_Board [mm]"
    outline = [line for line in ax.get_lines() if line.get_label() == "board outline"]
    assert outline and np.max(np.abs(outline[0].get_xdata())) == 250.0, "the board's outline (250 mm half width)"


def test_the_plane_figure_starts_with_the_estimate_and_the_force_names_the_tare_dip():
    figures = dict(_figures())
    estimate = figures["plane"].axes[0].get_lines()[0]
    assert np.min(estimate.get_xdata()) >= 0.5 - 1e-9, "samples before the estimate exists are left out"
    p4 = figures["plane"].axes[2].get_lines()[0].get_ydata()
    assert np.allclose(p4, 800.0), "p4 in millimetres"
    ax = figures["force"].axes[0]
    assert ax.get_ylim()[0] > -13.7, "the axis starts above the tare transient"
    notes = [child.get_text() for child in ax.texts]
    assert any("-13.7 N" in note and "tare" in note for note in notes), notes
