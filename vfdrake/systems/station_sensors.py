"""Sensor LeafSystems of the station: camera capture (rendered images, or the known dots
projected without rendering), force/torque sensor, contact truth; and the pen-slip fault force.

Each is a thin wrapper: the math is in :mod:`vfdrake.sensor_models`, :mod:`vfdrake.vision.lens`,
:mod:`vfdrake.vision.image_noise` and :mod:`vfdrake.vision.projected_features`. They run at sensor rates (30 Hz cameras, the F/T sample
rate), never at the 1 kHz plant rate.
"""
from __future__ import annotations

import functools

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageGrey8U, ImageRgba8U

from ..camera import has_distortion
from ..sensor_models import ForceTorqueSensorModel
from ..vision.image_noise import add_image_noise
from ..vision.lens import apply_lens, lens_remap
from ..vision.projected_features import Occluders, noisy_measurement, project_features
from ..vision.render_window import NOT_RENDERED_GRAY, render_region, support_box

__all__ = ["CameraCapture", "ProjectedFeatureCapture", "ForceTorqueSensor", "TipContactForce", "PenSlipForce"]


@functools.lru_cache(maxsize=4096)
def _jitter_slot(seed, camera_index, frame, jitter_s, bound_s, resolution_s, slots, nominal_s):
    """Frame ``frame``'s capture jitter rounded to ``resolution_s`` (an int slot): a truncated
    normal seeded by (seed, camera, frame), never before t = 0. Memoized: every slot event of a
    frame asks for it (up to 2 slots + 1 times per frame)."""
    rng = np.random.default_rng([seed, camera_index, frame, 3])
    delta = jitter_s * rng.standard_normal()
    while abs(delta) > bound_s:                            # truncated normal
        delta = jitter_s * rng.standard_normal()
    slot = int(np.clip(round(delta / resolution_s), -slots, slots))
    if nominal_s + slot * resolution_s < -1e-12:           # no capture before t = 0
        slot = int(np.ceil(-nominal_s / resolution_s - 1e-9))
    return slot


class _FrameQueue(tuple):
    """A camera's captured frames, oldest first: ``(capture time, *payload)`` with read-only
    payload arrays. Immutable, so a copy of the state shares it: Drake copies a system's state
    before each of its unrestricted updates (with capture jitter up to 13 slot events per frame
    and camera), and a deep copy of a queue of images costs more than the event itself."""

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


