"""What a Meshcat replay shows besides the recorded motion: the view starts close to the tool, the
ink as a thick dark line, the cameras' frustums, the detected board dots and the estimated plane
(``replay.html`` of ``vfdrake demo``, ``grasp``, ``draw`` and ``calibrate/replay.html``).

All of it is drawn after the simulation, from its logs and the scenario (evaluation only).
"""
from __future__ import annotations

import numpy as np

from ..scenario import camera_intrinsics_and_pose

__all__ = ["set_close_camera", "add_camera_frustums", "add_thick_polyline", "add_detected_dots",
           "add_estimated_plane", "split_strokes", "simplify_stroke", "frustum_points"]

INK_RGBA = (0.05, 0.05, 0.1, 1.0)


def set_close_camera(meshcat, target_W, offset_W=(-0.55, -0.45, 0.4)):
    """Start the replay's view at ``target_W + offset_W`` (m, world) looking at ``target_W``."""
    target = np.asarray(target_W, float)
    meshcat.SetCameraPose(target + np.asarray(offset_W, float), target)


def frustum_points(K, X_WC, image_size, depth_m=0.3):
    """The camera centre and the image corners back-projected to ``depth_m`` (5, 3) in the world, m."""
    width, height = image_size
    corners = np.array([[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5], [-0.5, height - 0.5]])
    rays = np.linalg.solve(np.asarray(K, float), np.vstack([corners.T, np.ones(4)]))      # z = 1
    p_C = (rays * depth_m).T
    X = np.asarray(X_WC, float)
    return np.vstack([X[:3, 3], p_C @ X[:3, :3].T + X[:3, 3]])


def add_camera_frustums(meshcat, scenario, depth_m=0.3, path="cameras"):
    """Each scenario camera's frustum as line segments: centre to the four image corners at
    ``depth_m`` and the image rectangle there (true camera models)."""
    from pydrake.geometry import Rgba
    colours = [Rgba(0.9, 0.3, 0.1, 1.0), Rgba(0.1, 0.5, 0.9, 1.0), Rgba(0.2, 0.7, 0.2, 1.0)]
    for k, camera in enumerate(scenario.cameras):
        K, X_WC = camera_intrinsics_and_pose(camera)
        p = frustum_points(K, X_WC, (camera.width, camera.height), depth_m)
        start = np.column_stack([p[0], p[0], p[0], p[0], p[1], p[2], p[3], p[4]])
        end = np.column_stack([p[1], p[2], p[3], p[4], p[2], p[3], p[4], p[1]])
        meshcat.SetLineSegments(f"{path}/{camera.name}", np.asfortranarray(start), np.asfortranarray(end), 2.0,
                                colours[k % len(colours)])


def split_strokes(points, gap_m=0.005):
    """A polyline (N, 3) split where consecutive points are more than ``gap_m`` apart."""
    points = np.asarray(points, float).reshape(-1, 3)
    if len(points) < 2:
        return []
    cuts = np.flatnonzero(np.linalg.norm(np.diff(points, axis=0), axis=1) > gap_m) + 1
    return [stroke for stroke in np.split(points, cuts) if len(stroke) >= 2]


def simplify_stroke(points, tolerance_m=0.0003):
    """Douglas-Peucker simplification of a stroke (N, 3) to within ``tolerance_m``."""
    points = np.asarray(points, float)
    if len(points) <= 2:
        return points
    a, b = points[0], points[-1]
    d = b - a
    length = np.linalg.norm(d)
    rel = points - a
    dist = (np.linalg.norm(np.cross(rel, d), axis=1) / length) if length > 0 else np.linalg.norm(rel, axis=1)
    k = int(np.argmax(dist))
    if dist[k] <= tolerance_m:
        return np.vstack([a, b])
    return np.vstack([simplify_stroke(points[:k + 1], tolerance_m)[:-1], simplify_stroke(points[k:], tolerance_m)])


def add_thick_polyline(meshcat, path, points, radius_m=0.0012, rgba=INK_RGBA, gap_m=0.005):
    """A polyline as cylinders of ``radius_m`` (WebGL draws lines one pixel wide whatever their
    width), split at gaps; returns the number of cylinders."""
    from pydrake.geometry import Cylinder, Rgba
    from pydrake.math import RigidTransform, RotationMatrix
    count = 0
    meshcat.Delete(path)
    for s, stroke in enumerate(split_strokes(points, gap_m)):
        stroke = simplify_stroke(stroke)
        for a, b in zip(stroke[:-1], stroke[1:]):
            length = float(np.linalg.norm(b - a))
            if length < 1e-5:
                continue
            name = f"{path}/stroke{s}/{count}"
            meshcat.SetObject(name, Cylinder(radius_m, length), Rgba(*rgba))
            meshcat.SetTransform(name, RigidTransform(RotationMatrix.MakeFromOneVector((b - a) / length, 2),
                                                      (a + b) / 2))
            count += 1
    return count


def add_detected_dots(meshcat, dots_W, radius_m=0.006, path="detected_dots"):
    """The board dots as the cameras detected them (triangulated, world frame) as orange spheres."""
    from pydrake.geometry import Rgba, Sphere
    from pydrake.math import RigidTransform
    meshcat.Delete(path)
    for k, p in enumerate(np.asarray(dots_W, float).reshape(-1, 3)):
        if np.all(np.isfinite(p)):
            meshcat.SetObject(f"{path}/dot{k}", Sphere(radius_m), Rgba(1.0, 0.55, 0.0, 0.9))
            meshcat.SetTransform(f"{path}/dot{k}", RigidTransform(p))


def add_estimated_plane(meshcat, p_hat, center_xy, half_size, path="estimated_plane"):
    """The final RLS estimate Z = p1 X + p2 Y + p4 (eq. 2.21) as a translucent square (the
    board's size) centred above ``center_xy``, 1 mm thick."""
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform, RotationMatrix
    p1, p2, p4 = (float(v) for v in p_hat)
    if not np.all(np.isfinite([p1, p2, p4])):
        return
    x, y = (float(v) for v in center_xy)
    normal = np.array([-p1, -p2, 1.0]) / np.linalg.norm([-p1, -p2, 1.0])
    meshcat.SetObject(path, Box(2 * half_size[0], 2 * half_size[1], 0.001), Rgba(0.2, 0.8, 0.3, 0.35))
    meshcat.SetTransform(path, RigidTransform(RotationMatrix.MakeFromOneVector(normal, 2),
                                              [x, y, p1 * x + p2 * y + p4]))
