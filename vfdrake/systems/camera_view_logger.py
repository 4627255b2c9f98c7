"""Drake system: logs every frame the cameras deliver (the rendered pixels only) and the tracking
state, for the annotated camera views and the video of a run (:mod:`vfdrake.analysis.camera_views`).

The log lives in the Context (abstract state): a periodic unrestricted update polls the cameras'
``capture_time`` ports at (at least) the cameras' frame rate; when camera 1 delivered a new frame
(a new capture time) it appends one sample: each camera's newest frame, cropped to the box the
camera rendered (with windowed rendering a delivered frame is white outside it: typically a
40x40 to 100x100 px crop; a full frame is kept whole), and the value of every logged vector
input. A camera whose frame did not change since the previous sample logs no pixels again.
Nothing outside the simulation writes into the log. Memory is bounded by ``max_bytes`` and
``max_frames`` (later samples are counted, not kept); ``frame_stride`` > 1 logs only every n-th
frame of camera 1 (full frames at the camera rate without windowed rendering would cost
154 kB per sample at 320x240).
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageGrey8U

__all__ = ["CameraViewLogger", "CameraViewSample", "FullFrameClock"]


class CameraViewSample(tuple):
    """One logged sample: ``(time s, images, windows, vectors, capture_times)``.

    ``images``: one entry per camera (empty without images): the pixels the camera rendered in
    its newest frame, an (v1 - v0, u1 - u0) uint8 read-only crop of box ``windows[c]``, or None
    when that frame is the one of the previous sample (not logged twice). ``windows`` (C, 4):
    the rendered boxes ``[u0, v0, u1, v1]`` px (exclusive ends; ``[0, 0, W, H]``: a full frame).
    ``vectors``: dict name -> read-only array. ``capture_times`` (C,): each camera's newest
    capture time, s (NaN: none yet)."""

    @property
    def time(self):
        return self[0]

    @property
    def images(self):
        return self[1]

    @property
    def windows(self):
        return self[2]

    @property
    def vectors(self):
        return self[3]

    @property
    def capture_times(self):
        return self[4]


class _Samples(tuple):
    """The log, oldest first. Immutable, so a copy of the state shares it (Drake copies a
    system's state before an unrestricted update; a deep copy of a list of images would cost
    more than the event)."""

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


class CameraViewLogger(LeafSystem):
    """Logs a sample at every new frame of camera 1 (each camera's newest frame, cropped to its
    rendered box, and the named vectors); counts every camera's delivered frames.

    Parameters
    ----------
    period : float
        Poll period, s: at most the cameras' frame period (e.g. 1/30 for 30 Hz cameras), so that
        no delivered frame is missed (a frame is a new value on ``camera<k>_capture_time``; two
        frames delivered within one period, possible only with capture jitter, count as one).
    num_cameras : int
    image_size : (W, H) or None
        The cameras' image size, px; None: no image inputs (projected features).
    vectors : dict of str -> int
        Name and size of each logged vector input (e.g. the tracker's ``feature_positions``).
    frame_stride : int
        Log every ``frame_stride``-th frame of camera 1 (1: every frame).
    max_frames : int
        At most this many samples are kept; later ones are counted (:meth:`dropped`).
    max_bytes : float
        At most this many bytes of pixels and vectors are kept; later samples are counted.

    Ports
    -----
    camera<k>_capture_time (input, 1, s): the capture time of the camera's delivered frame (NaN:
        none yet).
    camera<k>_image (input, ImageGrey8U; only with ``image_size``): the delivered frame.
    camera<k>_rendered_window (input, optional 4-vector px; only with ``image_size``): the rendered
        box of that frame (unconnected: the whole frame).
    <name> (input, vector of its size) for each entry of ``vectors``; unconnected: logged as NaN.
    """

    def __init__(self, period, num_cameras, image_size=None, vectors=None, frame_stride=1, max_frames=100000,
                 max_bytes=150e6):
        super().__init__()
        if not period > 0:
            raise ValueError(f"CameraViewLogger: period must be > 0 s, got {period}")
        if int(max_frames) < 1:
            raise ValueError(f"CameraViewLogger: max_frames must be >= 1, got {max_frames}")
        if int(frame_stride) < 1:
            raise ValueError(f"CameraViewLogger: frame_stride must be >= 1, got {frame_stride}")
        if not max_bytes > 0:
            raise ValueError(f"CameraViewLogger: max_bytes must be > 0, got {max_bytes}")
        self._period, self._cameras, self._max = float(period), int(num_cameras), int(max_frames)
        self._stride, self._max_bytes = int(frame_stride), float(max_bytes)
        self._size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        self._time_ports = [self.DeclareVectorInputPort(f"camera{k}_capture_time", 1)
                            for k in range(1, self._cameras + 1)]
        self._image_ports, self._window_ports = [], []
        if self._size is not None:
            for k in range(1, self._cameras + 1):
                self._image_ports.append(self.DeclareAbstractInputPort(
                    f"camera{k}_image", AbstractValue.Make(ImageGrey8U(*self._size))))
                self._window_ports.append(self.DeclareVectorInputPort(f"camera{k}_rendered_window", 4))
        self._vector_ports = {name: self.DeclareVectorInputPort(name, int(size))
                              for name, size in (vectors or {}).items()}
        C = self._cameras
        self._samples_index = self.DeclareAbstractState(AbstractValue.Make(_Samples()))
        # Per camera: delivered frames counted, the newest capture time seen, the capture time
        # of the last frame whose pixels were logged (NaN: none).
        self._frames_index = self.DeclareDiscreteState(np.zeros(C))
        self._seen_index = self.DeclareDiscreteState(np.full(C, np.nan))
        self._logged_index = self.DeclareDiscreteState(np.full(C, np.nan))
        self._bytes_index = self.DeclareDiscreteState(np.zeros(2))      # [bytes kept, samples not kept]
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._poll)

    @property
    def period(self):
        """Poll period, s."""
        return self._period

    @property
    def frame_stride(self):
        """Every how many frames of camera 1 a sample is logged."""
        return self._stride

    def _poll(self, context, state):
        times = np.array([port.Eval(context)[0] if port.HasValue(context) else np.nan for port in self._time_ports])
        seen = context.get_discrete_state(self._seen_index).get_value()
        new = np.isfinite(times) & ~(times == seen)
        if not new.any():
            return EventStatus.DidNothing()
        discrete = state.get_mutable_discrete_state()
        frames = context.get_discrete_state(self._frames_index).get_value() + new
        discrete.get_mutable_vector(self._frames_index).set_value(frames)
        discrete.get_mutable_vector(self._seen_index).set_value(np.where(new, times, seen))
        if not new[0] or (int(frames[0]) - 1) % self._stride:
            return EventStatus.Succeeded()
        kept_bytes, not_kept = context.get_discrete_state(self._bytes_index).get_value()
        samples = context.get_abstract_state(self._samples_index).get_value()
        logged = context.get_discrete_state(self._logged_index).get_value()
        images, windows, size = [], [], 0
        for c, (image_port, window_port) in enumerate(zip(self._image_ports, self._window_ports)):
            window = (np.asarray(window_port.Eval(context), float) if window_port.HasValue(context)
                      else np.array([0.0, 0.0, *self._size]))
            windows.append(window)
            if times[c] == logged[c] or not np.isfinite(times[c]):
                images.append(None)                      # the previous sample's frame (or none yet)
                continue
            u0, v0, u1, v1 = (int(round(x)) for x in window)
            crop = np.array(image_port.Eval(context).data[max(v0, 0):max(v1, 0), max(u0, 0):max(u1, 0), 0])
            crop.setflags(write=False)
            images.append(crop)
            size += crop.nbytes
        vectors = {}
        for name, port in self._vector_ports.items():
            value = np.array(port.Eval(context), float) if port.HasValue(context) else np.full(port.size(), np.nan)
            value.setflags(write=False)
            vectors[name] = value
            size += value.nbytes
        if len(samples) >= self._max or kept_bytes + size > self._max_bytes:
            discrete.get_mutable_vector(self._bytes_index).set_value([kept_bytes, not_kept + 1])
            return EventStatus.Succeeded()
        if self._image_ports:
            discrete.get_mutable_vector(self._logged_index).set_value(
                np.where([image is not None for image in images], times, logged))
        discrete.get_mutable_vector(self._bytes_index).set_value([kept_bytes + size, not_kept])
        times.setflags(write=False)
        sample = CameraViewSample((context.get_time(), tuple(images), np.array(windows).reshape(-1, 4), vectors,
                                   times))
        state.get_mutable_abstract_state(self._samples_index).set_value(_Samples(samples + (sample,)))
        return EventStatus.Succeeded()

    def samples(self, context):
        """The logged samples (tuple of :class:`CameraViewSample`, oldest first) of this system's
        ``context`` or of the root context."""
        context = self.GetMyContextFromRoot(context)
        return tuple(context.get_abstract_state(self._samples_index).get_value())

    def dropped(self, context):
        """How many samples were not kept (beyond ``max_frames`` or ``max_bytes``)."""
        context = self.GetMyContextFromRoot(context)
        return int(context.get_discrete_state(self._bytes_index).get_value()[1])

    def frames(self, context):
        """The frames each camera delivered (list of int, one per camera): every new capture time
        on its ``camera<k>_capture_time`` port."""
        context = self.GetMyContextFromRoot(context)
        return [int(n) for n in context.get_discrete_state(self._frames_index).get_value()]

    def logged_bytes(self, context):
        """Bytes of pixels and vectors held in the log."""
        context = self.GetMyContextFromRoot(context)
        return int(context.get_discrete_state(self._bytes_index).get_value()[0])


class FullFrameClock(LeafSystem):
    """Asks the cameras for full frames now and then, so that the camera views show the whole
    scene (and the ink) as the cameras rendered it, not only the trackers' windows.

    Output ``full_frame_request`` (1) is 1 while ``t mod period >= period - hold``, i.e. during the
    ``hold`` seconds before each multiple of ``period`` (long enough for a capture of every camera),
    else 0: a frame captured then is a full frame, the background of the camera views until the
    next one (:class:`CameraViewLogger` logs it whole); for a
    :class:`~vfdrake.systems.RenderWindowRequests` ``full_frame_request`` input. A full frame equals
    the windowed one inside the window (:class:`~vfdrake.systems.CameraCapture`), so the trackers
    measure the same; only the render costs more (about 15 ms instead of 3 ms per camera, once a
    period). Stateless: a function of time.
    """

    def __init__(self, period=1.0, hold=0.15):
        super().__init__()
        if not (period > 0 and 0 < hold < period):
            raise ValueError(f"FullFrameClock: need period > hold > 0 s, got period {period}, hold {hold}")
        self._period, self._hold = float(period), float(hold)
        self.DeclareVectorOutputPort("full_frame_request", 1, lambda context, output: output.SetAtIndex(
            0, 1.0 if (context.get_time() + 1e-9) % self._period >= self._period - self._hold else 0.0),
            prerequisites_of_calc={self.time_ticket()})
