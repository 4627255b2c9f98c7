"""Drake system: logs the cameras' delivered frames and the tracking state at a modest rate, for
the annotated camera views and the video of a run (:mod:`vfdrake.analysis.camera_views`).

The log lives in the Context (abstract state): a periodic unrestricted update appends the
frames delivered at that time and the value of every logged vector input; nothing outside the
simulation writes into it. Memory is bounded by ``max_frames`` (later samples are counted, not
kept): 320x240 gray frames of two cameras at 5 Hz are about 31 kB per second of simulation.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageGrey8U

__all__ = ["CameraViewLogger", "CameraViewSample", "FullFrameClock"]


class CameraViewSample(tuple):
    """One logged sample: ``(time s, images, windows, vectors)``; ``images`` a tuple of (H, W) uint8
    read-only arrays (empty without images), ``windows`` (C, 4) the rendered boxes, ``vectors`` a
    dict name -> read-only array."""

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


class _Samples(tuple):
    """The log, oldest first. Immutable, so a copy of the state shares it (Drake copies a
    system's state before an unrestricted update; a deep copy of a list of images would cost
    more than the event)."""

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


class CameraViewLogger(LeafSystem):
    """Samples the cameras' images and the named vectors every ``period`` seconds.

    Parameters
    ----------
    period : float
        Sample period, s (e.g. 0.2: every 6th frame of a 30 Hz camera).
    num_cameras : int
    image_size : (W, H) or None
        The cameras' image size, px; None: no image inputs (projected features).
    vectors : dict of str -> int
        Name and size of each logged vector input (e.g. the tracker's ``feature_positions``).
    max_frames : int
        At most this many samples are kept; later ones are counted (:meth:`dropped`).

    Ports
    -----
    camera<k>_image (input, ImageGrey8U; only with ``image_size``): the delivered frame.
    camera<k>_rendered_window (input, optional 4-vector px; only with ``image_size``): the rendered
        box of that frame (unconnected: the whole frame).
    <name> (input, vector of its size) for each entry of ``vectors``; unconnected: logged as NaN.
    """

    def __init__(self, period, num_cameras, image_size=None, vectors=None, max_frames=1000):
        super().__init__()
        if not period > 0:
            raise ValueError(f"CameraViewLogger: period must be > 0 s, got {period}")
        if int(max_frames) < 1:
            raise ValueError(f"CameraViewLogger: max_frames must be >= 1, got {max_frames}")
        self._period, self._cameras, self._max = float(period), int(num_cameras), int(max_frames)
        self._size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        self._image_ports, self._window_ports = [], []
        if self._size is not None:
            for k in range(1, self._cameras + 1):
                self._image_ports.append(self.DeclareAbstractInputPort(
                    f"camera{k}_image", AbstractValue.Make(ImageGrey8U(*self._size))))
                self._window_ports.append(self.DeclareVectorInputPort(f"camera{k}_rendered_window", 4))
        self._vector_ports = {name: self.DeclareVectorInputPort(name, int(size))
                              for name, size in (vectors or {}).items()}
        self._samples_index = self.DeclareAbstractState(AbstractValue.Make(_Samples()))
        self._count_index = self.DeclareDiscreteState(np.zeros(1))       # samples taken, kept or not
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._sample)

    @property
    def period(self):
        """Sample period, s."""
        return self._period

    def _sample(self, context, state):
        count = context.get_discrete_state(self._count_index).get_value()[0] + 1
        state.get_mutable_discrete_state().get_mutable_vector(self._count_index).set_value([count])
        samples = context.get_abstract_state(self._samples_index).get_value()
        if len(samples) >= self._max:
            return EventStatus.Succeeded()
        images, windows = [], []
        for image_port, window_port in zip(self._image_ports, self._window_ports):
            data = np.array(image_port.Eval(context).data[:, :, 0])
            data.setflags(write=False)
            images.append(data)
            windows.append(np.asarray(window_port.Eval(context), float) if window_port.HasValue(context)
                           else np.array([0.0, 0.0, *self._size]))
        vectors = {}
        for name, port in self._vector_ports.items():
            value = np.array(port.Eval(context), float) if port.HasValue(context) else np.full(port.size(), np.nan)
            value.setflags(write=False)
            vectors[name] = value
        sample = CameraViewSample((context.get_time(), tuple(images), np.array(windows).reshape(-1, 4), vectors))
        state.get_mutable_abstract_state(self._samples_index).set_value(_Samples(samples + (sample,)))
        return EventStatus.Succeeded()

    def samples(self, context):
        """The logged samples (tuple of :class:`CameraViewSample`, oldest first) of this system's
        ``context`` or of the root context."""
        context = self.GetMyContextFromRoot(context)
        return tuple(context.get_abstract_state(self._samples_index).get_value())

    def dropped(self, context):
        """How many samples were not kept (beyond ``max_frames``)."""
        context = self.GetMyContextFromRoot(context)
        kept = len(context.get_abstract_state(self._samples_index).get_value())
        return int(context.get_discrete_state(self._count_index).get_value()[0]) - kept


class FullFrameClock(LeafSystem):
    """Asks the cameras for full frames now and then, so that the camera views show the whole
    scene (and the ink) as the cameras rendered it, not only the trackers' windows.

    Output ``full_frame_request`` (1) is 1 while ``t mod period >= period - hold``, i.e. during the
    ``hold`` seconds before each multiple of ``period`` (long enough for a capture of every camera),
    else 0: the frame a :class:`CameraViewLogger` sampling at multiples of ``period`` reads then is
    a full frame (its update at t sees the state before the captures at t); for a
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
