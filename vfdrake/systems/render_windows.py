"""Drake system: the cameras' render windows from what the trackers and detectors need.

Thin wrapper over :func:`vfdrake.vision.render_window.merge_windows`. Windowed rendering
(:mod:`vfdrake.vision.render_window`): each :class:`~vfdrake.systems.FeatureTracker` says which
raw-image window of each camera its next extraction reads (``render_window_request``), each
detector says when it waits for full frames (``full_frame_request``); this block gives each
camera of the station one request (``camera<k>_render_window``) for
:class:`~vfdrake.systems.station_sensors.CameraCapture`.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..vision.render_window import merge_windows

__all__ = ["RenderWindowRequests"]


class RenderWindowRequests(LeafSystem):
    """Combine window requests into one render window per camera.

    A camera renders a window when no full-frame request is up and at least one tracker asks
    for a window in it: the bounding box of all such windows. Otherwise (a detection waiting,
    or nothing tracked in that camera) it renders full frames. Stateless: the outputs are
    functions of the inputs (direct feedthrough; the inputs come from the trackers' and
    detectors' states and the camera's outputs depend only on its own state, so no loop).

    Parameters
    ----------
    num_cameras : int
    num_trackers : int
        Number of ``tracker<j>_request`` inputs.
    num_full_frame_requests : int
        Number of ``full_frame_request<m>`` inputs.

    Ports
    -----
    tracker1_request, ... (input, 5 num_cameras, px): a tracker's ``render_window_request``:
        per camera ``[use_window, u_min, v_min, u_max, v_max]``. Unconnected: no request.
    full_frame_request1, ... (input, 1): > 0.5 forces full frames in every camera (a
        detector's ``full_frame_request``). Unconnected: 0.
    camera1_render_window, ... (output, 5, px): ``[use_window, u_min, v_min, u_max, v_max]``
        for the station's ``camera<k>_render_window`` input (zeros: a full frame).
    """

    def __init__(self, num_cameras=2, num_trackers=1, num_full_frame_requests=1):
        super().__init__()
        for name, value in (("num_cameras", num_cameras), ("num_trackers", num_trackers),
                            ("num_full_frame_requests", num_full_frame_requests)):
            if int(value) != value or value < (1 if name == "num_cameras" else 0):
                raise ValueError(f"RenderWindowRequests: {name} must be a non-negative integer "
                                 f"(num_cameras >= 1), got {value!r}")
        self._C = int(num_cameras)
        self._trackers = [self.DeclareVectorInputPort(f"tracker{j + 1}_request", 5 * self._C)
                          for j in range(int(num_trackers))]
        self._full = [self.DeclareVectorInputPort(f"full_frame_request{m + 1}", 1)
                      for m in range(int(num_full_frame_requests))]
        for camera in range(self._C):
            self.DeclareVectorOutputPort(f"camera{camera + 1}_render_window", 5, self._make_calc(camera))

    def render_window(self, context, camera):
        """The request (5,) for ``camera`` (0-based) in ``context``."""
        if any(port.HasValue(context) and port.Eval(context)[0] > 0.5 for port in self._full):
            return np.zeros(5)
        windows = []
        for port in self._trackers:
            if port.HasValue(context):
                request = np.asarray(port.Eval(context), dtype=float)[5 * camera:5 * camera + 5]
                if request[0] > 0.5 and np.all(np.isfinite(request[1:])):
                    windows.append(request[1:])
        window = merge_windows(windows)
        return np.zeros(5) if window is None else np.concatenate([[1.0], window])

    def _make_calc(self, camera):
        def calc(context, output):
            output.SetFromVector(self.render_window(context, camera))
        return calc
