"""Sensor LeafSystems of the station: camera capture, force/torque sensor, contact truth; and
the pen-slip fault force.

Each is a thin wrapper: the math is in :mod:`vfdrake.sensor_models` and
:mod:`vfdrake.vision.image_noise`. They run at sensor rates (30 Hz cameras, the F/T sample
rate), never at the 1 kHz plant rate.
"""
from __future__ import annotations

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageGrey8U, ImageRgba8U

from ..sensor_models import ForceTorqueSensorModel
from ..vision.image_noise import add_image_noise

__all__ = ["CameraCapture", "ForceTorqueSensor", "TipContactForce", "PenSlipForce"]


class CameraCapture(LeafSystem):
    """Samples a rendered color image at the camera's frame rate and outputs it in grayscale.

    Rendering happens only here, once per frame (the RgbdSensor renders on demand). Gray-level
    noise of ``noise_sigma`` (and optional blur) makes the image realistic; frame k's noise is
    seeded by (seed, camera_index, k), so runs are reproducible.

    Faults (``faults``, a :class:`vfdrake.sensor_models.CameraFaultModel`): a dropped frame is
    not rendered and the outputs keep the previous image AND its capture time (a frame grabber
    reporting "no new frame"; a consumer tells it from a new frame by the capture time); a
    blinded frame is a new frame of uniform gray. ``latency`` (s) delays delivery: a frame
    captured at t_c is output from t_c + latency on (a camera whose images reach the controller
    later than the other's).

    Read times (:meth:`set_read_times`, a per-context parameter): when the only consumer reads
    the images at known times (the calibration's captures), only the frames it can see are
    rendered: those delivered in the last frame period up to a read (both neighbours of a read at
    a frame instant). Other frames are counted but not rendered, like a frame the grabber
    skipped. Empty (the default): every frame is rendered.

    Ports
    -----
    color_image (input, ImageRgba8U): the RgbdSensor's color output.
    image (output, ImageGrey8U): the last delivered grayscale frame (uint8; white before the first).
    capture_time (output, 1-vector, s): capture time of that frame (NaN before the first).
    """

    def __init__(self, width, height, period, offset, noise_sigma=0.0, blur_sigma=0.0, seed=0,
                 camera_index=0, faults=None, latency=0.0):
        super().__init__()
        if latency < 0:
            raise ValueError(f"CameraCapture: latency must be >= 0 s, got {latency}")
        self._width, self._height = int(width), int(height)
        self._noise_sigma, self._blur_sigma = float(noise_sigma), float(blur_sigma)
        self._seed, self._camera_index = int(seed), int(camera_index)
        self._period, self._offset = float(period), float(offset)
        self._faults, self._latency = faults, float(latency)
        # Frames captured but possibly not yet delivered: enough for the latency plus one.
        self._depth = int(np.ceil(self._latency / self._period)) + 2
        self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(self._width, self._height)))
        # Captured frames, oldest first: tuples (capture time, gray image (H, W) uint8).
        self._queue_index = self.DeclareAbstractState(AbstractValue.Make(()))
        self._time_index = self.DeclareDiscreteState(np.array([-1.0]))  # index of the last capture event
        self._reads_index = self.DeclareAbstractParameter(AbstractValue.Make(np.zeros(0)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._offset, self._capture)
        tickets = {self.abstract_state_ticket(self._queue_index), self.time_ticket()}
        self.DeclareAbstractOutputPort(
            "image", lambda: AbstractValue.Make(ImageGrey8U(self._width, self._height)), self._output_image,
            prerequisites_of_calc=tickets)
        self.DeclareVectorOutputPort("capture_time", 1, self._output_time, prerequisites_of_calc=tickets)

    def _capture(self, context, state):
        frame = int(context.get_discrete_state(self._time_index).get_value()[0]) + 1
        state.get_mutable_discrete_state().get_mutable_vector(self._time_index).set_value([frame])
        t = context.get_time()
        if self._faults is not None and self._faults.dropped(frame):
            return EventStatus.Succeeded()                    # no new frame: nothing rendered
        reads = context.get_abstract_parameter(self._reads_index).get_value()
        if len(reads) and not self._read(t, reads):
            return EventStatus.Succeeded()                    # no reader sees this frame
        if self._faults is not None and self._faults.blinded(t):
            gray = np.full((self._height, self._width), self._faults.blind_level, np.uint8)
        else:
            color = self.get_input_port(0).Eval(context)
            rgba = np.asarray(color.data)
            if rgba.shape[0] != self._height or rgba.shape[1] != self._width:
                raise RuntimeError(f"CameraCapture: rendered image is {rgba.shape[1]}x{rgba.shape[0]}, "
                                   f"expected {self._width}x{self._height}")
            gray = cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)
            rng = np.random.default_rng([self._seed, self._camera_index, frame])
            if self._noise_sigma > 0 or self._blur_sigma > 0:
                gray = add_image_noise(gray, self._noise_sigma, rng, self._blur_sigma, fast=True)
        gray.setflags(write=False)
        queue = context.get_abstract_state(self._queue_index).get_value()
        state.get_mutable_abstract_state(self._queue_index).set_value((queue + ((t, gray),))[-self._depth:])
        return EventStatus.Succeeded()

    def set_read_times(self, context, times):
        """Render only the frames read at ``times`` (s) in the simulation of the ROOT ``context``;
        empty: every frame."""
        times = np.sort(np.asarray(times, dtype=float).ravel())
        if not np.all(np.isfinite(times)):
            raise ValueError(f"CameraCapture.set_read_times: read times must be finite, got {times}")
        self.GetMyMutableContextFromRoot(context).get_mutable_abstract_parameter(self._reads_index).set_value(times)

    def _read(self, t, reads):
        """Whether some read falls within one frame period after the delivery of the frame
        captured at ``t`` (the frame that read sees, or its neighbour at a frame instant)."""
        delivered = t + self._latency
        k = np.searchsorted(reads, delivered - 1e-9)
        return k < len(reads) and reads[k] <= delivered + self._period + 1e-9

    def _delivered(self, context):
        """(capture time, gray image) of the newest frame delivered by now, or None."""
        t = context.get_time()
        for capture_time, gray in reversed(context.get_abstract_state(self._queue_index).get_value()):
            if capture_time + self._latency <= t + 1e-9:
                return capture_time, gray
        return None

    def _output_image(self, context, output):
        image = output.get_mutable_value()
        frame = self._delivered(context)
        image.mutable_data[:, :, 0] = 255 if frame is None else frame[1]

    def _output_time(self, context, output):
        frame = self._delivered(context)
        output.SetAtIndex(0, np.nan if frame is None else frame[0])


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
        mean of the readings over the request (one noisy reading would leave its noise as a bias).
    wrench (output, 6-vector): [Fx, Fy, Fz, Mx, My, Mz] in the sensor frame S, N and N m,
        the environment's wrench on the tool (plus the tool's weight until tared).
    true_wrench (output, 6-vector): ground truth for evaluation: the same wrench noise-free,
        unfiltered and untared.
    """

    def __init__(self, model_value, joint_index, model: ForceTorqueSensorModel, tare_time=-1.0):
        super().__init__()
        self._joint_index = int(joint_index)
        self._model = model
        self._tare_time = float(tare_time)
        self.DeclareAbstractInputPort("reaction_forces", model_value)
        self.DeclareVectorInputPort("tare_request", 1)
        # state: filter state (6), tare offset (6), [sample index, tared flag], reading (6),
        #        sum of readings during a tare request (6), their count
        self._state_index = self.DeclareDiscreteState(np.zeros(27))
        self.DeclarePeriodicDiscreteUpdateEvent(model.sample_period, 0.0, self._update)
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
        y_new, reading = self._model.advance_with_reading(y if k > 0 else true, true, t, k)
        request = self.get_input_port(1).HasValue(context) and self.get_input_port(1).Eval(context)[0] > 0.5
        total, count = x[20:26].copy(), x[26]
        if request:
            total, count = total + reading, count + 1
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
