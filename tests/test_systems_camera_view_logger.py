"""CameraViewLogger: a sample per new frame of camera 1 (the rendered crop of each camera's newest
frame and the vectors), every delivered frame counted, within its memory bound."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.sensors import ImageGrey8U

from vfdrake.systems.camera_view_logger import CameraViewLogger


class FrameClock(LeafSystem):
    """A camera's capture time: frames every ``period`` from ``offset`` on (NaN before the first)."""

    def __init__(self, period, offset):
        super().__init__()
        self.DeclareVectorOutputPort("capture_time", 1, lambda context, output: output.SetAtIndex(
            0, np.nan if context.get_time() < offset - 1e-12
            else offset + period * np.floor((context.get_time() - offset) / period + 1e-9)),
            prerequisites_of_calc={self.time_ticket()})


def run_logger(seconds, image_size=(32, 24), windows=((4, 5, 20, 15), None), stride=1, max_bytes=150e6,
               periods=(1 / 15, 1 / 15)):
    """A logger polled at 30 Hz, fed by two cameras delivering at ``periods`` (camera 2 11 ms
    late), constant images (gray 10 and 20) and a constant 4-vector."""
    builder = DiagramBuilder()
    logger = builder.AddSystem(CameraViewLogger(1 / 30, 2, image_size, {"features": 4}, frame_stride=stride,
                                                max_bytes=max_bytes))
    for k, (period, offset) in enumerate(zip(periods, (0.0, 0.011)), start=1):
        clock = builder.AddSystem(FrameClock(period, offset))
        builder.Connect(clock.get_output_port(), logger.GetInputPort(f"camera{k}_capture_time"))
    features = builder.AddSystem(ConstantVectorSource([1.0, 2.0, 3.0, 4.0]))
    builder.Connect(features.get_output_port(), logger.GetInputPort("features"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sub = logger.GetMyContextFromRoot(context)
    if image_size is not None:
        for k in (1, 2):
            image = ImageGrey8U(*image_size)
            image.mutable_data[:, :, 0] = 10 * k
            logger.GetInputPort(f"camera{k}_image").FixValue(sub, image)
            if windows[k - 1] is not None:
                logger.GetInputPort(f"camera{k}_rendered_window").FixValue(sub, np.array(windows[k - 1], float))
    Simulator(diagram, context).AdvanceTo(seconds)
    return logger, context


def test_a_sample_per_new_frame_of_camera_1_with_each_cameras_rendered_crop_and_every_frame_counted():
    logger, context = run_logger(1.0)
    samples = logger.samples(context)
    # Frames at 0, 1/15, ... (camera 1) and 11 ms later (camera 2); this clock delivers a frame at
    # its capture time, so the poll at k/15 sees camera 1's frame k (the station's captures are
    # events: a poll then sees the frame at the next poll). The poll at 1.0 s is the next step's.
    assert logger.frames(context) == [15, 15], "every delivered frame of 0-0.934 s (camera 2: to 0.945 s)"
    assert len(samples) == 15, "one sample per frame of camera 1"
    assert np.allclose([s.time for s in samples], [k / 15 for k in range(15)])
    assert np.allclose([s.capture_times[0] for s in samples], [k / 15 for k in range(15)])
    first = samples[0]
    assert first.images[0].shape == (10, 16) and np.all(first.images[0] == 10), "camera 1: its window's crop"
    assert first.images[1] is None and np.isnan(first.capture_times[1]), "camera 2: no frame yet at 0 s"
    second = samples[1]
    assert second.images[1].shape == (24, 32) and np.all(second.images[1] == 20), "unconnected window: the full frame"
    assert not first.images[0].flags.writeable
    assert np.allclose(first.windows, [[4, 5, 20, 15], [0, 0, 32, 24]])
    assert np.allclose(first.vectors["features"], [1, 2, 3, 4])
    assert logger.logged_bytes(context) == 15 * (160 + 32) + 14 * 768
    assert logger.dropped(context) == 0


def test_a_camera_without_a_new_frame_logs_no_pixels_and_the_stride_and_the_byte_bound_hold():
    logger, context = run_logger(1.0, periods=(1 / 15, 2 / 15))
    samples = logger.samples(context)
    assert logger.frames(context) == [15, 8]
    assert [s.images[1] is None for s in samples[1:5]] == [False, True, False, True], \
        "camera 2 delivers every other sample: the frame in between is the previous one's"
    logger, context = run_logger(1.0, stride=3)
    assert len(logger.samples(context)) == 5 and logger.frames(context) == [15, 15], "every 3rd frame logged"
    logger, context = run_logger(1.0, max_bytes=4 * 960)
    assert len(logger.samples(context)) == 4 and logger.dropped(context) == 11, "later samples counted, not kept"


def test_without_images_it_logs_the_vectors_at_every_frame_and_bad_arguments_are_named():
    logger, context = run_logger(0.5, image_size=None)
    samples = logger.samples(context)
    assert len(samples) == 8 and samples[0].images == () and samples[0].windows.shape == (0, 4)
    assert logger.frames(context) == [8, 7], "camera 2's frame of 0.478 s is seen at 0.5 s, after the run"
    with pytest.raises(ValueError, match="period"):
        CameraViewLogger(0.0, 2)
    with pytest.raises(ValueError, match="frame_stride"):
        CameraViewLogger(0.1, 2, frame_stride=0)