class _FrameCapture(LeafSystem):
    """The frame schedule shared by the station's cameras (:class:`CameraCapture`, rendered images,
    and :class:`ProjectedFeatureCapture`, projected dots): periodic captures with an offset,
    capture jitter, latency, dropped and blinded frames, and the frames a known reader uses. A
    subclass declares its ports and implements ``_frame(context, frame)`` and ``_blinded_frame()``
    (the payload of a new frame: a tuple whose first entry is a numpy array, made read-only here;
    the queue holds ``(capture time, *payload)``). The behaviour is that documented on
    :class:`CameraCapture`."""

    def _init_schedule(self, who, period, offset, seed, camera_index, faults, latency, capture_jitter_s,
                       jitter_resolution_s, frame_period, frame_offset, reader_period):
        """State, parameter and capture events of the schedule (call first in ``__init__``)."""
        if latency < 0:
            raise ValueError(f"{who}: latency must be >= 0 s, got {latency}")
        if not (np.isfinite(capture_jitter_s) and capture_jitter_s >= 0):
            raise ValueError(f"{who}: capture_jitter_s must be >= 0 s, got {capture_jitter_s}")
        if not jitter_resolution_s > 0:
            raise ValueError(f"{who}: jitter_resolution_s must be > 0 s, got {jitter_resolution_s}")
        self._seed, self._camera_index = int(seed), int(camera_index)
        self._period, self._offset = float(period), float(offset)
        self._faults, self._latency = faults, float(latency)
        # Capture jitter: the camera's own schedule and one event per rounded offset m * resolution.
        self._jitter = float(capture_jitter_s)
        self._frame_period = float(frame_period) if frame_period is not None else self._period
        self._frame_offset = float(frame_offset) if frame_offset is not None else self._offset
        self._reader_period = float(reader_period) if reader_period else None
        self._resolution = float(jitter_resolution_s)
        self._jitter_bound = min(3.0 * self._jitter, 0.45 * self._frame_period)
        self._slots = int(np.floor(self._jitter_bound / self._resolution + 1e-9)) if self._jitter > 0 else 0
        # Frames captured but possibly not yet delivered: enough for the latency plus one.
        capture_period = self._frame_period if self._jitter > 0 else self._period
        self._depth = int(np.ceil(self._latency / capture_period)) + 2
        # Captured frames, oldest first: tuples (capture time, *payload).
        self._queue_index = self.DeclareAbstractState(AbstractValue.Make(_FrameQueue()))
        self._time_index = self.DeclareDiscreteState(np.array([-1.0]))  # index of the last capture event
        self._reads_index = self.DeclareAbstractParameter(AbstractValue.Make(np.zeros(0)))
        if self._jitter > 0:
            for m in range(-self._slots, self._slots + 1):
                slot_offset = (self._frame_offset + m * self._resolution) % self._frame_period
                self.DeclarePeriodicUnrestrictedUpdateEvent(self._frame_period, slot_offset, self._make_slot_event(m))
        else:
            self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._offset, self._capture)

    def _frame_tickets(self):
        """Prerequisites of an output of the delivered frame: the queue and the time."""
        return {self.abstract_state_ticket(self._queue_index), self.time_ticket()}

    def _declare_capture_time_output(self):
        self.DeclareVectorOutputPort("capture_time", 1, self._output_time, prerequisites_of_calc=self._frame_tickets())

    # ------------------------------------------------------------------ capture events
    def _capture(self, context, state):
        """The capture event without jitter: frame = the count of these events."""
        frame = int(context.get_discrete_state(self._time_index).get_value()[0]) + 1
        state.get_mutable_discrete_state().get_mutable_vector(self._time_index).set_value([frame])
        t = context.get_time()
        return self._take(context, state, frame, t, t + self._period)

    def _make_slot_event(self, m):
        def event(context, state):
            t = context.get_time()
            frame = int(round((t - m * self._resolution - self._frame_offset) / self._frame_period))
            if frame < 0 or self.jitter_slot(frame) != m:
                return EventStatus.DidNothing()           # another slot captures this frame
            state.get_mutable_discrete_state().get_mutable_vector(self._time_index).set_value([frame])
            return self._take(context, state, frame, t, self._next_capture_time(frame))
        return event

    def jitter_slot(self, frame):
        """The rounded jitter of ``frame`` in units of ``jitter_resolution_s`` (an int in
        [-slots, slots]; its capture is at ``t_frame + slot * resolution`` >= 0): a pure function
        of (seed, camera, frame), so nothing of it is state."""
        return _jitter_slot(self._seed, self._camera_index, int(frame), self._jitter, self._jitter_bound,
                            self._resolution, self._slots, self._frame_offset + int(frame) * self._frame_period)

    def capture_time_of(self, frame):
        """Capture time of frame ``frame`` of the camera's own schedule, s (with its jitter)."""
        nominal = self._frame_offset + int(frame) * self._frame_period
        return nominal + (self.jitter_slot(frame) * self._resolution if self._jitter > 0 else 0.0)

    def _next_capture_time(self, frame):
        """Capture time of the next frame after ``frame`` that is not dropped, s."""
        following = frame + 1
        while self._faults is not None and self._faults.dropped(following) and following < frame + 1000:
            following += 1
        return self.capture_time_of(following)

    def _take(self, context, state, frame, t, t_next):
        """Take (render and process, or project) and queue frame ``frame`` captured at ``t`` (the next
        one at ``t_next``)."""
        if self._faults is not None and self._faults.dropped(frame):
            return EventStatus.Succeeded()                    # no new frame: nothing rendered
        reads = context.get_abstract_parameter(self._reads_index).get_value()
        if len(reads) and not self._read(t, reads, t_next):
            return EventStatus.Succeeded()                    # no reader sees this frame
        if not len(reads) and self._jitter > 0 and self._reader_period and not self._read_periodic(t, t_next):
            return EventStatus.Succeeded()
        if self._faults is not None and self._faults.blinded(t):
            payload = self._blinded_frame()
        else:
            payload = self._frame(context, frame)
        payload[0].setflags(write=False)
        queue = context.get_abstract_state(self._queue_index).get_value()
        state.get_mutable_abstract_state(self._queue_index).set_value(
            _FrameQueue((queue + ((t, *payload),))[-self._depth:]))
        return EventStatus.Succeeded()

    # ------------------------------------------------------------------ which frames are rendered
    def set_read_times(self, context, times):
        """Render only the frames read at ``times`` (s) in the simulation of the ROOT ``context``;
        empty: every frame."""
        times = np.sort(np.asarray(times, dtype=float).ravel())
        if not np.all(np.isfinite(times)):
            raise ValueError(f"CameraCapture.set_read_times: read times must be finite, got {times}")
        self.GetMyMutableContextFromRoot(context).get_mutable_abstract_parameter(self._reads_index).set_value(times)

    def _read(self, t, reads, t_next=None):
        """Whether some read falls between the delivery of the frame captured at ``t`` and that of
        the next frame (captured at ``t_next``; default one period later): the frame that read
        sees, or its neighbour at a frame instant."""
        t_next = t + self._period if t_next is None else t_next
        delivered = t + self._latency
        k = np.searchsorted(reads, delivered - 1e-9)
        return k < len(reads) and reads[k] <= t_next + self._latency + 1e-9

    def _read_periodic(self, t, t_next):
        """:meth:`_read` for a reader sampling at every multiple of ``reader_period``."""
        h = self._reader_period
        n = np.ceil((t + self._latency - 1e-9) / h)
        return n * h <= t_next + self._latency + 1e-9

    # ------------------------------------------------------------------ outputs
    def _delivered(self, context):
        """(capture time, *payload) of the newest frame delivered by now, or None."""
        t = context.get_time()
        for entry in reversed(context.get_abstract_state(self._queue_index).get_value()):
            if entry[0] + self._latency <= t + 1e-9:
                return entry
        return None

    def _output_time(self, context, output):
        frame = self._delivered(context)
        output.SetAtIndex(0, np.nan if frame is None else frame[0])


