"""The ink the pen leaves, made visible to the cameras (simulation of the world, not the controller).

Drake cannot add geometry to a built diagram, and its Context-modifying ``SceneGraph``
variants (``RegisterGeometry(context, ...)``, ``ChangeShape(context, ...)``, ``AssignRole(context,
...)``) are callable only from outside the simulation (Python writing into the Context between
``AdvanceTo`` calls, which this project does not do). What a built diagram can change is the
POSE of registered geometry: so the render SceneGraph gets ``count`` thin dark boxes (dashes)
at build time, parked 50 m below the floor (beyond every camera's far clipping plane: culled,
and a render of the task's station is pixel for pixel the one without dashes; parked inside
the board they cost twice as much per full render), and :class:`InkDashes` lays them down one
after another along the tip's path while the tip presses on the board; its output poses them
(the render SceneGraph's ``ink`` source). The laid dashes are state in the Context.

The dashes are laid from the true tip position and contact force: the world's physics (the pen
writes when it touches), read only by the renderer, never by the controller.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, FramePoseVector, GeometryFrame, GeometryInstance, PerceptionProperties, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

__all__ = ["InkDashes", "register_ink_dashes", "INK_PARK_W"]

#: Where an unused dash waits, m (world; far below the floor, beyond every camera's far plane).
INK_PARK_W = np.array([0.0, 0.0, -50.0])


def register_ink_dashes(scene_graph, count, length_m=0.003, width_m=0.003, thickness_m=0.0002,
                        rgba=(0.05, 0.05, 0.12, 1.0)):
    """Register ``count`` ink dashes (boxes ``length_m`` x ``width_m`` x ``thickness_m``, each on its
    own frame) with perception properties in ``scene_graph`` under the source "ink".

    Returns
    -------
    (SourceId, list of FrameId)
    """
    source_id = scene_graph.RegisterSource("ink")
    frames = []
    for k in range(int(count)):
        frame = scene_graph.RegisterFrame(source_id, GeometryFrame(f"ink_dash_{k}"))
        instance = GeometryInstance(RigidTransform(), Box(length_m, width_m, thickness_m), f"ink_dash_{k}")
        properties = PerceptionProperties()
        properties.AddProperty("phong", "diffuse", Rgba(*rgba))
        instance.set_perception_properties(properties)
        scene_graph.RegisterGeometry(source_id, frame, instance)
        frames.append(frame)
    return source_id, frames


class InkDashes(LeafSystem):
    """Lays ink dashes along the pen tip's path on the board while the tip presses on it.

    Every ``period`` seconds: when the true contact force along the board normal exceeds
    ``threshold_N`` and the contact point (the tip centre minus the tip radius along the normal)
    lies within ``board_tolerance_m`` of the board surface, dashes are laid every ``spacing_m``
    along the straight line from the last laid dash to the contact point (a first contact lays
    one dash). A lift (no contact) ends the stroke. Dashes beyond the registered ``count`` are
    not laid (counted in ``ink_status``).

    Parameters
    ----------
    frame_ids : list of FrameId
        The dashes' frames (:func:`register_ink_dashes`).
    body_poses_model : AbstractValue
        The plant's ``body_poses`` output value.
    tip_body_index : int
        The pen tip's body index.
    tip_radius_m : float
    X_WBoard : (4, 4) array
        The board surface frame (z: the outward normal).
    period : float
        Update period, s.
    spacing_m : float
        Distance between dashes along the path, m.
    threshold_N, board_tolerance_m : float

    Ports
    -----
    body_poses (input, abstract std::vector<RigidTransform>): the plant's body poses.
    tip_force_W (input, 3, N): the true contact force on the tip, world frame.
    dash_poses (output, FramePoseVector): every dash's pose (unused ones parked at INK_PARK_W).
    ink_status (output, 2): [dashes laid, dashes wanted beyond the registered count].
    """

    def __init__(self, frame_ids, body_poses_model, tip_body_index, tip_radius_m, X_WBoard, period=1 / 30,
                 spacing_m=0.0015, threshold_N=0.05, board_tolerance_m=0.003):
        super().__init__()
        self._frames = list(frame_ids)
        self._n = len(self._frames)
        self._tip, self._r = int(tip_body_index), float(tip_radius_m)
        X = np.asarray(X_WBoard, float)
        self._R_WBoard, self._origin, self._normal = X[:3, :3], X[:3, 3], X[:3, 2]
        self._spacing, self._threshold, self._tolerance = float(spacing_m), float(threshold_N), float(board_tolerance_m)
        self.DeclareAbstractInputPort("body_poses", body_poses_model)
        self.DeclareVectorInputPort("tip_force_W", 3)
        # State: [laid, overflow, in_stroke, last point (3)], then per dash [x, y, z, yaw in the board plane].
        self._state = self.DeclareDiscreteState(np.concatenate([np.zeros(6), np.zeros(4 * self._n)]))
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)
        self._parked = RigidTransform(INK_PARK_W)
        self.DeclareAbstractOutputPort("dash_poses", lambda: AbstractValue.Make(FramePoseVector()), self._calc_poses,
                                       prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("ink_status", 2, lambda context, output: output.SetFromVector(
            context.get_discrete_state(self._state).get_value()[:2]), prerequisites_of_calc={self.xd_ticket()})

    @property
    def num_dashes(self):
        """How many dashes are registered."""
        return self._n

    def contact_point(self, context):
        """The tip's contact point on the board (3,) when it writes now, else None."""
        force = np.asarray(self.get_input_port(1).Eval(context), float) @ self._normal
        if not force > self._threshold:
            return None
        p = self.get_input_port(0).Eval(context)[self._tip].translation() - self._r * self._normal
        return p if abs((p - self._origin) @ self._normal) < self._tolerance else None

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        laid, overflow, in_stroke, last = int(x[0]), x[1], x[2] > 0.5, x[3:6].copy()
        p = self.contact_point(context)
        if p is None:
            x[2] = 0.0
            discrete_state.get_mutable_vector(self._state).set_value(x)
            return
        # On the board surface (the ink lies on it, whatever the tip's press depth).
        p = p - ((p - self._origin) @ self._normal) * self._normal
        points = [p]                                      # a new stroke: one dash where the tip lands
        if in_stroke:
            d = p - last
            distance = float(np.linalg.norm(d))
            steps = int(np.floor(distance / self._spacing + 1e-9))
            points = [last + d / distance * self._spacing * k for k in range(1, steps + 1)] if steps else []
        direction = (p - last) if in_stroke else None
        yaw = 0.0
        if direction is not None and np.linalg.norm(direction) > 1e-9:
            d_B = self._R_WBoard.T @ direction
            yaw = float(np.arctan2(d_B[1], d_B[0]))
        for q in points:
            if laid < self._n:
                x[6 + 4 * laid:10 + 4 * laid] = [*q, yaw]
                laid += 1
            else:
                overflow += 1
            last = q
        x[0], x[1], x[2], x[3:6] = laid, overflow, 1.0, last
        discrete_state.get_mutable_vector(self._state).set_value(x)

    def _calc_poses(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        laid = int(x[0])
        poses = output.get_mutable_value()
        poses.clear()
        lift = 0.0002 * self._normal                     # on the surface, not in it
        for k, frame in enumerate(self._frames):
            if k < laid:
                px, py, pz, yaw = x[6 + 4 * k:10 + 4 * k]
                R = RotationMatrix(self._R_WBoard) @ RotationMatrix.MakeZRotation(yaw)
                poses.set_value(frame, RigidTransform(R, np.array([px, py, pz]) + lift))
            else:
                poses.set_value(frame, self._parked)
