"""Drake system: windowed dot extraction + Kalman tracking in two (or more) cameras.

Thin wrapper over :func:`vfdrake.vision.dots.extract_dots` and
:func:`vfdrake.vision.kalman.tracker_step` (thesis section 2.3, eqs. 2.34-2.39). A periodic
discrete update at the controller period h reads both images, extracts each feature in a
window placed at its Kalman prediction (all windows of a camera's frame in one batched
``extract_dots`` call, issue 16) and advances the filter with the commanded image velocity. Bad images, NaN predictions, missing dots and gated measurements never raise: the
feature is reported invalid (``feature_valid`` = 0) and :meth:`FeatureTracker.feature_reasons`
says why.

With projected cameras (``measurement="points"``, ``scenario.image.features: projected``) the
inputs are the cameras' projected dot centroids instead of images and the windowed extraction is
the nearest projected dot inside the window; the Kalman tracking is the same.

Vector layout of every per-feature port: camera-major, ``[cam1 f1, cam1 f2, ..., cam2 f1, ...]``,
with (u, v) pairs for the 2-per-feature ports.

Lens distortion (``K`` and ``dist`` per camera, the calibration's): the blob centroids measured
in the raw images are undistorted (:func:`vfdrake.camera.undistort_pixels`) before the Kalman
filter, so every position, prediction and the IBVS live in ideal-pinhole pixels (those of the
image Jacobian and of the calibration's K); the windows for the next frame are placed at the
distorted prediction. Without them (or with zero coefficients) nothing is converted.

Windowed rendering (:mod:`vfdrake.vision.render_window`): ``render_window_request`` tells the
cameras which raw-image window the next update's search windows lie in, so that they render
only that (the thesis's 15x15 windows, sec. 2.3, moved into the renderer); the
``camera<k>_rendered_window`` inputs tell the tracker which pixels of a frame were rendered.
"""
from __future__ import annotations

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageGrey8U, ImageRgba8U

from ..camera import distort_pixels, has_distortion, undistort_pixels
from ..vision.dots import (DEFAULT_THRESHOLD, DEFAULT_WEIGHTING, DEFAULT_WINDOW, DOT_REASONS,
                           REASON_BAD_IMAGE, REASON_OK, REASON_WRONG_SIZE, extract_dots)
from ..vision.projected_features import POINT_REASON_NONE_IN_WINDOW, points_in_windows
from ..vision.kalman import (KalmanParameters, displacement_over, TRACK_LOST, TRACK_MEASURED, TRACK_REASONS,
                             TRACK_UNINITIALIZED, initial_state, tracker_step)
from ..vision.render_window import box_contains, tracking_window

__all__ = ["FeatureTracker"]

_REASON_NOT_CONNECTED = "image input is not connected"
_REASON_NO_NEW_FRAME = "no new frame (same capture time as the last one used)"
_REASON_UNIFORM = "uniform image (blinded, saturated or covered camera)"
_REASON_NOTHING_VISIBLE = "no projected dot visible (blinded camera, or none in view)"
_REASON_NOT_RENDERED = "search window not rendered (a windowed frame around other predictions)"
_EXTRA_DOT_REASONS = (_REASON_NOT_CONNECTED, _REASON_NO_NEW_FRAME, _REASON_UNIFORM, _REASON_NOT_RENDERED,
                      _REASON_NOTHING_VISIBLE, POINT_REASON_NONE_IN_WINDOW)
#: A gray-level standard deviation below this (on a 4x subsampled image) is no scene: a saturated
#: white or black frame, whose dark "dot" would otherwise fill the window at the prediction.
_UNIFORM_STD = 4.0
_ALL_DOT_REASONS = DOT_REASONS + _EXTRA_DOT_REASONS
_DOT_REASON_CODES = {reason: code for code, reason in enumerate(_ALL_DOT_REASONS)}


