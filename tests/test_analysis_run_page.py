"""The run page (vfdrake/analysis/run_page.py): one offline index.html per run folder whose every
link and image resolves, with the thesis's numbers beside ours and any stage's new files."""
import json
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

from vfdrake.analysis.run_page import describe_file, figure_notes, write_run_page
from vfdrake.analysis.thesis_numbers import THESIS


class Links(HTMLParser):
    """Every href / src of a page, and the text."""

    def __init__(self):
        super().__init__()
        self.links, self.text = [], []

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if name in ("href", "src") and value is not None:
                self.links.append((tag, name, value))

    def handle_data(self, data):
        self.text.append(data)


def parse(page):
    parser = Links()
    parser.feed(page.read_text())
    return parser


def png(path):
    import cv2
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((8, 8), 200, np.uint8))


@pytest.fixture
def run_folder(tmp_path):
    """A demo-like run folder: top metrics, grasp/ and draw/ stages, a replay, a scenario, a
    video and annotated views a stage lists in its metrics (in a sub-folder)."""
    out = tmp_path / "my run"                    # a space: links must be quoted
    out.mkdir()
    (out / "metrics.json").write_text(json.dumps({"command": "demo", "task_success": True, "wall_seconds": 12.5,
                                                  "calibration_X_BC1_translation_error_mm": 8.2}))
    (out / "scenario.yaml").write_text("name: default\nseed: 0\n")
    (out / "replay.html").write_text("<html></html>")
    (out / "grasp").mkdir()
    (out / "grasp" / "metrics.json").write_text(json.dumps({
        "command": "demo", "stage": "grasp", "grasp_success": True, "grasp_image_error_px": 0.106,
        "grasp_position_error_x_mm": 0.13, "grasp_position_error_y_mm": 0.01, "grasp_position_error_z_mm": 0.47,
        "grasp_rotation_error_deg": 0.13, "camera_views": ["views/camera_views_0001.png"], "video": "cameras.mp4"}))
    png(out / "grasp" / "features.png")
    png(out / "grasp" / "views" / "camera_views_0001.png")
    (out / "grasp" / "cameras.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    (out / "draw").mkdir()
    (out / "draw" / "metrics.json").write_text(json.dumps({
        "command": "demo", "stage": "draw", "draw_phase": "done", "force_rms_error_N": 0.085,
        "plane_slope_error_deg": 0.20, "p_hat": [-0.051, 0.0167, 0.804], "p_true": [-0.0478, 0.0155, 0.8]}))
    png(out / "draw" / "force.png")
    return out


def test_every_link_and_image_of_the_page_resolves_offline(run_folder):
    page = write_run_page(run_folder)
    assert page == run_folder / "index.html"
    parsed = parse(page)
    targets = [value for _, _, value in parsed.links if not value.startswith("#")]
    assert targets, "the page links nothing"
    external = [v for v in targets if "://" in v or v.startswith("//")]
    assert not external, f"the page must open offline (no CDN, no absolute links): {external}"
    missing = [v for v in targets if not (run_folder / unquote(v)).is_file()]
    assert not missing, f"links that do not resolve in the run folder: {missing}"
    images = {unquote(v) for tag, name, v in parsed.links if tag == "img"}
    assert {"grasp/features.png", "draw/force.png", "grasp/views/camera_views_0001.png"} <= images, images
    videos = {unquote(v) for tag, name, v in parsed.links if tag == "video"}
    assert videos == {"grasp/cameras.mp4"}, videos
    hrefs = {unquote(v) for tag, name, v in parsed.links if tag == "a"}
    assert {"replay.html", "scenario.yaml"} <= hrefs, hrefs
    assert "<style>" in page.read_text() and "<script" not in page.read_text()


def test_the_page_sets_the_thesis_numbers_beside_ours(run_folder):
    text = " ".join(parse(write_run_page(run_folder)).text)
    assert "The thesis's numbers beside ours" in text
    assert f"{THESIS['grasp_image_error_px']:g} (sec. 3.2)" in text         # eq. 3.3 / sec. 3.2 rows
    assert "0.106" in text and "(eq. 3.3)" in text
    assert "Fig. 3.14" in text and "sec. 3.4" in text                       # the drawing's force and plane
    assert "< 10 mm" in text                                               # the calibration, ch. 4
    assert "name: default" in text, "the resolved scenario is shown"
    assert "task_success: yes" in text


def test_the_folder_can_be_moved(run_folder, tmp_path):
    write_run_page(run_folder)
    moved = tmp_path / "elsewhere"
    run_folder.rename(moved)
    parsed = parse(moved / "index.html")
    missing = [v for _, _, v in parsed.links if not v.startswith("#") and not (moved / unquote(v)).is_file()]
    assert not missing, missing


def test_a_folder_without_metrics_still_gets_a_page(tmp_path):
    text = " ".join(parse(write_run_page(tmp_path)).text)
    assert "no metrics.json" in text


def test_each_figure_says_what_it_shows_and_its_thesis_figure(run_folder):
    assert describe_file("features.png")[1] == "Fig. 3.7"
    assert describe_file("plane.png")[1] == "Fig. 3.15"
    assert describe_file("camera2_pose3_corners.png")[0].startswith("camera 2, calibration view pose3")
    assert describe_file("grasp/camera_views/t0002.8s.png")[0].startswith("both cameras at t = 2.8 s")
    assert describe_file("calibrate/camera_views/pose3.png")[0].startswith("calibration view pose3: both cameras")
    notes = figure_notes(run_folder)
    assert any(n.startswith("draw/force.png: ") and "Fig. 3.14" in n for n in notes), notes
    assert any(n.startswith("grasp/cameras.mp4") for n in notes), notes
    assert describe_file("features.png")[0].startswith("the u and v image coordinates")
