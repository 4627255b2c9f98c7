#!/usr/bin/env python3
"""Writes the generated model files of vfdrake (run from anywhere; no Drake needed).

    python models/generate_models.py

Outputs (committed; regenerate after editing the constants below):
  gripper/gripper.sdf, gripper/features.yaml
  pen/pen.sdf, pen/features.yaml
  calibration_target/calibration_target.sdf, calibration_target/features.yaml

Dimensions are chosen for the default cameras (320x240, f ~ 816 px, ~1.9 m away): a black
dot of radius 8 mm images at about 3.4 px radius (../shared/DESIGN.md section 5 asks >= 3 px).
"""
import math
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
BLACK = "0.02 0.02 0.02 1"
DOT_RADIUS = 0.008


def box_visual(name, pose, size, rgba):
    return (f'      <visual name="{name}">\n        <pose>{pose}</pose>\n'
            f'        <geometry><box><size>{size}</size></box></geometry>\n'
            f'        <material><diffuse>{rgba}</diffuse></material>\n      </visual>\n')


def cylinder_visual(name, pose, radius, length, rgba):
    return (f'      <visual name="{name}">\n        <pose>{pose}</pose>\n'
            f'        <geometry><cylinder><radius>{radius}</radius><length>{length}</length>'
            f'</cylinder></geometry>\n'
            f'        <material><diffuse>{rgba}</diffuse></material>\n      </visual>\n')


def proximity(stiffness, mu, dissipation=5.0):
    return ("        <drake:proximity_properties>\n"
            f"          <drake:point_contact_stiffness>{stiffness:g}</drake:point_contact_stiffness>\n"
            f"          <drake:hunt_crossley_dissipation>{dissipation:g}</drake:hunt_crossley_dissipation>\n"
            f"          <drake:mu_dynamic>{mu:g}</drake:mu_dynamic>\n"
            f"          <drake:mu_static>{mu:g}</drake:mu_static>\n"
            "          <drake:relaxation_time>0.0</drake:relaxation_time>\n"
            "        </drake:proximity_properties>\n")


def sphere_collision(name, xyz, radius, props):
    return (f'      <collision name="{name}">\n        <pose>{xyz[0]:.6f} {xyz[1]:.6f} {xyz[2]:.6f} 0 0 0</pose>\n'
            f'        <geometry><sphere><radius>{radius}</radius></sphere></geometry>\n{props}      </collision>\n')


# ----------------------------------------------------------------------------------------------
# Gripper (thesis Figs. 1.1 and 1.3): F/T sensor + palm + two prismatic fingers + dot plate.
# ----------------------------------------------------------------------------------------------
TCP_Z = 0.20                      # tool centre point G in the sensor frame S
PLATE_CENTRE = (-0.066, 0.0, 0.062)
PLATE_NORMAL_PITCH = math.atan2(-0.5, -0.866)   # plate +z = (-0.5, 0, -0.866) in S
GRIPPER_DOTS_PLATE = [(0.022, 0.028), (0.022, -0.028), (-0.022, -0.028), (-0.022, 0.028)]


def gripper_dot_positions():
    c, s = math.cos(PLATE_NORMAL_PITCH), math.sin(PLATE_NORMAL_PITCH)
    z_top = 0.002 + 0.0002      # plate half thickness + half dot thickness
    points = []
    for x_p, y_p in GRIPPER_DOTS_PLATE:
        points.append((c * x_p + s * z_top + PLATE_CENTRE[0], y_p + PLATE_CENTRE[1],
                       -s * x_p + c * z_top + PLATE_CENTRE[2]))
    return points


def finger(side, sign):
    pad = proximity(1e5, 1.0)
    return f"""    <link name="{side}_finger">
      <pose relative_to="gripper_base">0 0 0 0 0 0</pose>
      <inertial>
        <pose>0 {sign * 0.006} 0.15 0 0 0</pose>
        <mass>0.08</mass>
        <inertia><ixx>1.3e-4</ixx><iyy>1.3e-4</iyy><izz>4e-6</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
{box_visual(f"{side}_finger_visual", f"0 {sign * 0.006} 0.1435 0 0 0", "0.05 0.012 0.137", "0.72 0.72 0.75 1")}      <collision name="{side}_finger_pad">
        <pose>0 {sign * 0.005} 0.198 0 0 0</pose>
        <geometry><box><size>0.05 0.01 0.028</size></box></geometry>
{pad}      </collision>
    </link>
    <joint name="{side}_finger_slide" type="prismatic">
      <parent>gripper_base</parent>
      <child>{side}_finger</child>
      <axis>
        <xyz expressed_in="gripper_base">0 {sign} 0</xyz>
        <limit><lower>0.0</lower><upper>0.05</upper><effort>200</effort><velocity>0.2</velocity></limit>
        <dynamics><damping>2.0</damping></dynamics>
      </axis>
    </joint>
"""


