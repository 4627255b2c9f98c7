"""Time-stamped stereo measured in the drawing diagram (vfdrake/runs/stereo_timing.py, issue 20 item 1)."""
import json

import pytest

from vfdrake.errors import BadInputError
from vfdrake.runs.stereo_timing import run_stereo_timing


def test_an_offset_beyond_a_frame_is_refused(tmp_path):
    with pytest.raises(BadInputError, match="within one frame period"):
        run_stereo_timing(None, tmp_path, offsets_s=(0.04,), speed_factors=(1.0,))


@pytest.mark.slow
def test_compensation_cuts_the_moving_markers_stereo_error(tmp_path):
    """Camera 2 33 ms late, twice the default transport speed: the compensated features
    triangulate the marker at least 2x closer to the truth while it moves (measured here: see
    README's status table), in the same diagram and with projected features."""
    metrics = {}
    rows = run_stereo_timing(None, tmp_path, offsets_s=(0.033,), speed_factors=(2.0,), sim_seconds=4.5,
                             metrics=metrics)
    off, on = rows
    assert not off["compensation"] and on["compensation"]
    assert off["transport_rms_mm"] > 2.0 * on["transport_rms_mm"], (
        f"transport: {off['transport_rms_mm']:.2f} mm without, {on['transport_rms_mm']:.2f} mm with compensation")
    assert metrics["stereo_timing_33ms_x2_transport_ratio"] == pytest.approx(off["transport_rms_mm"] / on["transport_rms_mm"])
    assert json.loads((tmp_path / "stereo_timing.json").read_text())[1]["compensation"] is True
    assert "| 33 ms | x2 | transport |" in (tmp_path / "stereo_timing.md").read_text()
