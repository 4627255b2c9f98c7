"""RenderWindowRequests: the trackers' windows merged per camera, full frames for a detection."""
import numpy as np
import pytest

from vfdrake.systems import RenderWindowRequests


def requests_for(tracker_requests, full_frame):
    system = RenderWindowRequests(num_cameras=2, num_trackers=len(tracker_requests), num_full_frame_requests=1)
    context = system.CreateDefaultContext()
    for j, request in enumerate(tracker_requests, start=1):
        if request is not None:
            system.GetInputPort(f"tracker{j}_request").FixValue(context, request)
    if full_frame is not None:
        system.GetInputPort("full_frame_request1").FixValue(context, [full_frame])
    return [system.GetOutputPort(f"camera{k}_render_window").Eval(context) for k in (1, 2)]


def test_the_cameras_windows_are_the_bounding_boxes_of_the_trackers_requests():
    grasp = [1, 10, 20, 30, 40, 0, 0, 0, 0, 0]                # camera 2: nothing tracked
    draw = [1, 25, 5, 50, 35, 1, 100, 100, 120, 110]
    camera1, camera2 = requests_for([grasp, draw], 0.0)
    np.testing.assert_allclose(camera1, [1, 10, 5, 50, 40])
    np.testing.assert_allclose(camera2, [1, 100, 100, 120, 110])


def test_a_waiting_detection_or_no_request_gives_full_frames():
    draw = [1, 25, 5, 50, 35, 1, 100, 100, 120, 110]
    assert all(np.all(w == 0) for w in requests_for([draw], 1.0)), "a detection waits: full frames"
    assert all(np.all(w == 0) for w in requests_for([None], None)), "unconnected: full frames"
    assert all(np.all(w == 0) for w in requests_for([[0.0] * 10], 0.0)), "nothing tracked: full frames"


def test_bad_sizes_are_refused_by_name():
    with pytest.raises(ValueError, match="num_trackers"):
        RenderWindowRequests(2, -1, 1)