def write_gripper():
    dots = gripper_dot_positions()
    dot_visuals = "".join(
        cylinder_visual(f"gripper_dot_{i}", f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} 0 {PLATE_NORMAL_PITCH:.6f} 0",
                        DOT_RADIUS, 0.0004, BLACK) for i, p in enumerate(dots))
    sdf = f"""<?xml version="1.0"?>
<!-- Parallel-jaw gripper on a JR3-like force/torque sensor (thesis Figs. 1.1, 1.3).
     Written by models/generate_models.py; edit that file, not this one.
     Frame gripper_base = force/torque sensor frame S, welded to the arm flange by the station
     (joint `ft_sensor_weld`); +z is the tool axis. Tool centre point G (frame `tool_center`,
     between the finger pads) at (0, 0, {TCP_Z}) in S, same orientation. Jaws close along +/-y;
     finger joint value = distance of the pad's inner face from the centre plane.
     The dot plate carries the thesis's four black features (radius {DOT_RADIUS * 1000:.0f} mm); its
     normal (-0.5, 0, -0.866) in S faces the cameras when the gripper points down with yaw 0. -->
<sdf version="1.9">
  <model name="gripper">
    <link name="gripper_base">
      <inertial>
        <pose>0 0 0.05 0 0 0</pose>
        <mass>1.2</mass>
        <inertia><ixx>2.5e-3</ixx><iyy>2.5e-3</iyy><izz>1.5e-3</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
{cylinder_visual("ft_sensor", "0 0 0.0175 0 0 0", 0.04, 0.035, "0.68 0.68 0.7 1")}{box_visual("palm", "0 0 0.055 0 0 0", "0.05 0.13 0.04", "0.8 0.8 0.82 1")}{box_visual("dot_plate", f"{PLATE_CENTRE[0]} {PLATE_CENTRE[1]} {PLATE_CENTRE[2]} 0 {PLATE_NORMAL_PITCH:.6f} 0", "0.07 0.09 0.004", "0.97 0.97 0.97 1")}{dot_visuals}    </link>
    <frame name="tool_center" attached_to="gripper_base"><pose>0 0 {TCP_Z} 0 0 0</pose></frame>
{finger("left", 1)}{finger("right", -1)}  </model>
</sdf>
"""
    (HERE / "gripper" / "gripper.sdf").write_text(sdf)
    features = {
        "description": "Gripper visual features (black dots) and frames, metres.",
        "dot_radius": DOT_RADIUS,
        "tool_center_in_sensor_frame": [0.0, 0.0, TCP_Z],
        "dots_in_sensor_frame": [[round(v, 9) for v in p] for p in dots],
        "dots_in_tool_frame": [[round(p[0], 9), round(p[1], 9), round(p[2] - TCP_Z, 9)] for p in dots],
        "finger_open_position": 0.045,
        "finger_closed_position": 0.0,
    }
    (HERE / "gripper" / "features.yaml").write_text(yaml.safe_dump(features, sort_keys=False))


# ----------------------------------------------------------------------------------------------
# Pen (a chunky whiteboard marker): free body with a spring-mounted tip (thesis 2.4).
# ----------------------------------------------------------------------------------------------
PEN_LENGTH, PEN_WIDTH, PEN_HEIGHT = 0.14, 0.036, 0.024   # the body box, x in [-0.08, 0.06]
PEN_BODY_CENTRE_X = -0.01
NIB_END_X, NIB_RADIUS = 0.10, 0.005           # slim light nib between the body and the tip
TIP_RADIUS = 0.007
# Tip sphere centre at rest, pen frame: 4.5 cm beyond the body, so that cameras looking 30 deg off
# the axis of a pen held vertically still see the dark tip past the body.
TIP_REST_X = 0.105
# Dark tracking marker: a disk on the pen's bottom face near the nib, 6.5 cm above the tip. It
# faces the cameras when the pen is held for drawing and the table when the pen lies there. It is
# the feature tracked while drawing: the tip itself ends every line on a black dot, where it
# cannot be told apart from it.
MARKER_X, MARKER_RADIUS = 0.040, DOT_RADIUS
# Zig-zag of four dots on the top face: planar, non-collinear features for the homography (2.32-2.33).
PEN_DOTS_TOP = [(-0.068, 0.009), (-0.040, -0.009), (-0.010, 0.009), (0.018, -0.009), (0.048, 0.009)]   # 5: over-determined homography; odd zig-zag has no 180-deg symmetry
GRASP_X = -0.03                               # grasp point on the pen axis (tip protrudes ~0.11 m)