class CameraCapture(_FrameCapture):
    """Samples a rendered color image at the camera's frame rate and outputs it in grayscale.

    Rendering happens only here, once per frame (the RgbdSensor renders on demand). Each frame
    goes through, in this order (pure maths in :mod:`vfdrake.vision.lens` and
    :mod:`vfdrake.vision.image_noise`):

    1. the lens (``K``, ``distortion`` = OpenCV's [k1, k2, p1, p2, k3], thesis App. A): the raw
       image at pixel (u, v) is the render, bilinearly sampled, at the ideal pixel
       ``undistort(u, v)`` (a ``cv2.remap`` table built once); with ``render_margin_px`` the
       input is a render that much larger on each side (principal point shifted by the margin),
       otherwise samples beyond the render's edge replicate its edge pixels;
    2. the optics' blur (``blur_sigma``) and the sensor: shot noise (``full_well_electrons`` at
       gray 255), read noise (``read_noise_gray``) and the additive noise ``noise_sigma``, then
       8-bit quantization. (The blur is optics and comes before the sensor's noise, which it
       would otherwise smooth.)

    Frame k's noise is seeded by (seed, camera_index, k), so runs are reproducible. Without a
    lens, shot or read noise the frames are those of the additive-noise model alone, bit for bit.

    Capture jitter (``capture_jitter_s`` > 0): frame j of the camera's own schedule
    (``frame_period``, ``frame_offset``; default ``period``, ``offset``) is captured at
    ``t_j + delta_j``, ``delta_j ~ N(0, capture_jitter_s)`` seeded by (seed, camera_index, j),
    truncated at +-min(3 sigma, 0.45 period) (frames stay in order) and rounded to
    ``jitter_resolution_s`` (the plant step: the scene is constant within a step, so a capture
    at the rounded time sees exactly what one at the unrounded time would). Drake events are
    at fixed times: one periodic event per possible rounded offset, each rendering only the
    frames whose offset it is (the render happens AT the jittered time, so the image content,
    the reported ``capture_time`` and the delivery all move with the jitter). Frame j's index
    is then the camera's own frame number, also for the noise seeds and the dropped frames.

    Faults (``faults``, a :class:`vfdrake.sensor_models.CameraFaultModel`): a dropped frame is
    not rendered and the outputs keep the previous image AND its capture time (a frame grabber
    reporting "no new frame"; a consumer tells it from a new frame by the capture time); a
    blinded frame is a new frame of uniform gray. ``latency`` (s) delays delivery: a frame
    captured at t_c is output from t_c + latency on (a camera whose images reach the controller
    later than the other's).

    Read times (:meth:`set_read_times`, a per-context parameter): when the only consumer reads
    the images at known times (the calibration's captures), only the frames it can see are
    rendered: those delivered in the interval up to the next frame's delivery before a read (both
    neighbours of a read at a frame instant). Other frames are counted but not rendered, like a
    frame the grabber skipped. Empty (the default): every frame is rendered. With jitter, a
    periodic reader (``reader_period``: samples at multiples of it, as the station's controller)
    is honoured the same way (without jitter the station gives such a reader a schedule of only
    the used frames, :func:`vfdrake.station.used_frame_schedule`).

    Windowed rendering (``render_camera`` given; :mod:`vfdrake.vision.render_window`): while
    the ``render_window`` input asks for a window, a frame renders only the region of the
    render that the window's output pixels are computed from (through the lens table, the
    blur's support and an edge pad, containing the principal point), with a
    ``ColorRenderCamera`` whose ``CameraInfo`` is that region, from the ``geometry_query``
    input; the RgbdSensor's full render is then not evaluated. The frame's pixels the window
    depends on go through the same lens table, blur and noise (the same draws,
    :func:`vfdrake.vision.image_noise.add_image_noise` ``crop_of``) as a full frame's, so
    inside the window it equals the full frame (the renderer's edge effects stay in the pad;
    measured: in the default scenario bit-identical in most frames, otherwise a pixel or two one
    gray level off); outside the window the frame is ``NOT_RENDERED_GRAY`` (white) and
    ``rendered_window`` tells the delivered box. Without a request, with the flag
    at 0, or without ``render_camera``, every frame is a full render as before.

    Ports
    -----
    color_image (input, ImageRgba8U): the RgbdSensor's color output, (width + 2 mx) x
        (height + 2 my) with ``render_margin_px`` = (mx, my).
    render_window (input, optional 5-vector): ``[use_window, u_min, v_min, u_max, v_max]``, px
        in the output image: the pixel centres the frame must deliver when ``use_window`` > 0.5
        (e.g. from :class:`vfdrake.systems.RenderWindowRequests`). Unconnected: full frames.
    geometry_query (input, QueryObject; only with ``render_camera``): the render SceneGraph's
        query output, for the window renders.
    image (output, ImageGrey8U): the last delivered grayscale frame (uint8; white before the first).
    capture_time (output, 1-vector, s): capture time of that frame (with jitter the jittered
        time; NaN before the first).
    rendered_window (output, 4-vector, px): ``[u0, v0, u1, v1]`` (exclusive ends) of the pixels
        of that frame that were rendered: ``[0, 0, width, height]`` for a full frame (and before
        the first); outside it the image is ``NOT_RENDERED_GRAY``.
    """

    def __init__(self, width, height, period, offset, noise_sigma=0.0, blur_sigma=0.0, seed=0,
                 camera_index=0, faults=None, latency=0.0, *, K=None, distortion=None, render_margin_px=(0, 0),
                 full_well_electrons=0.0, read_noise_gray=0.0, capture_jitter_s=0.0, jitter_resolution_s=1e-3,
                 frame_period=None, frame_offset=None, reader_period=None, render_camera=None):
        super().__init__()
        self._init_schedule("CameraCapture", period, offset, seed, camera_index, faults, latency, capture_jitter_s,
                            jitter_resolution_s, frame_period, frame_offset, reader_period)
        self._width, self._height = int(width), int(height)
        self._noise_sigma, self._blur_sigma = float(noise_sigma), float(blur_sigma)
        self._full_well, self._read_noise = float(full_well_electrons), float(read_noise_gray)
        self._margin = (int(render_margin_px[0]), int(render_margin_px[1]))
        if min(self._margin) < 0:
            raise ValueError(f"CameraCapture: render_margin_px must be >= 0, got {render_margin_px}")
        self._lens = None
        if has_distortion(distortion):
            if K is None:
                raise ValueError("CameraCapture: a lens distortion needs the camera's K (3, 3)")
            self._lens = lens_remap(K, distortion, (self._width, self._height), self._margin)
        self._sensor = self._full_well > 0 or self._read_noise > 0
        render_size = (self._width + 2 * self._margin[0], self._height + 2 * self._margin[1])
        self._render_size = render_size
        self._full_box = (0, 0, self._width, self._height)
        self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(*render_size)))
        self._window_port = self.DeclareVectorInputPort("render_window", 5)
        self._render_camera = None
        if render_camera is not None:
            # (ColorRenderCamera of the full render, parent FrameId, X_PB): what the RgbdSensor renders.
            camera, parent_frame, X_PB = render_camera
            intrinsics = camera.core().intrinsics()
            if (intrinsics.width(), intrinsics.height()) != render_size:
                raise ValueError(f"CameraCapture: render_camera is {intrinsics.width()}x{intrinsics.height()}, "
                                 f"expected the render size {render_size[0]}x{render_size[1]}")
            self._render_camera = (camera, parent_frame, X_PB)
            from pydrake.geometry import QueryObject
            self._query_port = self.DeclareAbstractInputPort("geometry_query", AbstractValue.Make(QueryObject()))
        self.DeclareAbstractOutputPort(
            "image", lambda: AbstractValue.Make(ImageGrey8U(self._width, self._height)), self._output_image,
            prerequisites_of_calc=self._frame_tickets())
        self._declare_capture_time_output()
        self.DeclareVectorOutputPort("rendered_window", 4, self._output_window,
                                     prerequisites_of_calc=self._frame_tickets())

    def _frame(self, context, frame):
        """(gray frame (H, W) uint8, rendered box (u0, v0, u1, v1)) of a new frame: the requested
        window, or the full frame."""
        window = self.requested_window(context)
        if window is None:
            return self._process(self.get_input_port(0).Eval(context), frame), self._full_box
        return self._process_window(context, window, frame)

    def _blinded_frame(self):
        return np.full((self._height, self._width), self._faults.blind_level, np.uint8), self._full_box

    @property
    def renders_windows(self):
        """Whether the capture can render windows (it was given a ``render_camera``)."""
        return self._render_camera is not None

    @property
    def image_size(self):
        """(width, height) of the output image, px."""
        return self._width, self._height

    # ------------------------------------------------------------------ image pipeline
    def requested_window(self, context):
        """The window ``[u_min, v_min, u_max, v_max]`` (px) the next frame renders in ``context``,
        or None for a full frame (no render camera, no request, flag 0, or a non-finite window)."""
        if self._render_camera is None or not self._window_port.HasValue(context):
            return None
        request = np.asarray(self._window_port.Eval(context), dtype=float)
        if not request[0] > 0.5 or not np.all(np.isfinite(request[1:])) or np.any(request[3:] < request[1:3]):
            return None
        if not self._query_port.HasValue(context):
            raise RuntimeError(f"CameraCapture {self.get_name()!r}: a render window was requested but the "
                               f"geometry_query input is not connected")
        return request[1:]

    def window_boxes(self, window):
        """(output box, render box) of a requested window (:func:`vfdrake.vision.render_window.render_region`)."""
        camera = self._render_camera[0]
        intrinsics = camera.core().intrinsics()
        return render_region(window, (self._width, self._height), self._render_size,
                             (intrinsics.center_x(), intrinsics.center_y()), self._margin, self._lens,
                             self._blur_sigma)

    def render_window_image(self, context, render_box):
        """The render (RGBA, (y1 - y0, x1 - x0, 4) uint8) of ``render_box`` = (x0, y0, x1, y1):
        the full render's camera with the image size of the box and the principal point shifted
        into it."""
        from pydrake.geometry import ColorRenderCamera, RenderCameraCore
        from pydrake.systems.sensors import CameraInfo
        camera, parent_frame, X_PB = self._render_camera
        core, intrinsics = camera.core(), camera.core().intrinsics()
        x0, y0, x1, y1 = render_box
        info = CameraInfo(x1 - x0, y1 - y0, intrinsics.focal_x(), intrinsics.focal_y(),
                          intrinsics.center_x() - x0, intrinsics.center_y() - y0)
        window_camera = ColorRenderCamera(RenderCameraCore(core.renderer_name(), info, core.clipping(),
                                                           core.sensor_pose_in_camera_body()), False)
        image = self._query_port.Eval(context).RenderColorImage(window_camera, parent_frame, X_PB)
        return np.asarray(image.data)

    def _process_window(self, context, window, frame):
        """(gray frame (H, W) uint8, output box) of a windowed frame: only the pixels the output
        box depends on (the box plus the blur's support) go through the lens table, the blur and
        the noise, with the full frame's draws; NOT_RENDERED_GRAY outside the box."""
        output_box, render_box = self.window_boxes(window)
        x0, y0, x1, y1 = render_box
        u0, v0, u1, v1 = output_box
        bu0, bv0, bu1, bv1 = support_box(output_box, self._blur_sigma, (self._width, self._height))
        gray_window = cv2.cvtColor(self.render_window_image(context, render_box), cv2.COLOR_RGBA2GRAY)
        if self._lens is not None:
            # The table's samples of the support, shifted into the window render (all inside it,
            # or at the full render's own border, which the window's border then is).
            part = apply_lens(gray_window.astype(np.float32), self._lens._replace(
                map_x=self._lens.map_x[bv0:bv1, bu0:bu1] - np.float32(x0),
                map_y=self._lens.map_y[bv0:bv1, bu0:bu1] - np.float32(y0)))
        else:
            mx, my = self._margin
            part = np.ascontiguousarray(gray_window[bv0 + my - y0:bv1 + my - y0, bu0 + mx - x0:bu1 + mx - x0])
        part = self._add_noise(part, frame, crop_of=(bv0, bu0, self._height, self._width))
        gray = np.full((self._height, self._width), NOT_RENDERED_GRAY, np.uint8)
        gray[v0:v1, u0:u1] = part[v0 - bv0:v1 - bv0, u0 - bu0:u1 - bu0]
        return gray, output_box

    def _process(self, color, frame):
        """The gray frame (H, W) uint8 of a render: lens, blur, sensor noise, quantization."""
        rgba = np.asarray(color.data)
        expected = (self._height + 2 * self._margin[1], self._width + 2 * self._margin[0])
        if rgba.shape[:2] != expected:
            raise RuntimeError(f"CameraCapture: rendered image is {rgba.shape[1]}x{rgba.shape[0]}, "
                               f"expected {expected[1]}x{expected[0]}")
        return self._sensor_image(cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY), frame)

    def _sensor_image(self, gray, frame):
        """Lens, blur, sensor noise and quantization of a gray render (render size) uint8."""
        if self._lens is not None:
            gray = apply_lens(gray.astype(np.float32), self._lens)     # unrounded until the sensor
        elif self._margin != (0, 0):
            mx, my = self._margin
            gray = np.ascontiguousarray(gray[my:my + self._height, mx:mx + self._width])
        return self._add_noise(gray, frame)

    def _add_noise(self, gray, frame, crop_of=None):
        """Blur, sensor noise and 8-bit quantization of frame ``frame`` (seeded by (seed, camera,
        frame)); ``crop_of`` = (v0, u0, H, W): ``gray`` is that crop of the frame and gets the full
        frame's draws there (:func:`vfdrake.vision.image_noise.add_image_noise`)."""
        if not (self._noise_sigma > 0 or self._blur_sigma > 0 or self._sensor or gray.dtype != np.uint8):
            return gray
        rng = np.random.default_rng([self._seed, self._camera_index, frame])
        return add_image_noise(gray, self._noise_sigma, rng, self._blur_sigma, fast=True,
                               full_well_electrons=self._full_well, read_noise_gray=self._read_noise,
                               crop_of=crop_of)

    def _output_image(self, context, output):
        image = output.get_mutable_value()
        frame = self._delivered(context)
        image.mutable_data[:, :, 0] = 255 if frame is None else frame[1]

    def _output_window(self, context, output):
        frame = self._delivered(context)
        output.SetFromVector(np.asarray(self._full_box if frame is None else frame[2], dtype=float))


