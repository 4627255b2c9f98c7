"""Full-frame detection inside the diagram: the pen and gripper (grasp) and the board's dots (drawing).

Thin wrappers over :mod:`vfdrake.vision.pen_detection` and :mod:`vfdrake.vision.board_dots`.
A supervisor asks for a detection by raising its ``detect_request`` output (a request id: 1,
2, ...); at the next controller sample the detector looks at both current images with the
measured joints and keeps the result, with the id it answers, in its abstract state (an
unrestricted update, applied before the discrete updates of the same sample, so the tracker
and the supervisor see the result at that sample). The outputs are functions of that state
only (cached until the next detection). Problems (what was not found, by camera) stay in the
Context too: :meth:`problems`.

A detection needs full frames (windowed rendering, :class:`vfdrake.systems.station_sensors.CameraCapture`):
``full_frame_request`` is 1 while a request waits for its answer (the cameras then render full
frames), and with the ``camera<k>_rendered_window`` inputs connected a detection waits for the
first sample at which both images are full frames (one captured before the request may be a
window). Detectors of projected cameras (``num_points``) have no ``camera<k>_rendered_window``
inputs: nothing is rendered.

Lens distortion (``dist``, per camera the calibration's [k1, k2, p1, p2, k3]): the blob centroids
are undistorted before matching and triangulation, so the pixel outputs are ideal-pinhole pixels
(those the tracker, the grasp reference and the IBVS use), except the dot masks, which paint the
raw image and so are distorted back into it.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageGrey8U

from ..camera import distort_pixels, has_distortion
from ..geometry import invert_pose, transform_points
from ..vision.board_dots import detect_board_dots, held_pen_in_tool_frame
from ..vision.pen_detection import detect_gripper_and_pen
from ..vision.projected_features import blobs_from_points

__all__ = ["PenDetector", "BoardDotDetector", "tool_dots_in_tool_frame"]


def _grey(image):
    return np.asarray(image.data)[:, :, 0].copy()


def _distortions(dist, num_cameras=2):
    """Per camera the distortion coefficients (an array) or None where there is none."""
    if dist is None:
        return (None,) * num_cameras
    if len(dist) != num_cameras:
        raise ValueError(f"dist: expected one distortion per camera ({num_cameras}), got {len(dist)}")
    return tuple(np.asarray(d, float) if has_distortion(d) else None for d in dist)


class _Detector(LeafSystem):
    """Shared ports and the request/answer logic (a subclass implements :meth:`_detect`)."""

    def __init__(self, period, image_size, num_cameras=2, num_points=None):
        super().__init__()
        w, h = int(image_size[0]), int(image_size[1])
        self._image_size = (w, h)
        self._points = num_points is not None
        if self._points:
            # A projected camera's measurement instead of an image: its dots are the blobs (nothing
            # is rendered, so no rendered windows to wait for).
            if int(num_points) < 1:
                raise ValueError(f"num_points must be >= 1 (the known points per camera), got {num_points}")
            self._images = [self.DeclareVectorInputPort(f"camera{c + 1}_features", 3 * int(num_points))
                            for c in range(num_cameras)]
            self._rendered = []
        else:
            self._images = [self.DeclareAbstractInputPort(f"camera{c + 1}_image",
                                                          AbstractValue.Make(ImageGrey8U(w, h)))
                            for c in range(num_cameras)]
            self._rendered = [self.DeclareVectorInputPort(f"camera{c + 1}_rendered_window", 4)
                              for c in range(num_cameras)]
        self.DeclareVectorInputPort("joint_position_measured", 6)
        self.DeclareVectorInputPort("detect_request", 1)
        # (answered request id, result or None, joint positions at the detection (6,),
        #  history: ((id, time, problems), ...) of every detection)
        self._result = self.DeclareAbstractState(AbstractValue.Make((0, None, np.full(6, np.nan), ())))
        self.DeclarePeriodicUnrestrictedUpdateEvent(float(period), 0.0, self._update)
        self._ticket = {self.abstract_state_ticket(self._result)}
        self.DeclareVectorOutputPort(
            "full_frame_request", 1, lambda context, output: output.SetAtIndex(0, float(self.pending(context))),
            prerequisites_of_calc={self.abstract_state_ticket(self._result),
                                   self.input_port_ticket(self.GetInputPort("detect_request").get_index())})
        # The input ports by name, looked up once (the callbacks run every control sample).
        self._input_ports = {self.get_input_port(i).get_name(): self.get_input_port(i)
                             for i in range(self.num_input_ports())}

    def pending(self, context):
        """Whether a detection request waits for its answer in ``context``."""
        request = self._input_ports["detect_request"]
        if not request.HasValue(context):
            return False
        return int(round(request.Eval(context)[0])) > context.get_abstract_state(self._result).get_value()[0]

    def _full_frames(self, context):
        """Whether every image is a full frame (unconnected ``rendered_window``: assumed so)."""
        full = np.array([0.0, 0.0, self._image_size[0], self._image_size[1]])
        return all(not port.HasValue(context) or np.array_equal(port.Eval(context), full) for port in self._rendered)

    def _update(self, context, state):
        if not self.pending(context) or not self._full_frames(context):
            return EventStatus.DidNothing()
        wanted = int(round(self._input_ports["detect_request"].Eval(context)[0]))
        served, _, _, history = context.get_abstract_state(self._result).get_value()
        if self._points:
            images = [blobs_from_points(port.Eval(context)) for port in self._images]
        else:
            images = [_grey(port.Eval(context)) for port in self._images]
        q = np.array(self._input_ports["joint_position_measured"].Eval(context), float)
        q.setflags(write=False)
        detection = self._detect(images, q)
        history = history + ((wanted, context.get_time(), tuple(detection.problems)),)
        state.get_mutable_abstract_state(self._result).set_value((wanted, detection, q, history))
        return EventStatus.Succeeded()

    def result(self, context):
        """(answered request id, result, joint positions at the detection) in ``context``."""
        return context.get_abstract_state(self._result).get_value()[:3]

    def history(self, context):
        """Every detection so far: tuple of (request id, time s, problems (tuple of str))."""
        return context.get_abstract_state(self._result).get_value()[3]

    def problems(self, context):
        """What the last detection did not find (tuple of str; empty before any detection)."""
        detection = self.result(context)[1]
        return () if detection is None else tuple(detection.problems)


class PenDetector(_Detector):
    """The gripper's dots and the pen's dot pattern in both images (thesis 2.3, 3.2).

    Parameters
    ----------
    calibration : dict
        ``K1``, ``K2``, ``X_BC1``, ``X_BC2`` (the controller's calibration).
    kinematics : vfdrake.kinematics.ArmKinematics
        With the tool frame G (``fk_tool``): predicts the gripper dots from the measured joints.
    gripper_dots_G : array_like, shape (4, 3)
        The gripper's dots in G, m.
    pen_model_xy : array_like, shape (N, 2)
        The pen's dot pattern in its top-face plane, m.
    period : float
        Controller period, s.
    image_size : (int, int)
    threshold : float
        Dark threshold, gray levels.
    dist : sequence of 2 sequences of float, optional
        Per camera the lens distortion [k1, k2, p1, p2, k3] to undistort with (None, empty or
        zeros: none).
    num_points : int, optional
        Projected cameras: the inputs are ``camera1_features``, ``camera2_features`` (3 N: the
        N known points' [u, v, radius], raw px, NaN where not visible) instead of images, and
        their points are the blobs of the detection.

    Input ports
    -----------
    camera1_image, camera2_image (ImageGrey8U) or camera1_features, camera2_features (3 N),
    joint_position_measured (6, rad), detect_request (1: request id).

    Output ports
    ------------
    detection_status (3: [answered request id, 1 if everything was found else 0, number of
    problems]), gripper_features (16, ideal px: the gripper dots, camera-major), gripper_track_init
    (17: [id, gripper_features], for the tracker), pen_features (2 N C, ideal px: the pen dots in
    model order, NaN where not found), pen_features_valid (N C, 0/1), detection_joint_position (6,
    rad: the joints at the detection).
    """

    def __init__(self, calibration, kinematics, gripper_dots_G, pen_model_xy, period, image_size=(320, 240),
                 threshold=100.0, dist=None, num_points=None):
        super().__init__(period, image_size, num_points=num_points)
        self._dists = _distortions(dist)
        self._Ks = (np.asarray(calibration["K1"], float), np.asarray(calibration["K2"], float))
        self._Xs = (np.asarray(calibration["X_BC1"], float), np.asarray(calibration["X_BC2"], float))
        self._kin, self._dots_G = kinematics, np.asarray(gripper_dots_G, float)
        self._model = np.asarray(pen_model_xy, float)
        self._threshold = float(threshold)
        n, m = len(self._dots_G), len(self._model)
        t = self._ticket
        self.DeclareVectorOutputPort("detection_status", 3, self._calc_status, prerequisites_of_calc=t)
        self.DeclareVectorOutputPort("gripper_features", 4 * n, self._calc_gripper, prerequisites_of_calc=t)
        self.DeclareVectorOutputPort("gripper_track_init", 1 + 4 * n, self._calc_track_init, prerequisites_of_calc=t)
        self.DeclareVectorOutputPort("pen_features", 4 * m, self._calc_pen, prerequisites_of_calc=t)
        self.DeclareVectorOutputPort("pen_features_valid", 2 * m, self._calc_pen_valid, prerequisites_of_calc=t)
        self.DeclareVectorOutputPort("detection_joint_position", 6,
                                     lambda context, output: output.SetFromVector(self.result(context)[2]),
                                     prerequisites_of_calc=t)

    def _detect(self, images, q):
        p_B = transform_points(self._kin.fk_tool(q), self._dots_G)
        return detect_gripper_and_pen(images, self._Ks, self._Xs, p_B, self._model, threshold=self._threshold,
                                      dists=self._dists)

    def _calc_status(self, context, output):
        served, detection, _ = self.result(context)
        problems = 0 if detection is None else len(detection.problems)
        output.SetFromVector([served, 1.0 if detection is not None and not problems else 0.0, problems])

    def _gripper(self, context):
        detection = self.result(context)[1]
        return np.full(4 * len(self._dots_G), np.nan) if detection is None else detection.gripper_uv.ravel()

    def _calc_gripper(self, context, output):
        output.SetFromVector(self._gripper(context))

    def _calc_track_init(self, context, output):
        output.SetFromVector(np.concatenate([[self.result(context)[0]], self._gripper(context)]))

    def _pen(self, context):
        detection = self.result(context)[1]
        return np.full(4 * len(self._model), np.nan) if detection is None else detection.pen_uv.ravel()

    def _calc_pen(self, context, output):
        output.SetFromVector(self._pen(context))

    def _calc_pen_valid(self, context, output):
        output.SetFromVector(np.isfinite(self._pen(context).reshape(-1, 2)).all(axis=1).astype(float))


class BoardDotDetector(_Detector):
    """The whiteboard's dots in both images, stereo-matched and triangulated (thesis 3.3).

    Parameters
    ----------
    calibration : dict
        ``K1``, ``K2``, ``X_BC1``, ``X_BC2``.
    kinematics : vfdrake.kinematics.ArmKinematics
        With the tool frame G: the tool's own dots, tip and marker from the measured joints.
    tool_dots_G : array_like, shape (m, 3)
        The tool's dots (gripper's and the held pen's) in G, m.
    tip_G, marker_G : array_like, shape (3,)
        The pen tip's centre and tracking marker in G (nominal grasp), m.
    z_range : (float, float)
        Heights a board dot may have, m.
    period : float
    image_size : (int, int)
    threshold : float
    max_dots : int
    dist : sequence of 2 sequences of float, optional
        Per camera the lens distortion [k1, k2, p1, p2, k3] to undistort with (None, empty or
        zeros: none).
    num_points : int, optional
        Projected cameras (as for :class:`PenDetector`).

    Input ports
    -----------
    camera1_image, camera2_image (ImageGrey8U) or camera1_features, camera2_features (3 N),
    joint_position_measured (6), detect_request (1).

    Output ports
    ------------
    board_dots (3 + 7 max_dots: [answered id, number of dots n, marker found (0/1), dots_B
    (3 max_dots, m, NaN-padded, drawing order), measured images [u1 v1 u2 v2] (4 max_dots, ideal
    px)]), pen_marker_track_init (5: [id, u1 v1 u2 v2] of the pen's marker, ideal px, for its
    tracker), camera1_dot_mask, camera2_dot_mask (3 max_dots: [u, v, radius + 1 px] of every
    detected dot in that camera's RAW image (distorted back), NaN-padded, for
    :class:`~vfdrake.systems.image_mask.StaticDotMask`), held_pen_tip_G (3, m: the pen tip's centre
    in G where the grasp holds the pen as the cameras saw it: the nominal grasp shifted by the
    marker's measured offset when that exceeds its measurement error,
    :func:`vfdrake.vision.board_dots.held_pen_in_tool_frame`; for the plane estimate's contact
    rows, eq. 2.50).
    """

    def __init__(self, calibration, kinematics, tool_dots_G, tip_G, marker_G, z_range, period, image_size=(320, 240),
                 threshold=70.0, max_dots=16, dist=None, num_points=None):
        super().__init__(period, image_size, num_points=num_points)
        self._dists = _distortions(dist)
        self._Ks = (np.asarray(calibration["K1"], float), np.asarray(calibration["K2"], float))
        self._Xs = (np.asarray(calibration["X_BC1"], float), np.asarray(calibration["X_BC2"], float))
        self._kin = kinematics
        self._tool_G = np.asarray(tool_dots_G, float).reshape(-1, 3)
        self._tip_G, self._marker_G = np.asarray(tip_G, float).reshape(3), np.asarray(marker_G, float).reshape(3)
        self._z_range, self._threshold, self._max = tuple(z_range), float(threshold), int(max_dots)
        t = self._ticket
        self.DeclareVectorOutputPort("board_dots", 3 + 7 * self._max, self._calc_dots, prerequisites_of_calc=t)
        self.DeclareVectorOutputPort("pen_marker_track_init", 5, self._calc_marker, prerequisites_of_calc=t)
        self.DeclareVectorOutputPort("held_pen_tip_G", 3, self._calc_held_pen, prerequisites_of_calc=t)
        for k in range(2):
            self.DeclareVectorOutputPort(f"camera{k + 1}_dot_mask", 3 * self._max, self._make_mask(k),
                                         prerequisites_of_calc=t)

    @property
    def max_dots(self):
        return self._max

    def _detect(self, images, q):
        X_BG = self._kin.fk_tool(q)
        return detect_board_dots(images, self._Ks, self._Xs, transform_points(X_BG, self._tool_G),
                                 transform_points(X_BG, self._tip_G[None, :])[0],
                                 transform_points(X_BG, self._marker_G[None, :])[0], self._z_range,
                                 threshold=self._threshold, dists=self._dists, image_size=self._image_size)

    def _calc_dots(self, context, output):
        served, dots, _ = self.result(context)
        x = np.full(3 + 7 * self._max, np.nan)
        x[0], x[1], x[2] = served, 0.0, 0.0
        if dots is not None:
            n = min(len(dots.dots_B), self._max)
            x[1], x[2] = n, float(np.all(np.isfinite(dots.marker_uv)))
            x[3:3 + 3 * n] = dots.dots_B[:n].ravel()
            if n:
                uv = np.hstack([dots.dots_uv_measured[0][:n], dots.dots_uv_measured[1][:n]])
                x[3 + 3 * self._max:3 + 3 * self._max + 4 * n] = uv.ravel()
        output.SetFromVector(x)

    def held_pen(self, context):
        """(tip_G (3,), marker_G (3,), shift_G (3,)) where the last detection saw the grasp hold the
        pen (:func:`vfdrake.vision.board_dots.held_pen_in_tool_frame`; the nominal before any)."""
        _, dots, q = self.result(context)
        if dots is None:
            return self._tip_G.copy(), self._marker_G.copy(), np.zeros(3)
        return held_pen_in_tool_frame(self._kin.fk_tool(q), dots.held_pen_B, self._tip_G, self._marker_G)

    def _calc_held_pen(self, context, output):
        output.SetFromVector(self.held_pen(context)[0])

    def _calc_marker(self, context, output):
        served, dots, _ = self.result(context)
        uv = np.full(4, np.nan) if dots is None else dots.marker_uv.ravel()
        output.SetFromVector(np.concatenate([[served], uv]))

    def _make_mask(self, k):
        def calc(context, output):
            dots = self.result(context)[1]
            x = np.full(3 * self._max, np.nan)
            if dots is not None and len(dots.dots_uv[k]):
                n = min(len(dots.dots_uv[k]), self._max)
                uv = dots.dots_uv[k][:n]
                if self._dists[k] is not None:
                    uv = distort_pixels(self._Ks[k], self._dists[k], uv)     # the mask paints the raw image
                x[:3 * n] = np.column_stack([uv, dots.dots_radius_px[k][:n] + 1.0]).ravel()
            output.SetFromVector(x)
        return calc

    @staticmethod
    def unpack(board_dots, max_dots):
        """(id, dots_B (n, 3), measured images (n, 4), marker found) from a ``board_dots`` vector."""
        x = np.asarray(board_dots, float)
        n = int(x[1])
        dots = x[3:3 + 3 * n].reshape(n, 3)
        uv = x[3 + 3 * max_dots:3 + 3 * max_dots + 4 * n].reshape(n, 4)
        return int(x[0]), dots, uv, bool(x[2] > 0.5)


def tool_dots_in_tool_frame(gripper_dots_G, pen_dots_P, X_PG):
    """The tool's own dots in G: the gripper's and those of the pen held in the grasp X_PG, (m, 3)."""
    return np.vstack([np.asarray(gripper_dots_G, float),
                      transform_points(invert_pose(X_PG), np.asarray(pen_dots_P, float))])