def write_pen():
    body_props = proximity(1e5, 0.5)
    collisions = ""
    # Table contact: four spheres at the bottom corners.
    r = 0.004
    for i, (x, y) in enumerate([(0.05, 0.013), (0.05, -0.013), (-0.07, 0.013), (-0.07, -0.013)]):
        collisions += sphere_collision(f"pen_foot_{i}", (x, y, -PEN_HEIGHT / 2 + r), r, body_props)
    # Finger contact: two rows of spheres on each side face around the grasp region.
    k = 0
    # Three columns under the 5 cm pads and two rows 16 mm apart: the grip resists the torque
    # of the board's friction on the tip (about the jaw axis) with a useful lever arm.
    for x in (GRASP_X - 0.02, GRASP_X, GRASP_X + 0.02):
        for y in (PEN_WIDTH / 2 - r, -(PEN_WIDTH / 2 - r)):
            for z in (-0.008 + 0.004, 0.008 + 0.004):
                collisions += sphere_collision(f"pen_side_{k}", (x, y, z), r, body_props)
                k += 1
    dots = "".join(
        cylinder_visual(f"pen_dot_{i}", f"{x} {y} {PEN_HEIGHT / 2 + 0.0002} 0 0 0", DOT_RADIUS, 0.0004, BLACK)
        for i, (x, y) in enumerate(PEN_DOTS_TOP))
    tip_props = proximity(1e6, 0.3, dissipation=5.0)
    sdf = f"""<?xml version="1.0"?>
<!-- Pen: a chunky marker, body {PEN_LENGTH} x {PEN_WIDTH} x {PEN_HEIGHT} m plus a slim nib, free body.
     Written by models/generate_models.py; edit that file, not this one.
     Frame pen_body: origin at the body centre, +x along the axis toward the tip, +z out of the top
     face (which carries four black dots in a zig-zag, the planar features of thesis 2.3).
     The tip (dark sphere, r = {TIP_RADIUS}) slides on the prismatic joint `pen_tip_slide` along +x;
     the station adds a PrismaticSpring on it (thesis 2.4: pen-and-board stiffness ~400 N/m).
     Joint value 0 = tip at rest; pushing the tip in makes it negative. -->
<sdf version="1.9">
  <model name="pen">
    <link name="pen_body">
      <inertial>
        <mass>0.03</mass>
        <inertia><ixx>4.0e-6</ixx><iyy>6.5e-5</iyy><izz>6.7e-5</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
{box_visual("pen_body_visual", f"{PEN_BODY_CENTRE_X} 0 0 0 0 0", f"{PEN_LENGTH} {PEN_WIDTH} {PEN_HEIGHT}", "0.95 0.92 0.55 1")}{cylinder_visual("pen_nib", f"{(0.06 + NIB_END_X) / 2} 0 0 0 1.5707963 0", NIB_RADIUS, NIB_END_X - 0.06, "0.85 0.85 0.85 1")}{cylinder_visual("pen_tracking_marker", f"{MARKER_X} 0 {-PEN_HEIGHT / 2 - 0.0002} 0 0 0", MARKER_RADIUS, 0.0004, BLACK)}{dots}{collisions}    </link>
    <link name="pen_tip">
      <pose relative_to="pen_body">{TIP_REST_X} 0 0 0 0 0</pose>
      <inertial>
        <mass>0.003</mass>
        <inertia><ixx>6e-8</ixx><iyy>6e-8</iyy><izz>6e-8</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <visual name="pen_tip_visual">
        <geometry><sphere><radius>{TIP_RADIUS}</radius></sphere></geometry>
        <material><diffuse>0.05 0.05 0.08 1</diffuse></material>
      </visual>
      <collision name="pen_tip_contact">
        <geometry><sphere><radius>{TIP_RADIUS}</radius></sphere></geometry>
{tip_props}      </collision>
    </link>
    <joint name="pen_tip_slide" type="prismatic">
      <parent>pen_body</parent>
      <child>pen_tip</child>
      <axis>
        <xyz expressed_in="pen_body">1 0 0</xyz>
        <limit><lower>-0.03</lower><upper>0.0</upper><effort>0</effort></limit>
        <dynamics><damping>0.5</damping></dynamics>
      </axis>
    </joint>
  </model>
</sdf>
"""
    (HERE / "pen" / "pen.sdf").write_text(sdf)
    features = {
        "description": "Pen features and frames in the pen_body frame, metres.",
        "size": [PEN_LENGTH, PEN_WIDTH, PEN_HEIGHT],
        "body_centre": [PEN_BODY_CENTRE_X, 0.0, 0.0],
        "dot_radius": DOT_RADIUS,
        "dots_top_face": [[x, y, PEN_HEIGHT / 2] for x, y in PEN_DOTS_TOP],
        "tip_rest_centre": [TIP_REST_X, 0.0, 0.0],
        "tip_radius": TIP_RADIUS,
        "marker_centre": [MARKER_X, 0.0, -PEN_HEIGHT / 2 - 0.0002],
        "marker_radius": MARKER_RADIUS,
        "grasp_point": [GRASP_X, 0.0, 0.004],
        "rest_height_above_table": PEN_HEIGHT / 2,
    }
    (HERE / "pen" / "features.yaml").write_text(yaml.safe_dump(features, sort_keys=False))