class FeatureTracker(LeafSystem):
    """Track ``num_features`` black dots in each of ``num_cameras`` images.

    Input ports
    -----------
    camera1_image, camera2_image, ... : Abstract ``ImageRgba8U`` (default) or ``ImageGrey8U``
        Colour images are converted with ``cv2.cvtColor(..., cv2.COLOR_RGBA2GRAY)``.
    camera1_features, camera2_features, ... : vector, size 3 N (``measurement="points"`` instead)
        A projected camera's measurement (:class:`vfdrake.systems.ProjectedFeatureCapture`):
        ``[u, v, radius]`` of the N known points, raw px, NaN where not visible. The windowed
        extraction is then :func:`vfdrake.vision.projected_features.points_in_windows` (the point
        nearest the prediction inside the window); everything after it is the same.
    predicted_image_velocity : vector, size 2 * num_features * num_cameras, px/s
        ``J'' rdot(k)``: the image velocity the commanded velocity screw would give (thesis eq.
        2.35 input). Optional: unconnected or NaN entries count as 0.
    track_initialization : vector, size 1 + 2 * F * C (optional)
        ``[id, positions (px, camera-major)]``, e.g. from a full-frame detector: when the id
        exceeds the one last used, the tracks with finite positions are (re)initialised there at
        the next update, which then measures from them (the detection's images are that
        update's images). Unconnected: only ``initial_positions``.
    camera1_capture_time, camera2_capture_time, ... : vector, size 1, s
        Optional: the capture time of the image on the camera's port. When connected, an image
        whose capture time equals the one used at the previous update (a dropped frame the
        grabber reports again) is not new data: that camera's features coast on the Kalman
        prediction (a miss) instead of measuring the old image as if it were current.
    camera1_rendered_window, camera2_rendered_window, ... : vector, size 4, px
        Optional: ``[u0, v0, u1, v1]`` (exclusive ends) of the pixels of the image that were
        rendered (a windowed frame, :class:`vfdrake.systems.station_sensors.CameraCapture`). The uniform-image
        test then looks only there, and a feature whose search window leaves the box is a miss
        (reason "search window not rendered"). Unconnected: the whole image. Not declared with
        ``measurement="points"``.

    Output ports
    ------------
    feature_positions : vector, size 2 * F * C, px
        Measured positions from the latest update; for features not measured there (missed,
        gated, lost) the Kalman prediction used for that frame.
    feature_valid : vector, size F * C, 0/1
        1 where the latest update measured the feature and the gate accepted it.
    feature_covariance : vector, size 2 * F * C, px^2
        Position variances P[0, 0] of ``predicted_feature_positions`` (they grow while coasting).
    predicted_feature_positions : vector, size 2 * F * C, px
        Kalman prediction xhat(k+1 | k): where the next windows go.
    feature_status : vector, size F * C
        Track status code, index into ``vfdrake.vision.kalman.TRACK_REASONS``.
    render_window_request : vector, size 5 C, px
        Per camera ``[use_window, u_min, v_min, u_max, v_max]`` in its raw image: the bounding
        box of the next update's search windows (the border retry's, at the distorted
        predictions) padded by the predicted motion, three standard deviations of the
        prediction and 2 px (:func:`vfdrake.vision.render_window.tracking_window`; the motion
        and the velocity's uncertainty over ``render_lead_periods``), from the state only.
        ``use_window`` is 0 for a camera with no active track (all uninitialised or lost):
        the tracker then needs nothing of that camera (a lost track is not searched again;
        re-acquiring it is a detection's job, which asks for full frames itself). Not declared
        with ``measurement="points"``.

    Parameters
    ----------
    num_features : int
        Features per camera.
    period : float
        Update period h in seconds (1/15 s in the thesis, 1/30 s at video rate).
    initial_positions : array_like, shape (C, F, 2) or (2 F C,), optional
        Start positions in pixels; without them every feature starts ``TRACK_UNINITIALIZED``
        until the ``track_initialization`` input gives them.
    num_cameras : int
    image_size : (int, int)
        Expected (width, height) of every image; another size makes its features invalid.
    image_type : {"rgba", "grey"}
    window, threshold, weighting
        Dot extraction settings (:func:`vfdrake.vision.dots.extract_dot`).
    border_retry_window : int, optional
        Window for re-extracting a region that touches the window border (default
        ``2 * window + 1``), so a foreign blob is gated at its true distance.
    kalman : KalmanParameters, optional
        Filter parameters; default the thesis's with ``period``.
    offset : float
        Time of the first update in seconds.
    K : sequence of array_like, shape (3, 3) each, optional
        Per camera the intrinsics (OpenCV convention) the distortion is undistorted with.
    dist : sequence of sequences of float, optional
        Per camera the lens distortion [k1, k2, p1, p2, k3] (or a prefix; empty or zeros: none).
        With a distortion every position port and ``initial_positions`` / ``track_initialization``
        are in ideal-pinhole pixels; the image windows are placed in the raw image.
    render_lead_periods : float
        How many control periods of predicted motion (and of the velocity's uncertainty) pad
        ``render_window_request``: a frame may be captured that much before the update that
        reads it (a late camera, a dropped frame). Default 2.
    measurement : {"image", "points"}
        What the camera ports carry: images (the extraction from pixels) or projected points
        (then nothing is rendered: no ``camera<k>_rendered_window`` inputs and no
        ``render_window_request`` output).
    num_points : int, optional
        With ``measurement="points"``: the known points N of each camera's measurement.
    compensate_capture_time : bool
        Time-stamped stereo (thesis 5.2): each camera's measurement, captured at its
        ``camera<k>_capture_time``, is predicted to the update instant with the Kalman model and
        the commanded image velocity (:func:`vfdrake.vision.kalman.displacement_over` over the
        measurement's age) before it is filtered, so that both cameras' features are images of
        the same instant however late or offset each camera is. Needs the capture-time ports;
        off: the measurement counts as taken at the update (the thesis's system).
    """

    def __init__(self, num_features, period, initial_positions=None, num_cameras=2,
                 image_size=(320, 240), image_type="rgba", window=DEFAULT_WINDOW,
                 threshold=DEFAULT_THRESHOLD, weighting=None, kalman=None, offset=0.0,
                 border_retry_window=None, K=None, dist=None, render_lead_periods=2.0, measurement="image",
                 num_points=None, compensate_capture_time=False):
        super().__init__()
        self._compensate = bool(compensate_capture_time)
        if measurement not in ("image", "points"):
            raise ValueError(f"measurement must be 'image' or 'points', got {measurement!r}")
        if measurement == "points" and (num_points is None or int(num_points) < 1):
            raise ValueError(f"measurement 'points' needs num_points >= 1 (the known points per camera), "
                             f"got {num_points!r}")
        self._measurement = measurement
        if int(num_features) != num_features or num_features < 1:
            raise ValueError(f"num_features must be a positive integer, got {num_features!r}")
        if int(num_cameras) != num_cameras or num_cameras < 1:
            raise ValueError(f"num_cameras must be a positive integer, got {num_cameras!r}")
        if image_type not in ("rgba", "grey"):
            raise ValueError(f"image_type must be 'rgba' or 'grey', got {image_type!r}")
        weighting = DEFAULT_WEIGHTING if weighting is None else weighting
        self._params = kalman if kalman is not None else KalmanParameters(period=float(period))
        if abs(self._params.period - period) > 1e-12:
            raise ValueError(f"kalman.period {self._params.period} differs from period {period}")
        self._F, self._C = int(num_features), int(num_cameras)
        self._P = self._F * self._C
        self._lenses = self._camera_lenses(K, dist)
        self._image_size = (int(image_size[0]), int(image_size[1]))
        self._image_type = image_type
        self._window, self._threshold, self._weighting = int(window), float(threshold), weighting
        self._retry = 2 * int(window) + 1 if border_retry_window is None else border_retry_window
        if not (np.isfinite(render_lead_periods) and render_lead_periods >= 0):
            raise ValueError(f"render_lead_periods must be >= 0 (control periods), got {render_lead_periods!r}")
        self._lead = float(render_lead_periods)
        extract_dots(np.zeros((1, 1), np.uint8), np.zeros((0, 2)), self._window, self._threshold,
                     weighting, border_retry_window=self._retry)  # validates the settings
        P = self._P
        # Discrete state layout (one group): x (4P), cov (8P), misses (P), status (P),
        # reported positions (2P), valid (P), dot reason code (P), last capture time used (C),
        # id of the last track initialization used (1).
        self._slices = {}
        start = 0
        for name, size in (("x", 4 * P), ("cov", 8 * P), ("misses", P), ("status", P),
                           ("positions", 2 * P), ("valid", P), ("dot_reason", P),
                           ("last_capture", self._C), ("init_id", 1)):
            self._slices[name] = slice(start, start + size)
            start += size
        initial = np.zeros(start)
        initial[self._slices["status"]] = TRACK_REASONS.index(TRACK_UNINITIALIZED)
        initial[self._slices["last_capture"]] = np.nan
        if initial_positions is not None:
            self._write_initial(initial, np.asarray(initial_positions, dtype=float).reshape(P, 2),
                                np.arange(P))
        self._state_index = self.DeclareDiscreteState(initial)

        if measurement == "image":
            model = ImageRgba8U(*self._image_size) if image_type == "rgba" else ImageGrey8U(*self._image_size)
            self._image_ports = [self.DeclareAbstractInputPort(f"camera{c + 1}_image", AbstractValue.Make(model))
                                 for c in range(self._C)]
        else:
            self._image_ports = [self.DeclareVectorInputPort(f"camera{c + 1}_features", 3 * int(num_points))
                                 for c in range(self._C)]
        self._velocity_port = self.DeclareVectorInputPort("predicted_image_velocity", 2 * P)
        self._init_port = self.DeclareVectorInputPort("track_initialization", 1 + 2 * P)
        self._capture_ports = [self.DeclareVectorInputPort(f"camera{c + 1}_capture_time", 1)
                               for c in range(self._C)]
        # Projected cameras render nothing: no rendered windows in, no render window requests out.
        self._rendered_ports = [self.DeclareVectorInputPort(f"camera{c + 1}_rendered_window", 4)
                                for c in range(self._C)] if measurement == "image" else []
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), float(offset), self._update)
        ticket = {self.xd_ticket()}
        for name, size, part in (("feature_positions", 2 * P, "positions"), ("feature_valid", P, "valid"),
                                 ("feature_covariance", 2 * P, None),
                                 ("predicted_feature_positions", 2 * P, None),
                                 ("feature_status", P, "status")):
            self.DeclareVectorOutputPort(name, size, self._make_calc(name, part),
                                         prerequisites_of_calc=ticket)
        if measurement == "image":
            self.DeclareVectorOutputPort("render_window_request", 5 * self._C, self._calc_render_window,
                                         prerequisites_of_calc=ticket)

    def _camera_lenses(self, K, dist):
        """Per camera (K (3, 3), dist (5,)) or None where there is no distortion."""
        if dist is None:
            return [None] * self._C
        if len(dist) != self._C:
            raise ValueError(f"dist: expected one distortion per camera ({self._C}), got {len(dist)}")
        lenses = []
        for c, d in enumerate(dist):
            if not has_distortion(d):
                lenses.append(None)
                continue
            if K is None or len(K) != self._C:
                raise ValueError(f"K: a distortion needs the intrinsics of each of the {self._C} cameras")
            K_c = np.asarray(K[c], dtype=float)
            if K_c.shape != (3, 3) or not np.all(np.isfinite(K_c)):
                raise ValueError(f"K[{c}]: expected a finite (3, 3) matrix, got shape {K_c.shape}")
            lenses.append((K_c, np.asarray(d, dtype=float)))
        return lenses

    # ------------------------------------------------------------------ state helpers
    def _unpack(self, vector):
        s, P = self._slices, self._P
        return (vector[s["x"]].reshape(P, 2, 2).copy(), vector[s["cov"]].reshape(P, 2, 2, 2).copy(),
                vector[s["misses"]].astype(int), vector[s["status"]].astype(int))

    def _write_initial(self, vector, uv, indices):
        s, P = self._slices, self._P
        x = vector[s["x"]].reshape(P, 2, 2)
        cov = vector[s["cov"]].reshape(P, 2, 2, 2)
        x0, cov0 = initial_state(uv, self._params)
        x[indices], cov[indices] = x0, cov0
        vector[s["x"]] = x.ravel()
        vector[s["cov"]] = cov.ravel()
        vector[s["misses"]][indices] = 0
        vector[s["status"]][indices] = TRACK_REASONS.index(TRACK_MEASURED)
        vector[s["positions"]].reshape(P, 2)[indices] = uv
        vector[s["valid"]][indices] = 0.0
        vector[s["dot_reason"]][indices] = DOT_REASONS.index(REASON_OK)

    def _make_calc(self, name, part):
        def calc(context, output):
            vector = context.get_discrete_state(self._state_index).get_value()
            if part is not None:
                output.SetFromVector(vector[self._slices[part]])
            elif name == "feature_covariance":
                cov = vector[self._slices["cov"]].reshape(self._P, 2, 2, 2)
                output.SetFromVector(cov[:, :, 0, 0].ravel())
            else:
                output.SetFromVector(vector[self._slices["x"]].reshape(self._P, 2, 2)[:, :, 0].ravel())
        return calc

    def _calc_render_window(self, context, output):
        output.SetFromVector(self.render_window_request(context))

    def render_window_request(self, context):
        """The ``render_window_request`` output's value (5 C,) from the state in ``context``."""
        vector = context.get_discrete_state(self._state_index).get_value()
        x, cov, _, status = self._unpack(vector)
        active = (status != TRACK_REASONS.index(TRACK_UNINITIALIZED)) & (status != TRACK_REASONS.index(TRACK_LOST))
        period = self._params.period * self._lead
        # Reach of the largest search window (the border retry's) around the rounded prediction.
        half = self._retry // 2 + 1.0
        sigma = np.sqrt(np.maximum(cov[:, :, 0, 0], 0.0)).max(axis=1) + \
            period * np.sqrt(np.maximum(cov[:, :, 1, 1], 0.0)).max(axis=1)
        speed = np.linalg.norm(x[:, :, 1], axis=1)
        request = np.zeros(5 * self._C)
        for camera in range(self._C):
            rows = slice(camera * self._F, (camera + 1) * self._F)
            uv = np.where(active[rows, None], x[rows, :, 0], np.nan)
            if self._lenses[camera] is not None:
                uv = distort_pixels(*self._lenses[camera], uv)
            window = tracking_window(uv, self._image_size, half, speed[rows], period, sigma[rows])
            if window is not None:
                request[5 * camera:5 * camera + 5] = np.concatenate([[1.0], window])
        return request

    def _rendered_box(self, context, camera):
        """(u0, v0, u1, v1) of the rendered pixels of the camera's image (the whole image when
        the ``rendered_window`` input is unconnected)."""
        full = (0, 0, self._image_size[0], self._image_size[1])
        if not self._rendered_ports or not self._rendered_ports[camera].HasValue(context):
            return full
        port = self._rendered_ports[camera]
        box = np.asarray(port.Eval(context), dtype=float)
        if not np.all(np.isfinite(box)):
            return full
        return tuple(int(b) for b in box)

    def _unrendered(self, windows, box):
        """Per row of ``windows`` (raw predictions, (F, 2) px), whether the largest search window
        at it (clipped to the image) leaves the rendered ``box``."""
        width, height = self._image_size
        if tuple(box) == (0, 0, width, height):
            return np.zeros(len(windows), dtype=bool)
        half = self._retry // 2
        outside = np.zeros(len(windows), dtype=bool)
        for i, (u, v) in enumerate(windows):
            if not (np.isfinite(u) and np.isfinite(v)):
                continue
            iu, iv = int(np.floor(u + 0.5)), int(np.floor(v + 0.5))
            search = (max(iu - half, 0), max(iv - half, 0), min(iu + half + 1, width), min(iv + half + 1, height))
            outside[i] = search[2] > search[0] and search[3] > search[1] and not box_contains(box, search)
        return outside

    def feature_reasons(self, context):
        """Per feature (camera-major) a string: the track status and, if not ok, the dot reason."""
        vector = context.get_discrete_state(self._state_index).get_value()
        reasons = []
        for status, dot in zip(vector[self._slices["status"]].astype(int),
                               vector[self._slices["dot_reason"]].astype(int)):
            text = TRACK_REASONS[status]
            if _ALL_DOT_REASONS[dot] != REASON_OK:
                text += f" ({_ALL_DOT_REASONS[dot]})"
            reasons.append(text)
        return reasons

    # ------------------------------------------------------------------ update
    def _gray(self, context, camera, box=None):
        """(gray image or None, reason) for one camera, its uniform test over ``box`` (u0, v0,
        u1, v1; default the whole image); never raises."""
        port = self._image_ports[camera]
        if not port.HasValue(context):
            return None, _REASON_NOT_CONNECTED
        try:
            image = port.Eval(context)
            data = np.asarray(image.data)
            if data.size == 0:
                return None, REASON_BAD_IMAGE
            if (image.width(), image.height()) != self._image_size:
                return None, REASON_WRONG_SIZE
            if self._image_type == "rgba":
                gray = cv2.cvtColor(data, cv2.COLOR_RGBA2GRAY)
            else:
                gray = np.ascontiguousarray(data[:, :, 0])
            u0, v0, u1, v1 = box if box is not None else (0, 0, gray.shape[1], gray.shape[0])
            if cv2.meanStdDev(gray[v0:v1:4, u0:u1:4])[1][0, 0] < _UNIFORM_STD:   # OpenCV: a third of numpy's std
                return None, _REASON_UNIFORM
            return gray, REASON_OK
        except Exception:  # noqa: BLE001 - any malformed image is reported, not raised
            return None, REASON_BAD_IMAGE

    def _points(self, context, camera):
        """(projected measurement (N, 3) or None, reason) for one camera; never raises."""
        port = self._image_ports[camera]
        if not port.HasValue(context):
            return None, _REASON_NOT_CONNECTED
        points = np.asarray(port.Eval(context), dtype=float).reshape(-1, 3)
        if not np.isfinite(points).any():
            return None, _REASON_NOTHING_VISIBLE
        return points, REASON_OK

    def _initialized(self, context, vector):
        """The state vector with the tracks of a new ``track_initialization`` written in."""
        if not self._init_port.HasValue(context):
            return vector
        init = self._init_port.Eval(context)
        if not init[0] > vector[self._slices["init_id"]][0]:
            return vector
        vector = vector.copy()
        uv = np.asarray(init[1:], float).reshape(self._P, 2)
        keep = np.isfinite(uv).all(axis=1)
        self._write_initial(vector, uv[keep], np.arange(self._P)[keep])
        vector[self._slices["init_id"]] = init[0]
        return vector

    def _update(self, context, discrete_state):
        s, F, P = self._slices, self._F, self._P
        vector = self._initialized(context, context.get_discrete_state(self._state_index).get_value())
        x, cov, misses, status = self._unpack(vector)
        prediction = x[:, :, 0]
        active = (status != TRACK_REASONS.index(TRACK_UNINITIALIZED)) & (
            status != TRACK_REASONS.index(TRACK_LOST))
        measured = np.full((P, 2), np.nan)
        measured_valid = np.zeros(P, dtype=bool)
        dot_reason = np.full(P, DOT_REASONS.index(REASON_OK))
        last_capture = vector[s["last_capture"]].copy()
        if active.any() and self._velocity_port.HasValue(context):
            command = np.asarray(self._velocity_port.Eval(context), dtype=float).reshape(P, 2)
            command = np.where(np.isfinite(command), command, 0.0)        # unconnected entries: 0
        else:
            command = np.zeros((P, 2))
        age = np.zeros(P)
        for camera in range(self._C):
            rows = slice(camera * F, (camera + 1) * F)
            capture_port = self._capture_ports[camera]
            if capture_port.HasValue(context):
                capture_time = float(capture_port.Eval(context)[0])
                if capture_time == last_capture[camera]:
                    dot_reason[rows] = _ALL_DOT_REASONS.index(_REASON_NO_NEW_FRAME)
                    continue
                last_capture[camera] = capture_time
                age[camera * F:(camera + 1) * F] = max(context.get_time() - capture_time, 0.0)
            if not active.any():
                continue            # idle (nothing initialised, or all lost): the images are not read
            box = self._rendered_box(context, camera)
            if self._measurement == "image":
                frame, problem = self._gray(context, camera, box)
            else:
                frame, problem = self._points(context, camera)
            if frame is None:
                dot_reason[rows] = _ALL_DOT_REASONS.index(problem)
                continue
            windows = np.where(active[rows, None], prediction[rows], np.nan)
            lens = self._lenses[camera]
            if lens is not None:
                windows = distort_pixels(*lens, windows)          # the prediction in the raw image
            unrendered = self._unrendered(windows, box)
            windows[unrendered] = np.nan                          # a miss, not a search in white
            if self._measurement == "image":
                result = extract_dots(frame, windows, self._window, self._threshold, self._weighting,
                                      expected_shape=(self._image_size[1], self._image_size[0]),
                                      border_retry_window=self._retry)
            else:
                result = points_in_windows(frame, windows, self._window)
            measured[rows] = result.uv if lens is None else undistort_pixels(*lens, result.uv)
            measured_valid[rows] = result.valid
            dot_reason[rows] = [_DOT_REASON_CODES[r] for r in result.reasons]
            dot_reason[rows] = np.where(unrendered, _ALL_DOT_REASONS.index(_REASON_NOT_RENDERED), dot_reason[rows])
            dot_reason[rows] = np.where(active[rows], dot_reason[rows], DOT_REASONS.index(REASON_OK))
        if not active.any():
            # Idle (nothing initialised, or all lost): tracker_step would freeze every track and
            # report its prediction, unmeasured; written directly (the same state, one Kalman
            # step less per sample for the tracker that is not in use).
            new = vector.copy()
            new[s["positions"]] = prediction.ravel()
            new[s["valid"]] = 0.0
            new[s["dot_reason"]] = dot_reason
            new[s["last_capture"]] = last_capture
            discrete_state.set_value(self._state_index, new)
            return
        if self._compensate and measured_valid.any():
            # The measurement of capture time t_c predicted to the update instant t (both cameras
            # then image the same instant): the model over the age t - t_c from the filter's velocity.
            measured = measured + displacement_over(age, x[:, :, 1], command, self._params.robot_time_constant)
        step = tracker_step(x, cov, misses, status, measured, measured_valid, command, self._params)
        accepted = step.status == TRACK_REASONS.index(TRACK_MEASURED)
        accepted &= measured_valid
        positions = np.where(accepted[:, None], measured, prediction)
        new = vector.copy()
        new[s["x"]] = step.x.ravel()
        new[s["cov"]] = step.cov.ravel()
        new[s["misses"]] = step.misses
        new[s["status"]] = step.status
        new[s["positions"]] = positions.ravel()
        new[s["valid"]] = accepted.astype(float)
        new[s["dot_reason"]] = dot_reason
        new[s["last_capture"]] = last_capture
        discrete_state.set_value(self._state_index, new)
