"""CameraViewLogger: the frames and vectors it logs, at its rate, within its memory bound."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageGrey8U

from vfdrake.systems.camera_view_logger import CameraViewLogger


def test_it_logs_the_delivered_images_and_vectors_every_period_and_keeps_at_most_max_frames():
    logger = CameraViewLogger(0.2, 2, (32, 24), {"features": 4}, max_frames=4)
    context = logger.CreateDefaultContext()
    for k in (1, 2):
        image = ImageGrey8U(32, 24)
        image.mutable_data[:, :, 0] = 10 * k
        logger.GetInputPort(f"camera{k}_image").FixValue(context, image)
    logger.GetInputPort("camera1_rendered_window").FixValue(context, [4.0, 5.0, 20.0, 15.0])
    logger.GetInputPort("features").FixValue(context, [1.0, 2.0, 3.0, 4.0])
    simulator = Simulator(logger, context)
    simulator.AdvanceTo(0.9)
    samples = logger.samples(context)
    assert [round(s.time, 6) for s in samples] == [0.0, 0.2, 0.4, 0.6], "every 0.2 s, the first four kept"
    assert logger.dropped(context) == 1, "the sample at 0.8 s is counted, not kept"
    first = samples[0]
    assert len(first.images) == 2 and first.images[0].shape == (24, 32)
    assert np.all(first.images[0] == 10) and np.all(first.images[1] == 20)
    assert not first.images[0].flags.writeable
    assert np.allclose(first.windows, [[4, 5, 20, 15], [0, 0, 32, 24]]), "unconnected window: the full frame"
    assert np.allclose(first.vectors["features"], [1, 2, 3, 4])


def test_without_images_it_logs_only_the_vectors_and_an_unconnected_vector_is_nan():
    logger = CameraViewLogger(0.5, 2, None, {"features": 2})
    context = logger.CreateDefaultContext()
    Simulator(logger, context).AdvanceTo(1.1)
    samples = logger.samples(context)
    assert len(samples) == 3 and samples[0].images == ()
    assert np.all(np.isnan(samples[0].vectors["features"]))
    with pytest.raises(ValueError, match="period"):
        CameraViewLogger(0.0, 2)