# ----------------------------------------------------------------------------------------------
# Chessboard calibration target (thesis 3.1): 9 x 7 squares = 8 x 6 = 48 inner corners.
# ----------------------------------------------------------------------------------------------
SQUARES = (9, 7)
SQUARE = 0.0165


def write_target():
    cols, rows = SQUARES
    width, height = cols * SQUARE, rows * SQUARE      # 0.1485 x 0.1155
    margin = 0.012
    # Frame T: origin at the first inner corner, x along the 8 corners, y along the 6, z into the
    # plate (away from the printed face), like OpenCV's object frame seen by a camera.
    # Printed face at z = 0; plate behind it (z > 0).
    x0, y0 = -SQUARE, -SQUARE           # outer corner of the square grid in T
    squares = ""
    n = 0
    for j in range(rows):
        for i in range(cols):
            if (i + j) % 2 == 0:
                cx, cy = x0 + (i + 0.5) * SQUARE, y0 + (j + 0.5) * SQUARE
                squares += box_visual(f"square_{n}", f"{cx:.6f} {cy:.6f} -0.0002 0 0 0",
                                      f"{SQUARE:.6f} {SQUARE:.6f} 0.0004", BLACK)
                n += 1
    pcx, pcy = x0 + width / 2, y0 + height / 2
    sdf = f"""<?xml version="1.0"?>
<!-- Chessboard calibration target (thesis 3.1): {cols} x {rows} squares of {SQUARE} m, i.e.
     {cols - 1} x {rows - 1} = {(cols - 1) * (rows - 1)} inner corners, about {width * 100:.1f} x {height * 100:.1f} cm.
     Written by models/generate_models.py; edit that file, not this one.
     Frame `target` (T): origin at the first inner corner, +x along the rows of {cols - 1} corners, +y along the
     columns of {rows - 1}, +z into the plate (away from the printed face), as OpenCV's object frame.
     Calibration scenarios weld it to the gripper at X_GT. -->
<sdf version="1.9">
  <model name="calibration_target">
    <link name="target">
      <inertial>
        <pose>{pcx:.6f} {pcy:.6f} 0.003 0 0 0</pose>
        <mass>0.15</mass>
        <inertia><ixx>2e-4</ixx><iyy>3e-4</iyy><izz>5e-4</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
{box_visual("plate", f"{pcx:.6f} {pcy:.6f} 0.003 0 0 0", f"{width + 2 * margin:.6f} {height + 2 * margin:.6f} 0.006", "0.97 0.97 0.97 1")}{squares}    </link>
  </model>
</sdf>
"""
    (HERE / "calibration_target" / "calibration_target.sdf").write_text(sdf)
    features = {
        "description": "Chessboard inner corners in the target frame T (row-major, x fastest), metres.",
        "pattern_inner_corners": [cols - 1, rows - 1],
        "square": SQUARE,
    }
    (HERE / "calibration_target" / "features.yaml").write_text(yaml.safe_dump(features, sort_keys=False))


if __name__ == "__main__":
    write_gripper()
    write_pen()
    write_target()
    print("wrote gripper, pen and calibration target models under", HERE)