class ProjectedFeatureCapture(_FrameCapture):
    """A camera that projects the known dots instead of rendering (``image.features: projected``).

    At each frame of the camera's schedule (the same schedule, capture jitter, latency, dropped
    and blinded frames as :class:`CameraCapture`, whose documentation applies) the known feature
    points are placed by the plant's body poses, projected through the camera's TRUE model (``K``,
    ``X_WC``, ``distortion``: this is the sensor's simulation, not the controller's knowledge),
    tested for visibility and given white centroid noise of ``centroid_sigma_px`` per axis,
    seeded by (seed, camera_index, frame) (:mod:`vfdrake.vision.projected_features`). A dropped
    frame keeps the previous measurement and its capture time; a blinded frame is a new frame in
    which nothing is visible.

    Parameters
    ----------
    body_poses_model : AbstractValue
        The plant's ``body_poses`` output value (``plant.get_body_poses_output_port().Allocate()``).
    body_indices : sequence of int, shape (N,)
        The body of each known point (index into the body poses).
    p_BF : array_like, shape (N, 3)
        Point centres in their bodies' frames, m.
    n_BF : array_like, shape (N, 3)
        Unit outward normals in the bodies' frames (NaN rows: no normal, e.g. a sphere).
    radius_m : array_like, shape (N,)
        Dot radii, m.
    K, X_WC, distortion, image_size
        The camera's true model: (3, 3) intrinsics (OpenCV convention), (4, 4) pose in the world,
        [k1, k2, p1, p2, k3] (or a prefix; empty: none), (width, height) px.
    period, offset, seed, camera_index, faults, latency, capture_jitter_s, jitter_resolution_s,
    frame_period, frame_offset, reader_period
        The frame schedule, as for :class:`CameraCapture`.
    centroid_sigma_px : float
        Centroid noise per axis, px.
    edge_margin_px, max_view_angle_deg : float
        Visibility test (:func:`vfdrake.vision.projected_features.project_features`).
    occluders : optional
        Shapes that hide a point whose line of sight they cut, attached to bodies: an object with
        ``body_indices`` (M,), ``X_BS`` (M, 4, 4), ``kind`` (M,) and ``size`` (M, 3)
        (:class:`vfdrake.station.FeatureOccluders`); None: no occlusion.

    Ports
    -----
    body_poses (input, abstract std::vector<RigidTransform>): the plant's body poses.
    features (output, 3 N): ``[u, v, radius]`` per known point of the last delivered frame, raw
        (distorted) image px, NaN where not visible (all NaN before the first frame).
    capture_time (output, 1, s): capture time of that frame (NaN before the first).
    """

    def __init__(self, body_poses_model, body_indices, p_BF, n_BF, radius_m, *, K, X_WC, distortion, image_size,
                 period, offset, seed=0, camera_index=0, faults=None, latency=0.0, capture_jitter_s=0.0,
                 jitter_resolution_s=1e-3, frame_period=None, frame_offset=None, reader_period=None,
                 centroid_sigma_px=0.0, edge_margin_px=2.0, max_view_angle_deg=75.0, occluders=None):
        super().__init__()
        self._init_schedule("ProjectedFeatureCapture", period, offset, seed, camera_index, faults, latency,
                            capture_jitter_s, jitter_resolution_s, frame_period, frame_offset, reader_period)
        self._bodies = np.asarray(body_indices, dtype=int).ravel()
        n = len(self._bodies)
        self._p_BF = np.asarray(p_BF, dtype=float).reshape(n, 3)
        self._n_BF = np.asarray(n_BF, dtype=float).reshape(n, 3)
        self._radius = np.broadcast_to(np.asarray(radius_m, dtype=float), (n,)).copy()
        self._K, self._X_WC = np.asarray(K, dtype=float), np.asarray(X_WC, dtype=float)
        if self._K.shape != (3, 3) or self._X_WC.shape != (4, 4):
            raise ValueError(f"ProjectedFeatureCapture: K must be (3, 3) and X_WC (4, 4), got {self._K.shape} "
                             f"and {self._X_WC.shape}")
        self._dist = list(distortion) if distortion else None
        self._size = (int(image_size[0]), int(image_size[1]))
        if not (np.isfinite(centroid_sigma_px) and centroid_sigma_px >= 0):
            raise ValueError(f"ProjectedFeatureCapture: centroid_sigma_px must be >= 0 px, got {centroid_sigma_px}")
        self._sigma = float(centroid_sigma_px)
        self._margin, self._max_angle = float(edge_margin_px), float(max_view_angle_deg)
        self._occluders = occluders if occluders is not None and len(occluders.kind) else None
        # Every body whose pose a frame needs (the points' and the occluders'), each read once.
        occluder_bodies = [] if self._occluders is None else np.asarray(self._occluders.body_indices, int).tolist()
        self._pose_bodies = sorted(set(self._bodies.tolist()) | set(occluder_bodies))
        self.DeclareAbstractInputPort("body_poses", body_poses_model)
        self.DeclareVectorOutputPort("features", 3 * n, self._output_features, prerequisites_of_calc=self._frame_tickets())
        self._declare_capture_time_output()

    def project(self, body_poses, frame):
        """The measurement (N, 3) of frame ``frame`` for the given body poses (a sequence of
        RigidTransform, indexed by body index)."""
        X_WB = {b: body_poses[b].GetAsMatrix4() for b in self._pose_bodies}        # each body once
        X = np.array([X_WB[b] for b in self._bodies.tolist()])
        p_W = np.einsum("nij,nj->ni", X[:, :3, :3], self._p_BF) + X[:, :3, 3]
        n_W = np.einsum("nij,nj->ni", X[:, :3, :3], self._n_BF)
        occluders = None
        if self._occluders is not None:
            o = self._occluders
            occluders = Occluders(np.array([X_WB[b] for b in o.body_indices.tolist()]) @ o.X_BS, o.kind, o.size)
        uv, radius_px, _ = project_features(self._K, self._dist, self._X_WC, p_W, n_W, self._radius, self._size,
                                            self._margin, self._max_angle, occluders)
        rng = np.random.default_rng([self._seed, self._camera_index, int(frame), 4])
        return noisy_measurement(uv, radius_px, self._sigma, rng)

    def _frame(self, context, frame):
        return (self.project(self.get_input_port(0).Eval(context), frame),)

    def _blinded_frame(self):
        return (np.full((len(self._bodies), 3), np.nan),)

    def _output_features(self, context, output):
        frame = self._delivered(context)
        output.SetFromVector(np.full(3 * len(self._bodies), np.nan) if frame is None else frame[1].ravel())


