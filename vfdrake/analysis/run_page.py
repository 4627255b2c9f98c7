"""One page per run: ``index.html`` in a run's folder, with its figures, metrics and files.

:func:`write_run_page` reads what a run left in its folder (``metrics.json``, every PNG / JPEG
image, MP4 / WebM video and HTML replay, ``scenario.yaml``, the other files) and those of its
stage folders (``calibrate/``, ``grasp/``, ``draw/``, ... up to two levels down), and writes one
self-contained page: every link and image is relative (the folder can be moved or copied), the
CSS is inline and nothing is fetched from the network (it opens offline). The page shows

* the run's status (``error``, ``interrupted``, ``in_progress``, ``task_success``);
* the thesis's numbers beside ours (:mod:`vfdrake.analysis.thesis_numbers`: eq. 3.3's grasp
  errors, the drawing force, the plane's slope, the calibration's chapter-4 figures);
* per folder: its metrics (a *thesis* column where the thesis gives the quantity), its figures
  with what each shows and the thesis figure it stands for (:data:`FIGURES`), its videos, links
  to its replays and other files, and the resolved scenario.

Files are picked up by their extension, so any stage's new outputs (annotated camera views, a
video) appear without changes here; a file that a ``metrics.json`` names (a relative path in any
value, e.g. ``"video": "cameras.mp4"``) is shown too when it lies deeper in the folder.
:class:`vfdrake.runio.RunRecorder` calls :func:`write_run_page` when a run ends, whatever way.
"""
from __future__ import annotations

import html
import json
import math
import re
import time
from pathlib import Path
from urllib.parse import quote

from .thesis_numbers import THESIS, calibration_rig_rows, draw_rows, grasp_rows, thesis_value_by_key

__all__ = ["FIGURES", "PAGE_NAME", "write_run_page", "describe_file", "run_folders", "figure_notes"]

#: The page's file name in the run folder.
PAGE_NAME = "index.html"

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".svg", ".gif")
VIDEO_EXTENSIONS = (".mp4", ".webm")
PAGE_EXTENSIONS = (".html", ".htm")
#: Folders never shown (scratch space, caches).
SKIPPED_FOLDERS = ("dask-scratch", "__pycache__")
#: How deep stage folders are looked for (``report/calibrate`` is 1, ``draw/<ablation>`` 1 too).
MAX_DEPTH = 2

