"""Image pre-processing system: paint known static dots out of a camera image.

While drawing, the tracked pen tip passes over the board's own black dots (it ends every
segment on one). The dots are static and were located by the initial full-frame detection, so
they are removed from the image the tip tracker sees: each known dot is painted with the board's
local background level. Where the tip overlaps a masked dot the extraction sees less of the tip
or nothing, and the Kalman tracker coasts on its prediction for those frames (thesis 2.3) instead
of locking onto the dot.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageGrey8U

__all__ = ["StaticDotMask", "StaticFeatureMask"]


def _known_dots(system, context):
    """The known dots (n, 3) [u, v, radius] px of ``system``'s ``dots`` input: its finite rows (none
    when unconnected)."""
    port = system.GetInputPort("dots")
    if not port.HasValue(context):
        return np.zeros((0, 3))
    dots = np.asarray(port.Eval(context), float).reshape(-1, 3)
    return dots[np.isfinite(dots).all(axis=1)]


class StaticDotMask(LeafSystem):
    """Input ``image`` (ImageGrey8U) -> output ``masked_image`` with the known dots painted out.

    Input ``dots`` (3 max_dots: [u, v, radius] px per dot, NaN-padded; e.g. a
    :class:`~vfdrake.systems.BoardDotDetector`'s ``camera1_dot_mask``). Unconnected or all NaN:
    the image passes through unchanged.
    """

    def __init__(self, width, height, max_dots=16):
        super().__init__()
        self._w, self._h, self._max = int(width), int(height), int(max_dots)
        self.DeclareAbstractInputPort("image", AbstractValue.Make(ImageGrey8U(self._w, self._h)))
        self.DeclareVectorInputPort("dots", 3 * self._max)
        # Which pixels each dot paints and which ring gives its background: a cache entry that
        # changes only with the dots (set once by the detection), not with every image.
        self._plan = self.DeclareCacheEntry("mask plan", ValueProducer(
            allocate=lambda: AbstractValue.Make(()), calc=lambda context, value: value.set_value(
                self._calc_plan(context))), {self.GetInputPort("dots").ticket()})
        self.DeclareAbstractOutputPort("masked_image", lambda: AbstractValue.Make(ImageGrey8U(self._w, self._h)),
                                       self._calc, prerequisites_of_calc={self.all_input_ports_ticket(),
                                                                          self._plan.ticket()})

    @staticmethod
    def dots_vector(uv, radius_px, max_dots=16):
        """The ``dots`` input value for known dots: uv (n, 2) px and radius (n,) or scalar px."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        radius = np.broadcast_to(np.asarray(radius_px, float), (len(uv),))
        x = np.full(3 * int(max_dots), np.nan)
        n = min(len(uv), int(max_dots))
        x[:3 * n] = np.column_stack([uv[:n], radius[:n]]).ravel()
        return x

    def _calc_plan(self, context):
        """Per known dot: (row slice, column slice, inside mask, ring mask) of its patch."""
        plan = []
        for u, v, r in _known_dots(self, context):
            x0, x1 = max(int(u - r - 3), 0), min(int(u + r + 4), self._w)
            y0, y1 = max(int(v - r - 3), 0), min(int(v + r + 4), self._h)
            if x1 <= x0 or y1 <= y0:
                continue
            yy, xx = np.mgrid[y0:y1, x0:x1]
            inside = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
            ring = ~inside & ((xx - u) ** 2 + (yy - v) ** 2 <= (r + 2.5) ** 2)
            if ring.any():
                plan.append((slice(y0, y1), slice(x0, x1), inside, ring))
        return tuple(plan)

    def _calc(self, context, output):
        out = output.get_mutable_value().mutable_data
        out[:, :, 0] = np.asarray(self.get_input_port(0).Eval(context).data)[:, :, 0]
        gray = out[:, :, 0]
        for rows, columns, inside, ring in self._plan.Eval(context):
            patch = gray[rows, columns]
            level = np.median(patch[ring])
            patch[inside] = np.uint8(level if level > 120 else 200)


class StaticFeatureMask(LeafSystem):
    """:class:`StaticDotMask` for a projected camera: input ``features`` (3 N: [u, v, radius] px of
    the known points, NaN where not visible, :class:`~vfdrake.systems.ProjectedFeatureCapture`)
    -> output ``masked_features`` with every point whose centre lies in a known static dot's
    painted disk (the ``dots`` radius, as the image mask paints) set to NaN: the tracker then coasts
    where, in an image, it would see the masked dot or too little of its own. Input ``dots`` as for
    :class:`StaticDotMask`; unconnected or all NaN: the points pass through unchanged.
    """

    def __init__(self, num_points, max_dots=16):
        super().__init__()
        self._n, self._max = int(num_points), int(max_dots)
        self.DeclareVectorInputPort("features", 3 * self._n)
        self.DeclareVectorInputPort("dots", 3 * self._max)
        self.DeclareVectorOutputPort("masked_features", 3 * self._n, self._calc,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        points = np.array(self.GetInputPort("features").Eval(context), dtype=float).reshape(-1, 3)
        dots = _known_dots(self, context)
        if len(dots):
            d = np.linalg.norm(points[:, None, :2] - dots[None, :, :2], axis=2)
            with np.errstate(invalid="ignore"):
                hidden = (d <= dots[None, :, 2]).any(axis=1)
            points[hidden] = np.nan
        output.SetFromVector(points.ravel())
