"""vfdrake.diagrams.common: the camera views' poll period and frame stride (memory bound)."""
import dataclasses as dc
from types import SimpleNamespace

import pytest

from vfdrake.diagrams.common import camera_view_frame_stride, camera_view_poll_period
from vfdrake.scenario import load_scenario


def station_of(windowed=True, features="rendered", jitter_s=None):
    s = load_scenario()
    if jitter_s is not None:
        s = dc.replace(s, cameras=[dc.replace(c, capture_jitter_s=jitter_s) for c in s.cameras])
    s = dc.replace(s, image=dc.replace(s.image, windowed_rendering=windowed))
    return SimpleNamespace(scenario=s, features=features)


def test_the_views_poll_fast_enough_that_no_two_frames_fall_in_one_poll():
    assert camera_view_poll_period(station_of(jitter_s=0.0)) == pytest.approx(1 / 30), "no jitter: the frame period"
    assert camera_view_poll_period(station_of(jitter_s=0.002)) == pytest.approx(1 / 60), \
        "2 ms jitter: frames as close as 33.3 - 12 ms: half the frame period"


def test_full_frames_at_the_camera_rate_are_subsampled_to_keep_60_s_under_100_MB():
    assert camera_view_frame_stride(station_of(windowed=True), 1 / 15) == 1, "windowed: crops, every frame"
    assert camera_view_frame_stride(station_of(features="projected"), 1 / 15) == 1, "no images: every frame"
    # 2 x 76.8 kB per frame: 15 Hz x 60 s = 138 MB -> every 2nd frame; 30 Hz: 276 MB -> every 3rd.
    assert camera_view_frame_stride(station_of(windowed=False), 1 / 15) == 2
    assert camera_view_frame_stride(station_of(windowed=False), 1 / 30) == 3