#: What each figure of the commands shows and the thesis figure it stands for, by file name.
FIGURES = {
    "image_trajectories.png": ("the gripper's four dots in the image of camera 1 and 2 (u, v in px) from the "
                               "start (o) to their references (x)", "Fig. 3.6"),
    "features.png": ("the u and v image coordinates (px) of each of the gripper's dots against time with their "
                     "references (dashed), both cameras", "Fig. 3.7"),
    "joints.png": ("the six joint angles (deg) against time, measured (solid) and commanded (dotted)", "Fig. 3.8"),
    "cartesian.png": ("the gripper's position (mm) and yaw angle (deg) against time", "Fig. 3.9"),
    "pen_image_trajectories.png": ("the pen's marker in the image of camera 1 and 2 (u, v in px) while drawing",
                                   "Figs. 3.10-3.11"),
    "pen_cartesian.png": ("the ink on the board (mm, board frame) with the board's outline, the true and the "
                          "triangulated dots", "Fig. 3.12"),
    "velocity_screw.png": ("the translational velocity screw T_x, T_y, T_z (mm/s) sent to the robot", "Fig. 3.13"),
    "force.png": ("the contact force along the board normal (N): the filtered sensor, the true force and F_r; "
                  "the sensor's dip at the tare (the tool's weight in its filter) is marked under the axis",
                  "Fig. 3.14"),
    "plane.png": ("the plane estimate p1, p2 (slopes) and p4 (mm) against the true plane, from its first value",
                  "Fig. 3.15"),
    "fig3_1_intrinsics_cam1.png": ("errors of camera 1's intrinsics against the corner noise (Monte Carlo)",
                                   "Fig. 3.1"),
    "fig3_2_intrinsics_cam2.png": ("errors of camera 2's intrinsics against the corner noise (Monte Carlo)",
                                   "Fig. 3.2"),
    "fig3_3_X_C1C2.png": ("errors of T_c2^c1 (X_C1C2) against the corner noise (Monte Carlo)", "Fig. 3.3"),
    "fig3_4_X_BC1.png": ("errors of T_b^c1 (X_BC1) against the corner noise (Monte Carlo)", "Fig. 3.4"),
    "fig3_5_X_GT.png": ("errors of T_g^t (X_GT) against the corner noise (Monte Carlo)", "Fig. 3.5"),
    "force_loop_bode.png": ("the force loop's Bode plot, linear model and measured response", "eqs. 2.45-2.47"),
    "stereo_error.png": ("the stationary position error of the stereo servo against eq. 2.44", "eq. 2.44"),
    "view_rms.png": ("the reprojection RMS of every calibration view and camera (px), outlier views marked and named",
                     "sec. 3.1"),
    "replay.html": ("the run in Meshcat (opens offline in a browser)", None),
    "scenario.yaml": ("the resolved scenario the run used", None),
}

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:1.5em auto;max-width:1200px;
padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #ccc;padding:.25em .5em;
vertical-align:top;text-align:left}th{background:#f2f2f2}td.num{font-family:ui-monospace,Menlo,Consolas,monospace}
.status{padding:.5em .8em;border-radius:4px;display:inline-block;margin:.3em 0}.ok{background:#e3f4e3}
.bad{background:#fbe3e3}.warn{background:#fff4d6}
.figures{display:flex;flex-wrap:wrap;gap:1em}figure{margin:0;max-width:560px;flex:1 1 460px}
figure img,figure video{max-width:100%;border:1px solid #ddd}figcaption{font-size:.85em;color:#444}
pre{background:#f7f7f7;padding:.6em;overflow:auto;max-height:30em;font-size:.8em}
.muted{color:#777;font-size:.85em}
"""


def _href(path):
    """A relative link (POSIX, URL-quoted) from a relative Path."""
    return quote(Path(path).as_posix())


def describe_file(name):
    """(what the file shows, the thesis figure it stands for or None) for a file name.

    Known names come from :data:`FIGURES`; others get their name in words (``camera_views.png``:
    "camera views").
    """
    path = Path(name)
    name = path.name
    if path.parent.name == "camera_views" and path.suffix == ".png" and not re.fullmatch(r"t\d+\.\d+s\.png", name):
        return (f"calibration view {path.stem}: both cameras' images with the chessboard corners found", "sec. 3.1")
    if name in FIGURES:
        return FIGURES[name]
    for known, entry in FIGURES.items():
        if name.endswith("_" + known):     # e.g. an ablation's prefixed copy
            return entry
    match = re.fullmatch(r"camera(\d+)_(.+?)(_corners)?\.png", name)
    if match:
        camera, view, corners = match.groups()
        if corners:
            return (f"camera {camera}, calibration view {view}: the chessboard corners found (upscaled)",
                    "sec. 3.1")
        return (f"camera {camera}, {view.replace('_', ' ')}: the rendered image", None)
    match = re.fullmatch(r"t(\d+\.\d+)s\.png", name)
    if match:                    # analysis.task_views: a camera view at a simulated time
        return (f"both cameras at t = {float(match.group(1)):.1f} s as they delivered the frame, with the tracked "
                f"features, their 15x15 windows, the references, the detected dots, the plan and the pen's path "
                f"drawn on it (legend in the image)", "sec. 2.3")
    if name in ("camera_views.mp4", "camera_views.avi"):
        return ("the run from both cameras with the same overlays, a frame for every frame camera 1 delivered", "sec. 2.3")
    return (Path(name).stem.replace("_", " ").replace("-", " "), None)


def _read_metrics(folder):
    path = Path(folder) / "metrics.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:
        return {"page_note": f"metrics.json unreadable: {error}"}


#: Stage folders in the order a run goes through them (others follow by name).
STAGE_ORDER = ("calibrate", "grasp", "draw")


def _stage_order(path):
    name = Path(path).name
    return (STAGE_ORDER.index(name) if name in STAGE_ORDER else len(STAGE_ORDER), name)


def run_folders(out_dir):
    """The run folder and its stage folders (relative Paths, the run folder first as ``.``), each
    holding a metrics.json or a figure, video or replay, up to :data:`MAX_DEPTH` levels down."""
    out_dir = Path(out_dir)
    found = [Path(".")]

    def visit(folder, depth):
        for child in sorted((p for p in folder.iterdir() if p.is_dir()), key=_stage_order):
            if child.name.startswith(".") or child.name in SKIPPED_FOLDERS:
                continue
            rel = child.relative_to(out_dir)
            if (child / "metrics.json").is_file() or any(
                    p.suffix.lower() in IMAGE_EXTENSIONS + VIDEO_EXTENSIONS + PAGE_EXTENSIONS
                    for p in child.iterdir() if p.is_file()):
                found.append(rel)
            if depth < MAX_DEPTH:
                visit(child, depth + 1)

    visit(out_dir, 1)
    return found


def _named_files(value, folder, out_dir):
    """Relative paths (to out_dir) of existing files that a metrics value names, relative to ``folder``."""
    names = []
    if isinstance(value, dict):
        for v in value.values():
            names += _named_files(v, folder, out_dir)
    elif isinstance(value, (list, tuple)):
        for v in value:
            names += _named_files(v, folder, out_dir)
    elif isinstance(value, str) and 0 < len(value) < 300 and not value.startswith(("/", "http:", "https:")) \
            and Path(value).suffix.lower() in IMAGE_EXTENSIONS + VIDEO_EXTENSIONS + PAGE_EXTENSIONS:
        path = (out_dir / folder / value)
        if path.is_file() and out_dir.resolve() in path.resolve().parents:
            names.append(path.resolve().relative_to(out_dir.resolve()))
    return names


def _folder_files(out_dir, folder, metrics):
    """{"images", "videos", "pages", "other"}: the folder's files (relative to out_dir) by kind."""
    out_dir = Path(out_dir)
    files = sorted(p.relative_to(out_dir) for p in (out_dir / folder).iterdir() if p.is_file())
    kinds = {"images": [], "videos": [], "pages": [], "other": []}
    for rel in files + [p for p in _named_files(metrics or {}, folder, out_dir) if p not in files]:
        suffix = rel.suffix.lower()
        if rel.name == PAGE_NAME and rel.parent == Path("."):
            continue
        if rel in kinds["images"] + kinds["videos"] + kinds["pages"] + kinds["other"]:
            continue
        if suffix in IMAGE_EXTENSIONS:
            kinds["images"].append(rel)
        elif suffix in VIDEO_EXTENSIONS:
            kinds["videos"].append(rel)
        elif suffix in PAGE_EXTENSIONS:
            kinds["pages"].append(rel)
        else:
            kinds["other"].append(rel)
    order = list(FIGURES)
    for kind in ("images", "videos"):       # in the thesis's order (Fig. 3.6 first), then by name
        kinds[kind].sort(key=lambda rel: (order.index(rel.name) if rel.name in order else len(order), rel.as_posix()))
    return kinds


def _format_metric(value):
    """A metrics value as short text: 4 significant digits, long lists and dicts shortened."""
    if isinstance(value, bool) or value is None:
        return "n/a" if value is None else ("yes" if value else "no")
    if isinstance(value, float):
        if not math.isfinite(value):
            return "n/a"
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        if len(value) <= 6 and all(isinstance(v, (int, float, type(None))) and not isinstance(v, bool)
                                   for v in value):
            return "[" + ", ".join(_format_metric(v) for v in value) + "]"
        text = json.dumps(value)
        return text if len(text) <= 200 else f"{len(value)} values: {text[:160]}..."
    if isinstance(value, dict):
        text = json.dumps(value, sort_keys=True)
        return text if len(text) <= 200 else f"{len(value)} entries: {text[:160]}..."
    return str(value)


def _status(metrics):
    """(css class, text) of a run's status line, or None."""
    if metrics is None:
        return ("warn", "no metrics.json in this folder")
    if metrics.get("error"):
        log = f" (traceback: {metrics['error_log']})" if metrics.get("error_log") else ""
        return ("bad", f"failed: {metrics['error']}{log}")
    if metrics.get("interrupted"):
        return ("warn", f"interrupted by {metrics.get('interrupted_by', 'a signal')}: what ran is shown")
    if metrics.get("in_progress"):
        return ("warn", f"in progress (last finished: {metrics['in_progress']})")
    for key in ("task_success", "grasp_success"):
        if key in metrics:
            return ("ok" if metrics[key] else "bad", f"{key}: {_format_metric(metrics[key])}")
    if "draw_phase" in metrics:
        return ("ok" if metrics["draw_phase"] == "done" else "bad", f"drawing phase: {metrics['draw_phase']}")
    return None


def _thesis_rows(metrics):
    """The thesis-comparison rows that the metrics support (grasp, drawing, calibration)."""
    rows = []
    if metrics.get("grasp_image_error_px") is not None or metrics.get("grasp_position_error_x_mm") is not None:
        rows += grasp_rows(metrics)
    if metrics.get("force_rms_error_N") is not None or metrics.get("plane_slope_error_deg") is not None:
        rows += draw_rows(metrics)
    rows += calibration_rig_rows(metrics)
    rows += calibration_rig_rows(metrics, prefix="calibration_")
    return rows


def _merged_thesis_rows(sections):
    """One row per quantity over all folders: the first whose value is known (stage folders first)."""
    chosen = {}
    for folder, metrics in sorted(sections, key=lambda s: s[0] == Path(".")):
        for row in _thesis_rows(metrics or {}):
            quantity = row[0]
            if quantity not in chosen or (chosen[quantity][1][2].startswith("n/a") and not row[2].startswith("n/a")):
                chosen[quantity] = (folder, row)
    return list(chosen.values())


def _table(header, rows, numeric=()):
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        cells = []
        for i, cell in enumerate(row):
            css = ' class="num"' if i in numeric else ""
            cells.append(f"<td{css}>{cell}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    return "\n".join(out + ["</table>"])


def _metrics_table(metrics):
    by_key = thesis_value_by_key()
    rows = []
    for key in sorted(metrics):
        base = key.removeprefix("calibration_") if key.startswith("calibration_") else key
        thesis = by_key.get(key) or by_key.get(base) or ""
        rows.append((html.escape(key), html.escape(_format_metric(metrics[key])), html.escape(thesis)))
    return _table(("metric", "value", "thesis"), rows, numeric=(1,))


def _caption(rel):
    what, figure = describe_file(rel.as_posix())
    text = f"<b>{html.escape(rel.as_posix())}</b>: {html.escape(what)}"
    if figure:
        text += f" (thesis {html.escape(figure)})"
    return text


def _folder_section(out_dir, folder, metrics):
    files = _folder_files(out_dir, folder, metrics)
    title = "this run" if folder == Path(".") else f"{folder.as_posix()}/"
    parts = [f'<h2 id="{html.escape(_href(folder))}">{html.escape(title)}</h2>']
    if metrics is not None and folder != Path("."):
        command = metrics.get("command")
        if command:
            parts.append(f'<p class="muted">command: vfdrake {html.escape(str(command))}</p>')
        status = _status(metrics)
        if status:
            parts.append(f'<p class="status {status[0]}">{html.escape(status[1])}</p>')
    if files["pages"]:
        links = [f'<li><a href="{_href(p)}">{html.escape(p.as_posix())}</a>: '
                 f'{html.escape(describe_file(p.name)[0])}</li>' for p in files["pages"]]
        parts.append("<p>Replays and pages:</p><ul>" + "".join(links) + "</ul>")
    if files["images"] or files["videos"]:
        figures = []
        for rel in files["videos"]:
            figures.append(f'<figure><video controls preload="metadata" src="{_href(rel)}"></video>'
                           f'<figcaption>{_caption(rel)} (<a href="{_href(rel)}">file</a>)</figcaption></figure>')
        for rel in files["images"]:
            figures.append(f'<figure><a href="{_href(rel)}"><img loading="lazy" src="{_href(rel)}" '
                           f'alt="{html.escape(rel.as_posix())}"></a><figcaption>{_caption(rel)}</figcaption></figure>')
        parts.append('<div class="figures">' + "\n".join(figures) + "</div>")
    if metrics is not None:
        parts.append(f'<details{" open" if folder == Path(".") else ""}><summary>metrics.json '
                     f'({len(metrics)} values)</summary>{_metrics_table(metrics)}</details>')
    if files["other"]:
        links = [f'<a href="{_href(p)}">{html.escape(p.as_posix())}</a>' for p in files["other"]]
        parts.append("<p>Files: " + ", ".join(links) + "</p>")
    scenario = Path(out_dir) / folder / "scenario.yaml"
    if scenario.is_file():
        text = scenario.read_text(errors="replace")
        parts.append(f'<details><summary>the resolved scenario (<a href="{_href(folder / "scenario.yaml")}">'
                     f'{html.escape((folder / "scenario.yaml").as_posix())}</a>)</summary>'
                     f"<pre>{html.escape(text)}</pre></details>")
    return "\n".join(parts)


def write_run_page(out_dir, title=None):
    """Write ``out_dir/index.html`` (see the module docstring) and return its path.

    Parameters
    ----------
    out_dir : path
        A run folder (its ``metrics.json`` may be missing: the page says so).
    title : str, optional
        Default: ``vfdrake <command>`` from the run's metrics.

    Returns
    -------
    pathlib.Path
    """
    out_dir = Path(out_dir)
    sections = [(folder, _read_metrics(out_dir / folder)) for folder in run_folders(out_dir)]
    metrics = sections[0][1]
    command = (metrics or {}).get("command", "run")
    title = title or f"vfdrake {command}"
    body = [f"<h1>{html.escape(title)}</h1>",
            f'<p class="muted">{html.escape(str(out_dir))}; page written {time.strftime("%Y-%m-%d %H:%M:%S")}. '
            f"Every link is relative to this folder, which can be moved.</p>"]
    status = _status(metrics)
    if status:
        body.append(f'<p class="status {status[0]}">{html.escape(status[1])}</p>')
    if len(sections) > 1:
        body.append("<p>Folders: " + ", ".join(f'<a href="#{html.escape(_href(f))}">{html.escape(f.as_posix())}/</a>'
                                               for f, _ in sections[1:]) + "</p>")
    rows = _merged_thesis_rows(sections)
    if rows:
        body.append("<h2>The thesis's numbers beside ours</h2>")
        body.append(_table(("quantity", "thesis", "vfdrake", "note", "from"),
                           [(html.escape(r[0]), html.escape(r[1]), html.escape(r[2]), html.escape(r[3]),
                             html.escape("this run" if f == Path(".") else f.as_posix() + "/")) for f, r in rows],
                           numeric=(1, 2)))
        body.append('<p class="muted">Thesis: Olsson, <i>Vision Guided Force Control in Robotics</i> (Lund 2001), '
                    f"cited by equation, figure and section; F_r = {THESIS['force_reference_N']:g} N.</p>")
    for folder, folder_metrics in sections:
        body.append(_folder_section(out_dir, folder, folder_metrics))
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")
    path = out_dir / PAGE_NAME
    path.write_text(page)
    return path


def figure_notes(out_dir):
    """Lines naming each figure of a run folder, what it shows and its thesis figure (the closing
    note of ``vfdrake demo``)."""
    out_dir = Path(out_dir)
    lines, seen = [], set()
    for folder in run_folders(out_dir):
        files = _folder_files(out_dir, folder, _read_metrics(out_dir / folder))
        views = [rel for rel in files["images"] if re.fullmatch(r"camera\d+_.+_corners\.png", rel.name)]
        snapshots = {}                    # camera_views/ folders: one line each
        for rel in files["images"] + files["videos"]:
            if rel in views or rel in seen:
                continue
            seen.add(rel)
            if rel.parent.name == "camera_views":
                snapshots.setdefault(rel.parent, []).append(rel)
                continue
            what, figure = describe_file(rel.as_posix())
            lines.append(f"{rel.as_posix()}: {what}" + (f" (thesis {figure})" if figure else ""))
        for parent, images in snapshots.items():
            what, figure = describe_file(images[0].as_posix())
            what = re.sub(r"^both cameras at t = [\d.]+ s as they delivered the frame",
                          f"both cameras at {len(images)} instants as they delivered their frames", what)
            what = re.sub(r"^calibration view \S+: ", f"each of the {len(images)} calibration views: ", what)
            lines.append(f"{(parent / '*.png').as_posix()}: {what}" + (f" (thesis {figure})" if figure else ""))
        if views:
            lines.append(f"{(folder / 'camera*_*_corners.png').as_posix()}: the chessboard corners found in each "
                         f"calibration view of each camera, upscaled ({len(views)} images; thesis sec. 3.1)")
    return lines