class ForceTorqueSensor(LeafSystem):
    """JR3-like F/T sensor on the weld joint between the flange and the gripper (thesis 1.2).

    Reads the plant's reaction force at the weld joint, F_CJc_Jc (on the gripper, by the flange,
    at the sensor frame S, expressed in S), negates it (action-reaction), so that after a tare
    the output is the wrench the environment exerts on the tool, and passes it through
    :class:`vfdrake.sensor_models.ForceTorqueSensorModel` (bias, drift, noise, low-pass).

    Ports
    -----
    reaction_forces (input, abstract std::vector<SpatialForce>): the plant's reaction forces.
    tare_request (input, optional 1-vector): while > 0.5 the sensor tares: the offset becomes the
        mean of the filtered signal over the request, averaged at the sensor's internal rate as
        its DSP does (one noisy reading would leave its noise as a bias; the mean of the
        controller's reads alone, one per control period when read as the thesis did, left
        0.09 N in the default drawing).
    wrench (output, 6-vector): [Fx, Fy, Fz, Mx, My, Mz] in the sensor frame S, N and N m,
        the environment's wrench on the tool (plus the tool's weight until tared).
    true_wrench (output, 6-vector): ground truth for evaluation: the same wrench noise-free,
        unfiltered and untared.

    ``offset`` (s) is the time of the first sample: a sensor read at the controller's samples
    (``force_sensor.synchronized``) samples one plant step before each of them.
    """

    def __init__(self, model_value, joint_index, model: ForceTorqueSensorModel, tare_time=-1.0, offset=0.0):
        super().__init__()
        self._joint_index = int(joint_index)
        self._model = model
        self._tare_time = float(tare_time)
        self.DeclareAbstractInputPort("reaction_forces", model_value)
        self.DeclareVectorInputPort("tare_request", 1)
        # state: filter state (6), tare offset (6), [sample index, tared flag], reading (6),
        #        sum of period means during a tare request (6), their count
        self._state_index = self.DeclareDiscreteState(np.zeros(27))
        self.DeclarePeriodicDiscreteUpdateEvent(model.sample_period, float(offset), self._update)
        self.DeclareVectorOutputPort("wrench", 6, self._output, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("true_wrench", 6, lambda context, output: output.SetFromVector(
            self.true_wrench(context)))

    def true_wrench(self, context):
        """Noise-free, untared wrench [F; M] in S from the reaction input (6,)."""
        forces = self.get_input_port(0).Eval(context)
        F = forces[self._joint_index]
        return -np.concatenate([F.translational(), F.rotational()])

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state_index).get_value()
        y, tare, k, tared = x[:6], x[6:12], int(x[12]), x[13]
        t = context.get_time()
        true = self.true_wrench(context)
        y_new, reading, period_mean = self._model.advance_with_readings(y if k > 0 else true, true, t, k)
        request = self.get_input_port(1).HasValue(context) and self.get_input_port(1).Eval(context)[0] > 0.5
        total, count = x[20:26].copy(), x[26]
        if request:
            total, count = total + period_mean, count + 1
            tare, tared = total / count, 1.0
        else:
            total, count = np.zeros(6), 0.0
            if tared == 0 and 0 <= self._tare_time <= t:
                tare, tared = reading.copy(), 1.0
        discrete_state.get_mutable_vector(self._state_index).set_value(
            np.concatenate([y_new, tare, [k + 1, tared], reading, total, [count]]))

    def _output(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        output.SetFromVector(x[14:20] - x[6:12])


class TipContactForce(LeafSystem):
    """Ground truth: the contact force on the pen tip, in the world frame (evaluation only).

    Sums the point-contact forces on the tip body's geometries from the plant's ContactResults.

    Ports
    -----
    contact_results (input, abstract ContactResults).
    force_W (output, 3-vector, N): force on the tip by whatever touches it, world frame.
    """

    def __init__(self, model_value, tip_body_index):
        super().__init__()
        self._tip = tip_body_index
        self.DeclareAbstractInputPort("contact_results", model_value)
        self.DeclareVectorOutputPort("force_W", 3, self._output)

    def _output(self, context, output):
        results = self.get_input_port(0).Eval(context)
        f = np.zeros(3)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            if info.bodyA_index() == self._tip:
                f -= info.contact_force()
            elif info.bodyB_index() == self._tip:
                f += info.contact_force()
        output.SetFromVector(f)


class PenSlipForce(LeafSystem):
    """Fault: a force on the pen body along its own axis for a short time (the pen slips in the
    gripper when it exceeds the pads' friction; the slip itself happens in Drake's contact).

    The force is a half-sine pulse ``F(t) = F_peak sin(pi (t - t0) / T)`` for t in [t0, t0 + T],
    applied at the pen body's origin along its +x axis (toward the tip; a negative peak pushes
    the pen back into the gripper, as an excessive drawing force would).

    Ports
    -----
    body_poses (input, abstract std::vector<RigidTransform>): the plant's body poses.
    applied_force (output, abstract std::vector<ExternallyAppliedSpatialForce>): for the plant's
        applied_spatial_force input.
    """

    def __init__(self, plant, pen_body, peak_force, start_time, duration):
        super().__init__()
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce
        self._body = pen_body
        self._peak, self._t0, self._T = float(peak_force), float(start_time), float(duration)
        self._make = ExternallyAppliedSpatialForce
        self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.DeclareAbstractOutputPort("applied_force", lambda: AbstractValue.Make([self._make()]), self._calc)

    def force_at(self, t):
        """Axial force on the pen at time t, N."""
        if not self._t0 <= t <= self._t0 + self._T:
            return 0.0
        return self._peak * np.sin(np.pi * (t - self._t0) / self._T)

    def _calc(self, context, output):
        from pydrake.multibody.math import SpatialForce
        applied = self._make()
        applied.body_index = self._body.index()
        applied.p_BoBq_B = np.zeros(3)
        F = self.force_at(context.get_time())
        if F != 0.0:
            X_WP = self.get_input_port(0).Eval(context)[int(self._body.index())]
            applied.F_Bq_W = SpatialForce(np.zeros(3), F * X_WP.rotation().col(0))
        else:
            applied.F_Bq_W = SpatialForce(np.zeros(3), np.zeros(3))
        output.set_value([applied])
