"""Matplotlib figures like the thesis's, written to PNG files.

The figures are :class:`matplotlib.figure.Figure` objects, not pyplot's: no backend is chosen or
changed (a notebook's or a GUI session's stays as it is), nothing is displayed and no figure is
left open. Each ``*_figure`` function returns its Figure (for a notebook or a test); each
``plot_*`` function writes it to a PNG. Every figure has units on both axes, a legend where it
has more than one curve and the thesis figure it stands for in its title.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

__all__ = ["plot_image_trajectories", "plot_features_vs_time", "plot_joint_trajectories", "plot_cartesian",
           "plot_pen_cartesian", "plot_screw", "plot_force", "plot_plane", "image_trajectories_figure",
           "features_figure", "joints_figure", "cartesian_figure", "pen_cartesian_figure", "screw_figure",
           "force_figure", "plane_figure", "TARE_TRANSIENT_N"]


_LEGEND = {"fontsize": 8}


def _subplots(*args, figsize=None, **kwargs):
    """A new Figure (constrained layout: no label is cut off) and its axes."""
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(*args, **kwargs)


def _save(fig, path):
    fig.savefig(path, dpi=110)
    return path


def _feature_colors(n):
    """One colour per feature, the same in every panel."""
    return [f"C{j % 10}" for j in range(n)]


def image_trajectories_figure(times, features, references, num_features, image_size=(320, 240),
                              title="Fig. 3.6: image space trajectories, camera 1 and 2"):
    """Thesis Fig. 3.6 / 3.10-3.11: u-v paths of each feature in each camera with the references.

    Parameters
    ----------
    times : array_like, shape (T,)
        s (unused but for the shape check).
    features, references : array_like, shape (4 n, T)
        Per camera (camera 1 first) n features of (u, v) pixels.
    num_features : int
        n.
    image_size : (int, int)
        Width, height, px.
    """
    n = num_features
    colors = _feature_colors(n)
    fig, axes = _subplots(1, 2, figsize=(10, 4.4))
    for k, ax in enumerate(axes):
        for j in range(n):
            u = features[2 * n * k + 2 * j]
            v = features[2 * n * k + 2 * j + 1]
            label = f"dot {j + 1}" if n > 1 else "marker"
            ax.plot(u, v, "-", lw=1, color=colors[j], label=label)
            ax.plot(u[0], v[0], "o", ms=4, color=colors[j])
            ax.plot(references[2 * n * k + 2 * j, -1], references[2 * n * k + 2 * j + 1, -1], "kx", ms=7)
        ax.plot([], [], "o", color="0.4", ms=4, label="start")
        ax.plot([], [], "kx", ms=7, label="reference y_r (final)")
        ax.set_xlim(0, image_size[0])
        ax.set_ylim(image_size[1], 0)
        ax.set_aspect("equal")
        ax.set_title(f"camera {k + 1}")
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
        ax.legend(loc="lower left", **_LEGEND)
    fig.suptitle(title)
    return fig


def plot_image_trajectories(path, times, features, references, num_features, image_size=(320, 240),
                            title="Fig. 3.6: image space trajectories, camera 1 and 2"):
    """:func:`image_trajectories_figure` written to ``path`` (returned)."""
    return _save(image_trajectories_figure(times, features, references, num_features, image_size, title), path)


def features_figure(times, features, references, num_features,
                    title="Fig. 3.7: image feature positions and references, camera 1 and 2"):
    """Thesis Fig. 3.7: each feature's u and v against time (one panel per camera and
    coordinate, one colour per feature) with its reference y_r dashed."""
    n = num_features
    colors = _feature_colors(n)
    fig, axes = _subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for k in range(2):
        for c, name in enumerate("uv"):
            ax = axes[k, c]
            for j in range(n):
                row = 2 * n * k + 2 * j + c
                ax.plot(times, features[row], lw=1.1, color=colors[j], label=f"dot {j + 1}" if n > 1 else "marker")
                ax.plot(times, references[row], "--", color=colors[j], lw=0.8)
            ax.plot([], [], "--", color="0.3", lw=0.8, label="reference y_r")
            ax.set_ylabel(f"camera {k + 1}: {name} [px]")
            ax.legend(ncol=2, **_LEGEND)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def plot_features_vs_time(path, times, features, references, num_features,
                          title="Fig. 3.7: image feature positions and references, camera 1 and 2"):
    """:func:`features_figure` written to ``path`` (returned)."""
    return _save(features_figure(times, features, references, num_features, title), path)


def joints_figure(times, q, q_command=None, title="Fig. 3.8: joint space trajectories"):
    """Thesis Fig. 3.8: joint angles (deg) against time, measured (solid) and commanded (dotted)."""
    fig, ax = _subplots(figsize=(9, 4))
    for i in range(q.shape[0]):
        line, = ax.plot(times, np.degrees(q[i]), lw=1, label=f"joint {i + 1}")
        if q_command is not None:
            ax.plot(times, np.degrees(q_command[i]), ":", color=line.get_color(), lw=0.8)
    if q_command is not None:
        ax.plot([], [], ":", color="0.3", lw=0.8, label="commanded")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint angle [deg]")
    ax.legend(ncol=4, **_LEGEND)
    ax.set_title(title)
    return fig


def plot_joint_trajectories(path, times, q, q_command=None, title="Fig. 3.8: joint space trajectories"):
    """:func:`joints_figure` written to ``path`` (returned)."""
    return _save(joints_figure(times, q, q_command, title), path)


def cartesian_figure(times, X_list, title="Fig. 3.9: Cartesian position and orientation of the gripper"):
    """Thesis Fig. 3.9: tool position (mm, base frame) and yaw angle (deg) against time."""
    p = 1000.0 * np.array([X[:3, 3] for X in X_list]).reshape(-1, 3)
    yaw = np.array([np.arctan2(X[1, 0], X[0, 0]) for X in X_list])
    fig, axes = _subplots(2, 1, figsize=(9, 5), sharex=True)
    for i, name in enumerate("XYZ"):
        axes[0].plot(times, p[:, i], label=name)
    axes[0].set_ylabel("position [mm]")
    axes[0].legend(**_LEGEND)
    axes[1].plot(times, np.degrees(np.unwrap(yaw)), label="theta (yaw)")
    axes[1].set_ylabel("theta (yaw) [deg]")
    axes[1].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def plot_cartesian(path, times, X_list, title="Fig. 3.9: Cartesian position and orientation of the gripper"):
    """:func:`cartesian_figure` written to ``path`` (returned)."""
    return _save(cartesian_figure(times, X_list, title), path)


def pen_cartesian_figure(ink, dots_true, dots_detected=None, X_WBoard=None, board_half_size=None,
                         title="Fig. 3.12: pen trajectory in Cartesian space (the ink)"):
    """Thesis Fig. 3.12: the ink (tip contact points) over the board's true dots, in millimetres.

    Parameters
    ----------
    ink, dots_true : array_like, shape (N, 3)
        World frame, m.
    dots_detected : array_like, shape (M, 3), optional
        The triangulated dots, world frame, m.
    X_WBoard : array_like, shape (4, 4), optional
        The board's pose: the figure is then in the board frame (x_Board, y_Board from its centre),
        with the board's outline when ``board_half_size`` (m) is given; else world X, Y.
    """
    def to_plane(points):
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if X_WBoard is not None:
            X = np.asarray(X_WBoard, dtype=float)
            points = (points - X[:3, 3]) @ X[:3, :3]
        return 1000.0 * points[:, :2]

    frame = "board" if X_WBoard is not None else "world"
    axis_names = ("x_Board", "y_Board") if X_WBoard is not None else ("X", "Y")
    fig, ax = _subplots(figsize=(7, 5.6))
    if X_WBoard is not None and board_half_size is not None:
        hx, hy = 1000.0 * np.asarray(board_half_size, dtype=float)
        ax.plot([-hx, hx, hx, -hx, -hx], [-hy, -hy, hy, hy, -hy], "-", color="0.5", lw=1.5, label="board outline")
    ink = to_plane(ink)
    if len(ink):
        ax.plot(ink[:, 0], ink[:, 1], "-", lw=1.3, label="ink (tip in contact)")
    true = to_plane(dots_true)
    ax.plot(true[:, 0], true[:, 1], "ko", ms=8, mfc="none", label="dots (true)")
    if dots_detected is not None and len(dots_detected):
        d = to_plane(dots_detected)
        ax.plot(d[:, 0], d[:, 1], "r+", ms=9, label="dots (triangulated)")
    ax.set_xlabel(f"{axis_names[0]} [mm]")
    ax.set_ylabel(f"{axis_names[1]} [mm]")
    ax.set_aspect("equal")
    ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
    ax.yaxis.set_major_locator(MaxNLocator(nbins=6))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=4, **_LEGEND)
    ax.set_title(f"{title}, {frame} frame")
    return fig


def plot_pen_cartesian(path, ink, dots_true, dots_detected=None, X_WBoard=None, board_half_size=None,
                       title="Fig. 3.12: pen trajectory in Cartesian space (the ink)"):
    """:func:`pen_cartesian_figure` written to ``path`` (returned)."""
    return _save(pen_cartesian_figure(ink, dots_true, dots_detected, X_WBoard, board_half_size, title), path)


def screw_figure(times, screw, title="Fig. 3.13: 3-DOF velocity screw"):
    """Thesis Fig. 3.13: the translational velocity screw (mm/s) against time."""
    fig, ax = _subplots(figsize=(9, 4))
    for i, name in enumerate(("T_x", "T_y", "T_z")):
        ax.plot(times, screw[i] * 1000, lw=1, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("velocity [mm/s]")
    ax.legend(**_LEGEND)
    ax.set_title(title)
    return fig


def plot_screw(path, times, screw, title="Fig. 3.13: 3-DOF velocity screw"):
    """:func:`screw_figure` written to ``path`` (returned)."""
    return _save(screw_figure(times, screw, title), path)


#: A measured force this far below zero right after the tare is the tool's weight still in the
#: sensor's low-pass filter (the filter starts from the untared reading), N.
TARE_TRANSIENT_N = -3.0
#: How long after the first sample the tare transient is looked for, s.
TARE_TRANSIENT_WINDOW_S = 1.5


def force_figure(times_true, force_true, times_meas, force_meas, force_reference,
                 title="Fig. 3.14: measured force F and reference F_r"):
    """Thesis Fig. 3.14: measured (filtered sensor) and true contact force against F_r, N.

    The force log starts at the tare: the sensor's low-pass filter still holds the tool's weight
    (about -14 N along the board normal) and decays within a few samples. The axis starts above
    that dip and an arrow says where it went and why.
    """
    times_meas, force_meas = np.asarray(times_meas, float), np.asarray(force_meas, float)
    fig, ax = _subplots(figsize=(9, 4))
    ax.plot(times_meas, force_meas, lw=0.8, color="0.6", label="F (sensor, filtered)")
    ax.plot(times_true, force_true, lw=1.2, label="F (true contact force)")
    ax.axhline(force_reference, color="k", ls="--", lw=0.8, label=f"F_r = {force_reference:g} N")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("contact force along the board normal [N]")
    if len(times_meas):
        early = times_meas <= times_meas[0] + TARE_TRANSIENT_WINDOW_S
        dip = np.flatnonzero(early & (force_meas < TARE_TRANSIENT_N))
        if len(dip):
            rest = force_meas[times_meas > times_meas[dip[-1]]]
            values = np.concatenate([rest, np.asarray(force_true, float), [force_reference, 0.0]])
            low, high = float(np.nanmin(values)), float(np.nanmax(values))
            margin = 0.15 * max(high - low, 1.0)
            bottom = low - 2.5 * margin                     # room for the note under the data
            ax.set_ylim(bottom, high + margin)
            i = int(dip[np.argmin(force_meas[dip])])
            ax.plot([times_meas[i]], [bottom + 0.25 * margin], "v", color="0.3", ms=7)
            ax.text(times_meas[i] + 0.01 * (times_meas[-1] - times_meas[0]), bottom + 0.25 * margin,
                    f" {force_meas[i]:.1f} N at t = {times_meas[i]:.1f} s, off the axis: the tool's weight still in "
                    "the sensor's low-pass filter at the tare", fontsize=8, va="center", color="0.2")
    ax.legend(loc="lower right", **_LEGEND)
    ax.set_title(title)
    return fig


def plot_force(path, times_true, force_true, times_meas, force_meas, force_reference,
               title="Fig. 3.14: measured force F and reference F_r"):
    """:func:`force_figure` written to ``path`` (returned)."""
    return _save(force_figure(times_true, force_true, times_meas, force_meas, force_reference, title), path)


def plane_figure(times, plane, p_true, title="Fig. 3.15: plane parameters p1, p2 and p4"):
    """Thesis Fig. 3.15: the RLS estimate against the true plane (dashed), from the first estimate.

    Samples before the estimate exists (all three parameters zero: the estimator has not started)
    are left out; p4 is shown in millimetres so that its convergence is visible.

    Parameters
    ----------
    times : array_like, shape (T,)
        s.
    plane : array_like, shape (3, T)
        p1, p2 (slopes, dimensionless), p4 (m) of Z = p1 X + p2 Y + p4.
    p_true : sequence of 3 float
        The true plane.
    """
    times, plane = np.asarray(times, float), np.asarray(plane, float).reshape(3, -1)
    keep = np.any(plane != 0.0, axis=0)
    times, plane = times[keep], plane[:, keep]
    fig, axes = _subplots(3, 1, figsize=(9, 6.5), sharex=True)
    scale = (1.0, 1.0, 1000.0)
    labels = ("p1 (slope in X) [-]", "p2 (slope in Y) [-]", "p4 (offset) [mm]")
    for i, ax in enumerate(axes):
        ax.plot(times, scale[i] * plane[i], lw=1, label="estimate p-hat")
        ax.axhline(scale[i] * p_true[i], color="k", ls="--", lw=0.8, label="true plane")
        ax.set_ylabel(labels[i])
        ax.legend(loc="best", **_LEGEND)
    if len(times):
        axes[0].set_title(f"estimate from t = {times[0]:.1f} s (before it: no estimate)", fontsize=9)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def plot_plane(path, times, plane, p_true, title="Fig. 3.15: plane parameters p1, p2 and p4"):
    """:func:`plane_figure` written to ``path`` (returned)."""
    return _save(plane_figure(times, plane, p_true, title), path)
